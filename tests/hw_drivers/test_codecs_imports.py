"""The codecs stay pure: the standard library, numpy and g1stack's own contract/codecs, nothing else (no SDKs)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import g1stack.hw_drivers.codecs as codecs

ALLOWED_FIRST_PARTY = ("g1stack.contract", "g1stack.hw_drivers.codecs")


def test_codecs_import_only_stdlib_numpy_and_contract() -> None:
    folder = Path(codecs.__file__).parent
    for path in sorted(folder.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules = [node.module]
            else:
                continue
            for module in modules:
                top = module.split(".")[0]
                ok = top in sys.stdlib_module_names or top == "numpy" or module.startswith(ALLOWED_FIRST_PARTY)
                assert ok, f"{path.name} imports {module}"
