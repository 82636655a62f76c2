"""Run mypy over the g1stack tree as it is installed: ``g1stack.deploy`` is the deploy/ folder, and so on.

The areas live in top-level folders that pyproject's ``[tool.setuptools.package-dir]`` mounts under ``g1stack``.
mypy cannot follow such a mapping itself, so this builds ``.typecheck/g1stack/`` (git ignores it): a directory of
symbolic links, one per mounted folder and one per file of the root package, and checks that. Each error is reported
under the file's real path (``deploy/loop.py``, not ``.typecheck/g1stack/deploy/loop.py``).

Usage:
    python scripts/typecheck.py              # the strict areas pyproject's [tool.g1stack.typecheck] names
    python scripts/typecheck.py FILE.py …    # other files, with the same settings and g1stack on the path

Exit status: mypy's (0 clean, 1 errors found, 2 usage or crash).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TREE = REPO / ".typecheck"
ROOT_PACKAGE = "g1stack"


def package_dirs(pyproject: Path) -> dict[str, str]:
    """``{"g1stack.deploy": "deploy", …}`` from pyproject's package-dir table (the root package included)."""
    config = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    return dict(config["tool"]["setuptools"]["package-dir"])


def strict_packages(pyproject: Path) -> list[str]:
    """The packages ``make lint`` checks, from pyproject's ``[tool.g1stack.typecheck] packages``."""
    config = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    return list(config["tool"]["g1stack"]["typecheck"]["packages"])


def build_tree(mapping: dict[str, str]) -> Path:
    """Make ``.typecheck/g1stack`` mirror the installed package with links; return ``.typecheck``."""
    package = TREE / ROOT_PACKAGE
    package.mkdir(parents=True, exist_ok=True)
    wanted: dict[str, Path] = {}
    root_source = REPO / mapping[ROOT_PACKAGE]
    for entry in root_source.iterdir():
        if entry.suffix == ".py" or (entry.is_dir() and (entry / "__init__.py").exists()):
            wanted[entry.name] = entry
    for name, folder in mapping.items():
        parts = name.split(".")
        if parts[0] != ROOT_PACKAGE or len(parts) != 2:
            continue  # the root itself, or a nested mount (none today: a deeper one would need its own link)
        wanted[parts[1]] = REPO / folder
    for link in package.iterdir():
        if link.name not in wanted or not link.is_symlink() or link.resolve() != wanted[link.name].resolve():
            link.unlink()
    for name, target in wanted.items():
        link = package / name
        if not link.is_symlink():
            link.symlink_to(target)
    return TREE


def real_path(line: str, mapping: dict[str, str]) -> str:
    """``g1stack/deploy/loop.py:3: …`` → ``deploy/loop.py:3: …`` (lines naming no tree file are kept)."""
    prefix = ROOT_PACKAGE + "/"
    if not line.startswith(prefix):
        return line
    rest = line[len(prefix) :]
    area, _, tail = rest.partition("/")
    folder = mapping.get(f"{ROOT_PACKAGE}.{area}")
    if folder is not None and tail:
        return f"{folder}/{tail}"
    return f"{mapping[ROOT_PACKAGE]}/{rest}"


def main(argv: list[str]) -> int:
    pyproject = REPO / "pyproject.toml"
    mapping = package_dirs(pyproject)
    tree = build_tree(mapping)
    files = [str(Path(a).resolve()) for a in argv]
    targets = files or [arg for name in strict_packages(pyproject) for arg in ("-p", name)]
    command = [
        sys.executable,
        "-m",
        "mypy",
        "--config-file",
        str(pyproject),
        "--cache-dir",
        str(tree / ".mypy_cache"),
        *targets,
    ]
    env = dict(os.environ, MYPYPATH=str(tree))
    result = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True, check=False)
    for line in result.stdout.splitlines():
        print(real_path(line, mapping))
    sys.stderr.write(result.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
