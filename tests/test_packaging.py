"""Package layout and dependency direction (ARCHITECTURE.md): one namespace, deploy never loads training."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import g1stack

REPO = Path(__file__).resolve().parents[1]
AREAS = {"g1stack": "g1stack", "contract": "g1stack.contract", "sim": "g1stack.sim", "train": "g1stack.train",
         "deploy": "g1stack.deploy", "hw_drivers": "g1stack.hw_drivers"}  # fmt: skip
DATA_AREAS = {"configs": "g1stack.configs", "policies": "g1stack.policies"}
"""Folders packaged for their data (presets, shipped policies), read through g1stack.presets."""


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, check=False)


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-level lazy imports included)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_deploy_and_hw_drivers_never_load_torch_or_training_code() -> None:
    code = (
        "import json, sys\n"
        "import g1stack.deploy, g1stack.hw_drivers, g1stack.contract\n"
        "bad = sorted(m for m in sys.modules if m == 'torch' or m.startswith(('torch.', 'g1stack.train')))\n"
        "print(json.dumps(bad))\n"
    )
    proc = _run(code, REPO)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == []


def test_training_area_is_reachable_in_the_same_namespace() -> None:
    proc = _run("import g1stack.train, sys; print('g1stack.train' in sys.modules)", REPO)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "True"


def test_deploy_sources_never_import_torch_train_or_mujoco() -> None:
    for area in ("deploy", "hw_drivers"):
        for path in (REPO / area).rglob("*.py"):
            imported = _imports(path)
            assert not {m for m in imported if m.split(".")[0] == "torch"}, f"{path} imports torch"
            assert not {m for m in imported if m.startswith("g1stack.train")}, f"{path} imports g1stack.train"
            if area == "deploy":
                # mujoco reaches deploy only through the hw_drivers sim backend.
                assert "mujoco" not in {m.split(".")[0] for m in imported}, f"{path} imports mujoco"


def test_a_users_own_files_never_shadow_the_package(tmp_path: Path) -> None:
    for name in ("train", "sim", "contract", "deploy", "hw_drivers"):
        (tmp_path / f"{name}.py").write_text("raise SystemExit('shadowed by the user file')\n")
    code = (
        "import g1stack.train, g1stack.sim, g1stack.contract, g1stack.deploy, g1stack.hw_drivers\n"
        "print(g1stack.train.__file__)\n"
    )
    proc = _run(code, tmp_path)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert Path(proc.stdout.strip()).parent == REPO / "train"


def test_every_package_folder_is_listed_in_pyproject() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == {v: k for k, v in (AREAS | DATA_AREAS).items()}
    expected = set()
    for folder, package in AREAS.items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder).parts
            expected.add(".".join((package, *rel)))
    data_packages = set()
    for folder, package in DATA_AREAS.items():  # every folder of data is a package, or its files are left out
        for sub in (REPO / folder, *(p for p in (REPO / folder).rglob("*") if p.is_dir())):
            if sub.name != "__pycache__":
                data_packages.add(".".join((package, *sub.relative_to(REPO / folder).parts)))
    assert set(config["packages"]) == expected | data_packages
    missing_data = data_packages - set(config["package-data"])
    assert not missing_data, f"no package-data entry, so their files would not be installed: {sorted(missing_data)}"


def test_version_is_single_sourced() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "g1stack", "--version"], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert proc.stdout.strip() == f"g1stack {g1stack.__version__}"
