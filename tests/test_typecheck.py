"""The type checker `make lint` runs (scripts/typecheck.py) follows g1stack.* imports into the mounted folders."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
FIXTURES = Path(__file__).parent / "typecheck_fixtures"

pytest.importorskip("mypy")


def _check(fixture: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(REPO / "scripts" / "typecheck.py"), str(FIXTURES / fixture)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_a_typed_use_of_another_areas_function_passes() -> None:
    result = _check("uses_contract.py")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Success: no issues found in 1 source file" in result.stdout


def test_a_misuse_of_another_areas_function_is_reported_at_its_line() -> None:
    result = _check("misuses_contract.py")
    assert result.returncode == 1, result.stdout + result.stderr
    errors = [line for line in result.stdout.splitlines() if ": error:" in line]
    assert len(errors) == 1, result.stdout
    # The checker read contract/motion.py through the g1stack.contract mount: it knows the parameter's type.
    assert "misuses_contract.py:12: error:" in errors[0]
    assert 'Argument 1 to "resample_times" has incompatible type "str"; expected "int"' in errors[0]
    assert "import-not-found" not in result.stdout


def test_errors_name_the_real_file_not_the_link_tree() -> None:
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import typecheck
    finally:
        sys.path.pop(0)
    mapping = typecheck.package_dirs(REPO / "pyproject.toml")
    assert typecheck.real_path("g1stack/deploy/loop.py:3: error: x", mapping) == "deploy/loop.py:3: error: x"
    assert typecheck.real_path("g1stack/cli.py:9: note: y", mapping) == "g1stack/cli.py:9: note: y"
    assert typecheck.real_path("Found 2 errors", mapping) == "Found 2 errors"
