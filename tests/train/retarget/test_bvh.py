"""BVH reader: a small synthetic file with known angles → hand-computed world positions; every error path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from g1stack.train.retarget.bvh import CMU_UNIT_M, BvhError, parse_bvh, read_bvh

# Root "Hips" (6 channels, Zrotation Yrotation Xrotation), child "Knee" offset (0, -2, 0) with Xrotation only,
# End Site offset (0, 0, 1). Units: 1 file unit = 0.5 m in the tests that set unit_m=0.5.
HIERARCHY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Knee
  {
    OFFSET 0 -2 0
    CHANNELS 1 Xrotation
    End Site
    {
      OFFSET 0 0 1
    }
  }
}
MOTION
"""


def bvh_text(frames: list[str], count: int | None = None, frame_time: str = "0.5") -> str:
    n = len(frames) if count is None else count
    return HIERARCHY + f"Frames: {n}\nFrame Time: {frame_time}\n" + "\n".join(frames) + "\n"


# frame 0: everything zero; frame 1: root at (1, 2, 3), root Yrotation 90°, knee Xrotation 90°
FRAMES = ["0 0 0 0 0 0 0", "1 2 3 0 90 0 90"]


def test_skeleton_channels_and_end_sites() -> None:
    m = parse_bvh(bvh_text(FRAMES), up="z")
    sk = m.skeleton
    assert sk.names == ("Hips", "Knee", "Knee_end")
    assert sk.parents.tolist() == [-1, 0, 1]
    assert sk.channels[1] == ("Xrotation",) and sk.channels[2] == ()
    assert sk.num_channels == 7
    assert m.fps == pytest.approx(2.0)  # Frame Time 0.5 s
    np.testing.assert_allclose(sk.offsets[1], [0, -2, 0])


def test_forward_kinematics_hand_computed_in_file_axes() -> None:
    # up="z" keeps the file axes (identity); unit_m = 0.5 m per unit.
    pos = parse_bvh(bvh_text(FRAMES), unit_m=0.5, up="z").positions()
    # frame 0: Hips (0,0,0); Knee = offset (0,-2,0)·0.5 = (0,-1,0); end = knee + (0,0,1)·0.5 = (0,-1,0.5)
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [0, -1, 0], [0, -1, 0.5]], atol=1e-12)
    # frame 1: root at (1,2,3)·0.5 = (0.5,1,1.5); R_root = Ry(90°) maps (x,y,z) → (z, y, −x):
    #   knee offset (0,-2,0) → (0,-2,0) (on the y axis) → knee at (0.5, 0, 1.5).
    #   knee R = Ry(90°)·Rx(90°); Rx(90°) maps the end offset (0,0,1) → (0,-1,0); Ry keeps it: (0,-1,0)·0.5
    #   → end at (0.5, -0.5, 1.5).
    np.testing.assert_allclose(pos[1], [[0.5, 1.0, 1.5], [0.5, 0.0, 1.5], [0.5, -0.5, 1.5]], atol=1e-12)


def test_y_up_file_becomes_z_up_world() -> None:
    # A Y-up file's (x, y, z) becomes world (z, x, y): the −y knee offset points down (−z) in the world.
    pos = parse_bvh(bvh_text(FRAMES), unit_m=0.5, up="y").positions()
    np.testing.assert_allclose(pos[0, 1], [0.0, 0.0, -1.0], atol=1e-12)
    # root translation (1, 2, 3)·0.5 → world (1.5, 0.5, 1.0)
    np.testing.assert_allclose(pos[1, 0], [1.5, 0.5, 1.0], atol=1e-12)
    # rotations stay proper: a Y-up file's right-handed frame maps to a right-handed world frame
    rot = parse_bvh(bvh_text(FRAMES), up="y").forward_kinematics()[1]
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


def test_channel_order_matters() -> None:
    # Zrotation 90 then Xrotation 90 (R = Rz·Rx) differs from Xrotation then Zrotation (R = Rx·Rz).
    zx = HIERARCHY.replace(
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
        "CHANNELS 5 Xposition Yposition Zposition Zrotation Xrotation",
    )
    text = zx + "Frames: 1\nFrame Time: 0.1\n0 0 0 90 90 0\n"
    pos = parse_bvh(text, up="z").positions()[0]
    # knee offset (0,-2,0): Rx(90°) → (0,0,-2); Rz(90°) → (0,0,-2)  (on z): knee at (0, 0, -2)
    np.testing.assert_allclose(pos[1], [0, 0, -2], atol=1e-12)
    xz = HIERARCHY.replace(
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
        "CHANNELS 5 Xposition Yposition Zposition Xrotation Zrotation",
    )
    pos2 = parse_bvh(xz + "Frames: 1\nFrame Time: 0.1\n0 0 0 90 90 0\n", up="z").positions()[0]
    # Rz(90°): (0,-2,0) → (2,0,0); Rx(90°) keeps x: knee at (2, 0, 0)
    np.testing.assert_allclose(pos2[1], [2, 0, 0], atol=1e-12)


