"""The root package only mounts the areas: what the areas share lives in leaf modules that import none of them.

g1stack/cli.py imports every area's CLI module; an area that imported g1stack.cli back would close a cycle. The areas
take the help formatter, the version, the error base, the presets and the asset cache from the leaves below.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import g1stack.cli

ROOT = Path(__file__).resolve().parents[1]
AREAS = ("contract", "sim", "train", "deploy", "hw_drivers")
"""Folders mounted as g1stack.<area> (pyproject's package-dir)."""
LEAVES = (
    "g1stack.version",
    "g1stack.errors",
    "g1stack.cli_format",
    "g1stack.sampler",
    "g1stack.user_config",
    "g1stack.presets",
    "g1stack.assets",
)


@pytest.mark.parametrize("leaf", LEAVES)
def test_leaf_module_imports_no_area(leaf: str) -> None:
    code = (
        f"import json, sys; import {leaf}; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[:2][-1] in "
        f"{list(AREAS)!r} and m.startswith('g1stack.'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert json.loads(out) == [], f"importing {leaf} imported area modules"


def _imports(tree: ast.AST) -> list[str]:
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
            names += [f"{node.module}.{a.name}" for a in node.names]
    return names


def test_no_area_imports_a_root_command_module() -> None:
    """The root's command modules (g1stack.cli, g1stack.*_cli, g1stack.__main__) mount the areas: none is imported
    by an area, which takes what it shares from the leaves (or another shared root module such as yaml_io)."""
    mounting = {"g1stack.cli", "g1stack.__main__"} | {f"g1stack.{p.stem}" for p in (ROOT / "g1stack").glob("*_cli.py")}
    assert "g1stack.bench_cli" in mounting
    offenders = []
    for area in AREAS:
        for path in sorted((ROOT / area).rglob("*.py")):
            for name in _imports(ast.parse(path.read_text(), str(path))):
                if ".".join(name.split(".")[:2]) in mounting:
                    offenders.append(f"{path.relative_to(ROOT)} imports {name}")
    assert offenders == []


def test_the_scan_sees_a_root_import() -> None:
    """The scan above would catch both spellings (a scan that matches nothing passes for the wrong reason)."""
    tree = ast.parse("def f():\n    from g1stack.cli import HelpFormatter\n    import g1stack.cli\n")
    assert _imports(tree).count("g1stack.cli") == 2


def test_help_formatter_alias_kept_for_one_release() -> None:
    from g1stack.cli_format import HelpFormatter

    assert g1stack.cli.HelpFormatter is HelpFormatter


def test_one_error_base() -> None:
    from g1stack.contract.errors import G1StackError as from_contract
    from g1stack.errors import G1StackError

    assert from_contract is G1StackError
