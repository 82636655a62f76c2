"""The robot's install: a fresh venv with only ``g1stack[deploy]`` at the locked versions runs the daemon's CLI and
imports every deploy and HAL module, and carries none of the training stack (docs/install.md).

Needs the package index (PyPI or the machine's pip mirror), like ``make install``; about a minute with a warm pip
cache. The venv is built once per session, from a wheel of this tree, so the packaged presets are checked too.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements" / "lock.txt"

TRAINING_ONLY = ("torch", "tensorboard", "mink", "daqp", "matplotlib", "mujoco", "tqdm", "qpsolvers")
"""Distributions the robot's install must not bring (the issue's list, plus what they pull in)."""

OPTIONAL_MODULES = {"mujoco", "cyclonedds", "can", "serial", "dynamixel_sdk"}
"""Top-level modules a deploy/HAL module may need from an extra that `.[deploy]` alone does not install."""

SLIM_MAX_MB = 500
"""The robot's venv, MB: 420 measured on 2026-12-22 (llvmlite 173 for numba, onnxruntime 78, numpy 73, numba 35,
onnx 21); a training package slipping in (torch alone is ~750 MB) breaks this bound before anyone looks."""

NOT_SOURCE = (".git", ".venv*", "build", "dist", "out", "runs", "*.egg-info", "__pycache__", ".*_cache", ".hypothesis")

pytestmark = pytest.mark.slow


def _run(args: list[str], **kwargs) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, check=False, timeout=900, **kwargs)


def _size_mb(folder: Path) -> float:
    total = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    return total / 1e6


@pytest.fixture(scope="module")
def slim_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("slim")
    # Built from a copy: setuptools builds in the source tree, and a build/ left there would leak into later wheels.
    source = root / "source"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(*NOT_SOURCE))
    wheels = root / "wheels"
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(wheels), str(source)])
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = wheels.glob("g1stack-*.whl")
    venv = root / "venv"
    made = _run([sys.executable, "-m", "venv", str(venv)])
    assert made.returncode == 0, made.stderr
    pip = [str(venv / "bin" / "python"), "-m", "pip", "--disable-pip-version-check", "--quiet"]
    installed = _run([*pip, "install", "-c", str(LOCK), f"g1stack[deploy] @ {wheel.as_uri()}"])
    assert installed.returncode == 0, installed.stderr[-3000:]
    return venv


def test_the_robot_install_carries_no_training_stack(slim_venv: Path) -> None:
    listed = _run([str(slim_venv / "bin" / "python"), "-m", "pip", "list", "--format", "json"])
    assert listed.returncode == 0, listed.stderr
    names = {row["name"].lower().replace("_", "-") for row in json.loads(listed.stdout)}
    assert {"onnxruntime", "numba", "numpy", "pyyaml", "g1stack"} <= names
    assert not names & set(TRAINING_ONLY), names & set(TRAINING_ONLY)
    size = _size_mb(slim_venv)
    print(f"robot venv: {size:.0f} MB")  # shown with -s; the closing notes quote it
    assert size < SLIM_MAX_MB


def test_the_deploy_commands_run(slim_venv: Path, tmp_path: Path) -> None:
    g1stack = str(slim_venv / "bin" / "g1stack")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    helped = _run([g1stack, "deploy", "--help"], cwd=tmp_path, env=env)
    assert helped.returncode == 0, helped.stderr
    assert "--profile" in helped.stdout and "--policy" in helped.stdout
    listed = _run([g1stack, "hw", "list", "--json"], cwd=tmp_path, env=env)
    assert listed.returncode == 0, listed.stderr
    rows = {row["name"]: row for row in json.loads(listed.stdout)}
    assert rows["composite"]["available"]
    assert not rows["sim"]["available"] and "pip install 'g1stack[sim]'" in rows["sim"]["reason"]
    assert not rows["can"]["available"] and "pip install 'g1stack[can]'" in rows["can"]["reason"]


def test_every_deploy_and_hal_module_imports(slim_venv: Path, tmp_path: Path) -> None:
    """Each module imports, or fails only for a bus or sim package its extra brings; never for torch or train."""
    code = textwrap.dedent(
        """
        import importlib, json, pkgutil, sys
        import g1stack.deploy, g1stack.hw_drivers
        results = {}
        for package in (g1stack.deploy, g1stack.hw_drivers):
            for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
                try:
                    importlib.import_module(info.name)
                    results[info.name] = None
                except ModuleNotFoundError as exc:
                    results[info.name] = exc.name
        heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "mujoco", "matplotlib"))
        print(json.dumps({"results": results, "heavy": heavy, "train": "g1stack.train" in sys.modules}))
        """
    )
    proc = _run([str(slim_venv / "bin" / "python"), "-c", code], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    results: dict[str, str | None] = report["results"]
    assert len(results) > 40  # every module was walked, not an empty package
    missing = {name: module for name, module in results.items() if module is not None}
    assert {m.split(".")[0] for m in missing.values()} <= OPTIONAL_MODULES, missing
    deploy_failures = {name for name in missing if name.startswith("g1stack.deploy.")}
    assert not deploy_failures, deploy_failures  # the daemon itself needs no extra beyond deploy
    assert report["heavy"] == [] and report["train"] is False


def test_presets_and_the_shipped_policy_are_packaged(slim_venv: Path, tmp_path: Path) -> None:
    code = (
        "import json; from g1stack import presets\n"
        "print(json.dumps({'train': presets.list_presets('train'), 'deploy': presets.list_presets('deploy'),\n"
        "  'policy': str(presets.shipped_policy_path()), 'profile': str(presets.resolve_preset('deploy', 'g1_real'))}))"
    )
    proc = _run([str(slim_venv / "bin" / "python"), "-c", code], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout)
    assert {"deepmimic_squat", "smoke", "amp_steering"} <= set(found["train"])
    assert {"g1_real", "sim_standing"} <= set(found["deploy"])
    for key in ("policy", "profile"):
        path = Path(found[key])
        assert path.is_file() and str(slim_venv) in str(path), path  # from the installed package, not the clone
    assert Path(found["policy"]).stat().st_size > 100_000  # the real ONNX, not a pointer
