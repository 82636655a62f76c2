"""``g1stack motion list|info|validate|import|view|render``, through ``register`` on a local parser."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.errors import G1StackError
from g1stack.contract.motion import MotionClip, load_motion, motion_arrays, resample, save_motion, write_npz
from g1stack.sim.png import read_png_size
from g1stack.train.motion import cli, library
from g1stack.train.motion.fk import MotionKinematics
from g1stack.train.motion.importers import export_bm_npz, write_g1_csv


def run(*argv: str) -> int:
    """What ``g1stack motion …`` does once mounted: parse, run the handler, G1StackError → one line, status 2."""
    parser = argparse.ArgumentParser(prog="g1stack")
    cli.register(parser.add_subparsers(dest="area", metavar="COMMAND", required=True))
    args = parser.parse_args(list(argv))
    try:
        return int(args.handler(args) or 0)
    except G1StackError as exc:
        print(f"g1stack: error: {exc}", file=sys.stderr)
        return 2


@pytest.fixture(autouse=True)
def _cached_motions_and_model(monkeypatch: pytest.MonkeyPatch, motion_cache: Path, kin: MotionKinematics) -> None:
    """Bundled motions from the session's folder (never the user's cache); the session's G1 model, unless a test
    asks for the real model loading (``real_model``)."""
    monkeypatch.setattr(library, "bundled_dir", lambda cache=None: motion_cache)
    monkeypatch.setattr(cli, "_kinematics", lambda args: kin)


@pytest.fixture
def squat(motion_cache: Path) -> MotionClip:
    return load_motion(motion_cache / "squat.npz")


def test_list(capsys: pytest.CaptureFixture[str], motion_cache: Path) -> None:
    assert run("motion", "list", "--json") == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == ["stand", "squat", "arm_wave", "step_in_place"]
    assert all(r["generated"] and Path(r["path"]).parent == motion_cache for r in rows)
    assert run("motion", "list") == 0
    assert "squat" in capsys.readouterr().out


def test_info(capsys: pytest.CaptureFixture[str], squat: MotionClip) -> None:
    assert run("motion", "info", "squat", "--json") == 0
    info = json.loads(capsys.readouterr().out)
    assert info["fps"] == 50.0 and info["num_frames"] == squat.num_frames and info["sha256"] == squat.sha256
    assert info["joint_names"] == list(squat.joint_names) and len(info["joint_pos_max"]) == 29
    assert run("motion", "info", "squat") == 0
    out = capsys.readouterr().out
    assert "201 frames at 50 fps" in out and "left_knee_joint" in out and "--json" in out
    assert run("motion", "info", "no_such_motion") == 2
    assert "no bundled motion of that name" in capsys.readouterr().err


def test_validate_a_good_clip(capsys: pytest.CaptureFixture[str]) -> None:
    assert run("motion", "validate", "squat") == 0
    assert "valid (structure, names, limits, forward kinematics" in capsys.readouterr().out
    assert run("motion", "validate", "squat", "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["errors"] == [] and report["fk"]["worst_pos_m"]["error"] < 1e-9


def test_validate_reports_limits_and_fk(
    capsys: pytest.CaptureFixture[str], squat: MotionClip, kin: MotionKinematics, tmp_path: Path
) -> None:
    q = squat.joint_pos.copy()
    q[100, squat.joint_index("left_knee_joint")] = 3.0  # beyond the hard limit 2.8798
    beyond = save_motion(kin.fill_bodies(squat.replace(joint_pos=q)), tmp_path / "beyond.npz")
    assert run("motion", "validate", str(beyond)) == 1
    out = capsys.readouterr().out
    assert "INVALID" in out and "'left_knee_joint' is 3.0000 rad at frame 100" in out and "hard upper" in out

    names = list(squat.body_names)
    names[1], names[7] = names[7], names[1]  # two bodies mislabelled
    swapped = save_motion(squat.replace(body_names=tuple(names)), tmp_path / "swapped.npz")
    assert run("motion", "validate", str(swapped), "--json") == 1
    report = json.loads(capsys.readouterr().out)
    assert not report["ok"] and any("from forward kinematics" in e for e in report["errors"])
    assert run("motion", "validate", str(swapped), "--no-fk") == 0  # only the FK check sees a mislabelled body
    capsys.readouterr()

    tampered = motion_arrays(squat)
    tampered["root_pos"] = tampered["root_pos"] + 0.01
    assert run("motion", "validate", str(write_npz(tmp_path / "t.npz", tampered))) == 1
    assert "edited or damaged" in capsys.readouterr().out


def test_validate_against_another_variant_builds_that_model(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, motion_cache: Path
) -> None:
    monkeypatch.undo()  # the real _kinematics: --variant picks the robot and its model
    monkeypatch.setattr(library, "bundled_dir", lambda cache=None: motion_cache)
    assert run("motion", "validate", "stand", "--variant", "g1_29dof_waist_locked") == 1
    assert "waist_roll_joint" in capsys.readouterr().out


def test_import_csv(capsys: pytest.CaptureFixture[str], squat: MotionClip, tmp_path: Path) -> None:
    long = resample(squat, 260.0)  # > 1000 frames: shows progress
    src = write_g1_csv(long, tmp_path / "long.csv")
    out = tmp_path / "long.npz"
    assert run("motion", "import", str(src), "--fps", "260", "-o", str(out)) == 0  # format from the suffix
    captured = capsys.readouterr()
    assert f"{long.num_frames} frames at 260 fps" in captured.out
    assert f"importing long.csv: {long.num_frames}/{long.num_frames} frames" in captured.err
    clip = load_motion(out)
    np.testing.assert_allclose(clip.joint_pos, long.joint_pos, atol=1e-12)
    assert run("motion", "validate", str(out)) == 0
    capsys.readouterr()

    assert run("motion", "import", str(src), "--format", "csv", "--fps", "260", "--fps-out", "50", "-o", str(out)) == 0
    assert load_motion(out).fps == 50.0
    capsys.readouterr()
    assert run("motion", "import", str(src), "--body-names", "isaac", "-o", str(out)) == 2
    assert "are for --format npz" in capsys.readouterr().err


def test_import_npz(
    capsys: pytest.CaptureFixture[str], squat: MotionClip, kin: MotionKinematics, tmp_path: Path
) -> None:
    src = export_bm_npz(squat, tmp_path / "bm.npz", kin, with_names=False)
    out = tmp_path / "out.npz"
    assert run("motion", "import", str(src), "--format", "npz", "-o", str(out)) == 2
    err = capsys.readouterr().err
    assert "has no body_names" in err and "--body-names isaac" in err and not out.exists()
    assert run("motion", "import", str(src), "--body-names", "isaac", "--joint-names", "isaac", "-o", str(out)) == 0
    imported = load_motion(out)
    assert imported.body_names == squat.body_names
    np.testing.assert_allclose(imported.body_pos_w, squat.body_pos_w, atol=1e-12)  # type: ignore[arg-type]
    np.testing.assert_allclose(imported.joint_vel, squat.joint_vel, atol=1e-12)
    capsys.readouterr()
    assert run("motion", "import", str(src), "--body-names", "mujoco", "--joint-names", "isaac", "-o", str(out)) == 2
    assert "matches forward kinematics with --body-names isaac" in capsys.readouterr().err
    (tmp_path / "m.bvh").write_text("")
    assert run("motion", "import", str(tmp_path / "m.bvh"), "-o", str(out)) == 2
    assert "--format csv or --format npz" in capsys.readouterr().err


def test_view_without_a_display_suggests_render(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr("platform.system", lambda: "Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert run("motion", "view", "squat") == 1
    err = capsys.readouterr().err
    assert "no display" in err and "g1stack motion render squat" in err


@pytest.mark.slow
def test_render_contact_sheet_and_separate_frames(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "sheet.png"
    size = ("--width", "48", "--height", "40")
    assert run("motion", "render", "arm_wave", "--frames", "2", *size, "-o", str(out)) == 0
    assert read_png_size(out.read_bytes()) == (96, 40)  # two frames side by side
    assert "frames [0, 200]" in capsys.readouterr().out
    assert run("motion", "render", "arm_wave", "--frames", "2", "--separate", *size, "-o", str(out)) == 0
    assert read_png_size((tmp_path / "sheet_200.png").read_bytes()) == (48, 40)


def test_contact_sheet_layout() -> None:
    images = [np.full((2, 3, 3), v, dtype=np.uint8) for v in (10, 20, 30)]
    sheet = cli.contact_sheet(images, columns=2)
    assert sheet.shape == (4, 6, 3)
    assert sheet[0, 0, 0] == 10 and sheet[0, 3, 0] == 20 and sheet[2, 0, 0] == 30 and sheet[2, 3, 0] == 255


def test_help_has_examples(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["motion"], ["motion", "import"], ["motion", "validate"], ["motion", "render"]):
        with pytest.raises(SystemExit):
            run(*argv, "--help")
        assert "examples:" in capsys.readouterr().out
