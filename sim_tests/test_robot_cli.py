"""``g1stack robot info|view``: the joint table matches the constants; view explains a missing display."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from g1stack.cli import main
from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER, g1_robot_spec

_REFERENCE_KEYS = ("lower", "upper", "effort", "velocity", "kp", "kd", "action_scale", "default_pos")


def test_info_json_lists_29_joints_in_sdk_order(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    joints = info["joints"]
    assert len(joints) == 29
    assert [j["name"] for j in joints] == list(G1_JOINT_NAMES_SDK_ORDER)
    assert [j["sdk_index"] for j in joints] == list(range(29))
    robot = g1_robot_spec()
    for row, jspec in zip(joints, robot.joints, strict=True):
        for key in _REFERENCE_KEYS:
            assert row[key] == getattr(jspec, key), (jspec.name, key)  # exact: JSON keeps full precision
    assert [j["soft_lower"] for j in joints] == robot.soft_lower.tolist()
    assert [j["soft_upper"] for j in joints] == robot.soft_upper.tolist()
    assert info["physics"]["timestep"] == 0.005
    # spot checks against shared/reference/g1_interface.md
    knee = joints[3]
    assert (knee["lower"], knee["upper"], knee["effort"], knee["velocity"]) == (-0.087267, 2.8798, 139.0, 20.0)
    assert knee["kp"] == pytest.approx(99.10, abs=0.01)
    assert knee["kd"] == pytest.approx(6.309, abs=0.001)
    assert knee["action_scale"] == pytest.approx(0.351, abs=5e-4)
    assert knee["default_pos"] == 0.669


def test_info_json_waist_locked(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "info", "--json", "--variant", "g1_29dof_waist_locked"]) == 0
    info = json.loads(capsys.readouterr().out)
    names = [j["name"] for j in info["joints"]]
    assert len(names) == 27
    assert "waist_roll_joint" not in names
    assert info["mode_machine"] == 6


def test_info_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "info"]) == 0
    out = capsys.readouterr().out
    for name in G1_JOINT_NAMES_SDK_ORDER:
        assert name in out
    assert "--json" in out  # says where the full precision is


def test_info_needs_neither_mujoco_nor_the_assets(tmp_path: Path) -> None:
    code = (
        "import sys; from g1stack.cli import main; rc = main(['robot', 'info', '--json']); "
        "assert 'mujoco' not in sys.modules, 'robot info imported mujoco'; sys.exit(rc)"
    )
    env = {"G1STACK_CACHE_DIR": str(tmp_path / "empty-cache"), "HOME": str(tmp_path), "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["joints"]) == 29


def test_view_without_a_display_says_so(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr("platform.system", lambda: "Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["robot", "view"]) == 1
    err = capsys.readouterr().err
    assert "no display" in err
    assert "g1stack robot render" in err


def test_robot_help_has_examples(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["robot"], ["robot", "info"], ["robot", "view"], ["robot", "render"]):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--help"])
        assert exit_info.value.code == 0
        assert "examples:" in capsys.readouterr().out, argv


def test_render_with_an_mjcf_lacking_a_joint_fails_clearly(
    mjcf_without_left_knee: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = mjcf_without_left_knee
    out = tmp_path / "never.png"
    assert main(["robot", "render", "--mjcf", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("g1stack: error: ")
    assert "left_knee_joint" in err
    assert str(path) in err
    assert not out.exists()
