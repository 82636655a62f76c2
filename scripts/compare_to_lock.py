"""Print which installed distributions differ from the lock: what `make test-latest` is trying beyond it.

    python scripts/compare_to_lock.py requirements/lock.txt [--json]

Reads the lock's ``name==version`` lines whose environment markers hold for this interpreter (stdlib only, so it
runs in any venv: markers are evaluated with ``packaging`` when it is importable, else every line counts and the
first pin of a name wins). Exit status 0 always: a difference is information, the tests that follow are the verdict.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import re
import sys
from pathlib import Path

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)\s*(?:;\s*(.+))?$")


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _marker_holds(marker: str | None) -> bool:
    if not marker:
        return True
    try:
        from packaging.markers import Marker
    except ImportError:
        return True
    return Marker(marker).evaluate()


def locked_versions(lock: Path) -> dict[str, str]:
    """``{normalised name: version}`` of the lock lines that apply to this interpreter."""
    pins: dict[str, str] = {}
    for line in lock.read_text().splitlines():
        match = _PIN.match(line.strip())
        if match and _marker_holds(match.group(3)):
            pins.setdefault(_normalise(match.group(1)), match.group(2))
    return pins


def differences(lock: Path) -> list[dict[str, str | None]]:
    """One entry per locked distribution installed at another version, or installed but not in the lock."""
    pins = locked_versions(lock)
    installed = {_normalise(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()}
    out: list[dict[str, str | None]] = []
    for name in sorted(installed):
        here, locked = installed[name], pins.get(name)
        if name in ("pip", "setuptools", "wheel", "g1stack"):
            continue
        if locked is None:
            out.append({"name": name, "locked": None, "installed": here})
        elif here.split("+")[0] != locked.split("+")[0]:
            out.append({"name": name, "locked": locked, "installed": here})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("lock", type=Path, help="the lock file (requirements/lock.txt)")
    parser.add_argument("--json", action="store_true", help="print the differences as JSON")
    args = parser.parse_args(argv)
    if not args.lock.is_file():
        print(f"compare_to_lock: {args.lock}: no such file", file=sys.stderr)
        return 2
    diff = differences(args.lock)
    if args.json:
        print(json.dumps(diff, indent=2))
        return 0
    if not diff:
        print(f"compare_to_lock: every installed distribution is at its {args.lock} version")
        return 0
    print(f"compare_to_lock: {len(diff)} distributions differ from {args.lock}:")
    for d in diff:
        print(f"  {d['name']:<28} {d['locked'] or '(not locked)':>14} -> {d['installed']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
