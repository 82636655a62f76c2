"""The bundled (generated) motions: valid, within the soft limits, feet on the floor; the library's cache."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.motion import MotionClip, load_motion, save_motion, validate_against_robot
from g1stack.contract.rotations import quat_conjugate, quat_mul
from g1stack.train.motion.fk import MotionKinematics
from g1stack.train.motion.generate import FEET, FPS, GENERATORS, source_text
from g1stack.train.motion.library import bundled_motion, bundled_motion_path, bundled_names, resolve_motion

FLOOR_TOL = 1e-3
"""Feet on the floor: the lowest collision point within 1 mm of z = 0 (m)."""


@pytest.mark.parametrize("name", list(GENERATORS))
def test_generated_motion_is_valid_and_within_the_soft_limits(
    name: str, generated: dict[str, MotionClip], kin: MotionKinematics
) -> None:
    clip = generated[name]
    assert clip.fps == FPS and 2.0 <= clip.duration_s <= 6.0
    assert clip.joint_names == kin.robot.joint_names and clip.body_names == kin.body_names
    assert clip.source == source_text(name)
    assert validate_against_robot(clip, kin.robot) == []  # no error, and no warning: inside the soft limits
    assert kin.check(clip, lin_vel_tol=1e-9, ang_vel_tol=1e-9).ok
    # starts and ends at rest in the default pose, so a policy can begin and finish standing
    for frame in (0, -1):
        np.testing.assert_allclose(clip.joint_pos[frame], kin.robot.default_pos, atol=1e-9)
        np.testing.assert_allclose(clip.joint_vel[frame], 0.0, atol=1e-6)
    # never below the floor, never floating away from it
    lowest = kin.lowest_point_z(clip)
    assert lowest.min() > -FLOOR_TOL and lowest.max() < FLOOR_TOL


@pytest.mark.parametrize("name", ["stand", "squat", "arm_wave"])
def test_feet_stay_flat_and_fixed_on_the_floor(name: str, generated: dict[str, MotionClip]) -> None:
    clip = generated[name]
    for foot in FEET:
        pos, quat, lin, _ = clip.body(foot)
        np.testing.assert_allclose(pos, np.tile(pos[0], (clip.num_frames, 1)), atol=1e-6)  # no sliding, no lifting
        tilt = quat_mul(quat_conjugate(quat[:1]), quat)
        np.testing.assert_allclose(np.abs(tilt[:, 0]), 1.0, atol=1e-9)  # orientation unchanged: flat as standing
        # velocities are J·q̇ with finite-difference q̇: zero up to O(dt²), well under a millimetre per second
        np.testing.assert_allclose(lin, 0.0, atol=1e-3)


def test_squat_lowers_the_pelvis_and_keeps_the_centre_of_mass_over_the_feet(
    generated: dict[str, MotionClip], kin: MotionKinematics
) -> None:
    import mujoco

    clip = generated["squat"]
    drop = clip.root_pos[0, 2] - clip.root_pos[:, 2].min()
    assert drop == pytest.approx(0.18, abs=1e-9)
    knee = clip.joint_pos[:, clip.joint_index("left_knee_joint")]
    assert knee.max() - knee[0] > 0.5  # a real squat, not a dip
    data = mujoco.MjData(kin.model)
    qpos = kin.qpos(clip)
    com_x = []
    for k in range(0, clip.num_frames, 10):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(kin.model, data)
        mujoco.mj_comPos(kin.model, data)
        com_x.append(data.subtree_com[1, 0])
    np.testing.assert_allclose(com_x, com_x[0], atol=1e-5)


def test_step_in_place_lifts_each_foot_in_turn(generated: dict[str, MotionClip]) -> None:
    clip = generated["step_in_place"]
    left, right = clip.body(FEET[0])[0], clip.body(FEET[1])[0]
    lift_left, lift_right = left[:, 2] - left[0, 2], right[:, 2] - right[0, 2]
    # 6 cm at the top of the step (sampled at 50 fps, so the peak may fall between frames)
    assert lift_left.max() == pytest.approx(0.06, abs=1e-3) and lift_right.max() == pytest.approx(0.06, abs=1e-3)
    assert np.all(np.minimum(lift_left, lift_right) < 1e-6)  # one foot always on the floor
    np.testing.assert_allclose(left[:, :2], np.tile(left[0, :2], (clip.num_frames, 1)), atol=1e-6)  # lands in place
    first_up = [int(np.argmax(lift > 0.01)) for lift in (lift_right, lift_left)]
    assert first_up[0] < first_up[1]  # the right foot lifts first (the weight shifts over the left one)


def test_arm_wave_moves_only_the_right_arm(generated: dict[str, MotionClip]) -> None:
    clip = generated["arm_wave"]
    moving = {n for i, n in enumerate(clip.joint_names) if np.ptp(clip.joint_pos[:, i]) > 1e-9}
    assert moving == {"right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint",
                      "right_elbow_joint"}  # fmt: skip
    hand, head = clip.body("right_wrist_yaw_link")[0], clip.body("torso_link")[0]
    assert (hand[:, 2] - head[:, 2]).max() > 0.2  # the hand goes up above the torso


# -- the library --------------------------------------------------------------------------------------------------


def test_bundled_motions_are_generated_once_into_the_cache(tmp_path: Path, kin: MotionKinematics) -> None:
    assert bundled_names() == tuple(GENERATORS)
    path = bundled_motion_path("stand", cache=tmp_path, kin=kin)
    assert path == tmp_path / "motions" / "stand.npz"
    stamp = path.stat().st_mtime_ns
    os.utime(path, ns=(stamp - 10**9, stamp - 10**9))  # so a rewrite would show
    clip = bundled_motion("stand", cache=tmp_path, kin=kin)
    assert path.stat().st_mtime_ns == stamp - 10**9  # current: not regenerated
    assert clip.source == source_text("stand")
    # a file from another generator version (or damaged) is regenerated
    save_motion(clip.replace(source="old generator"), path)
    assert bundled_motion("stand", cache=tmp_path, kin=kin).source == source_text("stand")
    path.write_bytes(b"damaged")
    assert load_motion(bundled_motion_path("stand", cache=tmp_path, kin=kin)).sha256 == clip.sha256
    with pytest.raises(KeyError, match="bundled: stand, squat"):
        bundled_motion_path("moonwalk", cache=tmp_path)


def test_resolve_motion_takes_files_or_bundled_names(tmp_path: Path, motion_cache: Path) -> None:
    file = save_motion(load_motion(motion_cache / "stand.npz"), tmp_path / "mine.npz")
    assert resolve_motion(file) == file
    from g1stack.contract.motion import MotionError

    with pytest.raises(MotionError, match="no such motion file, and no bundled motion"):
        resolve_motion(tmp_path / "nothing.npz")