def test_to_source_keeps_names_rate_and_parents() -> None:
    src = parse_bvh(bvh_text(FRAMES), unit_m=0.5, up="z", path="x/a.bvh").to_source()
    assert src.joint_names == ("Hips", "Knee", "Knee_end")
    assert src.fps == pytest.approx(2.0)
    assert src.bones == ((1, 0), (2, 1))
    assert "a.bvh" in src.source


@pytest.mark.parametrize(
    ("frames", "count", "message"),
    [
        (FRAMES[:1], 2, r":19: the header says 2 frames but the file has 1 frame line\(s\)"),
        ([*FRAMES, "0 0 0 0 0 0 0"], 2, r":21: 1 line\(s\) after the 2 frames"),
        (["0 0 0 0 0 0"], None, r":19: frame 0 has 6 values, expected 7"),
        (["0 0 0 0 0 abc 0"], None, r":19: frame 0: 'abc' is not a number"),
        (["0 0 0 0 nan 0 0"], None, r":19: frame 0: Yrotation of joint 'Hips' is not finite"),
        (["0 0 0 0 0 0 inf"], None, r":19: frame 0: Xrotation of joint 'Knee' is not finite"),
    ],
)
def test_bad_motion_sections_name_the_line(frames: list[str], count: int | None, message: str) -> None:
    with pytest.raises(BvhError, match=r"clip\.bvh" + message):
        parse_bvh(bvh_text(frames, count), path="clip.bvh")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("CHANNELS 1 Xrotation", "CHANNELS 1 Wrotation"), r":9: unknown channel 'Wrotation'"),
        (lambda t: t.replace("CHANNELS 1 Xrotation", "CHANNELS 2 Xrotation Xrotation"), r"appears twice"),
        (lambda t: t.replace("OFFSET 0 -2 0", "OFFSET 0 x 0"), r":8: OFFSET y of joint 'Knee' must be a number"),
        (lambda t: t.replace("MOTION\n", ""), r"no MOTION section"),
        (lambda t: t.replace("Frame Time: 0.5", "Frame Time: 0"), r"'Frame Time:' must be > 0 s"),
        (lambda t: t.replace("Frames: 2", "Frames: two"), r"'Frames:' must be a whole number"),
        (lambda t: t.replace("  }\n}\nMOTION", "  }\nMOTION"), r"the file ends early: expected JOINT, End Site"),
        (lambda t: t.replace("JOINT Knee", "JOINT Hips"), r"duplicate joint names \['Hips'\]"),
    ],
)
def test_bad_hierarchies_are_clear(edit, message: str) -> None:
    with pytest.raises(BvhError, match=message):
        parse_bvh(edit(bvh_text(FRAMES)), path="clip.bvh")


def test_read_bvh_missing_file(tmp_path: Path) -> None:
    with pytest.raises(BvhError, match="no such file"):
        read_bvh(tmp_path / "none.bvh")


def test_cmu_unit() -> None:
    # 1 CMU unit = 1/0.45 inch = 0.0254 / 0.45 m
    assert pytest.approx(0.056444, abs=1e-6) == CMU_UNIT_M


def test_a_skeleton_nested_too_deep_is_refused_with_its_line_not_a_recursion_error() -> None:
    depth = 3000  # the issue's probe: a bare RecursionError before
    joints = "".join(f"JOINT j{i}\n{{\nOFFSET 0 0 1\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(depth))
    text = (
        "HIERARCHY\nROOT hips\n{\nOFFSET 0 0 0\n"
        + "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        + joints
        + "}\n" * (depth + 1)
        + "MOTION\nFrames: 1\nFrame Time: 0.01\n"
        + " ".join(["0"] * (6 + 3 * depth))
        + "\n"
    )
    with pytest.raises(BvhError, match=r"deep.bvh:\d+: joint 'j199' is nested 201 deep, more than the 200 levels"):
        parse_bvh(text, path="deep.bvh")
