"""Forward kinematics of motion clips on the sim G1: body poses and velocities, the consistency check, body orders."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.motion import MotionClip, MotionError, clip_from_positions
from g1stack.contract.rotations import quat_apply_inverse, quat_from_axis_angle
from g1stack.train.motion.fk import (
    MotionKinematics,
    breadth_first_body_names,
    breadth_first_joint_names,
    model_body_names,
)

# Isaac Lab's G1 articulation body order, as BeyondMimic NPZ files store it (the `body_names` a BeyondMimic run
# prints for the G1; shared/reference/algorithms.md §2: "BM NPZs are in PhysX breadth-first body order").
ISAAC_BODY_ORDER = (
    "pelvis", "left_hip_pitch_link", "right_hip_pitch_link", "waist_yaw_link", "left_hip_roll_link",
    "right_hip_roll_link", "waist_roll_link", "left_hip_yaw_link", "right_hip_yaw_link", "torso_link",
    "left_knee_link", "right_knee_link", "left_shoulder_pitch_link", "right_shoulder_pitch_link",
    "left_ankle_pitch_link", "right_ankle_pitch_link", "left_shoulder_roll_link", "right_shoulder_roll_link",
    "left_ankle_roll_link", "right_ankle_roll_link", "left_shoulder_yaw_link", "right_shoulder_yaw_link",
    "left_elbow_link", "right_elbow_link", "left_wrist_roll_link", "right_wrist_roll_link",
    "left_wrist_pitch_link", "right_wrist_pitch_link", "left_wrist_yaw_link", "right_wrist_yaw_link",
)  # fmt: skip


def moving_clip(kin: MotionKinematics, frames: int = 12) -> MotionClip:
    """Every joint and the root moving (root tilted and turning), bodies filled by FK."""
    t = np.arange(frames) / 50.0
    rng = np.random.default_rng(3)
    joint_pos = kin.robot.default_pos + 0.3 * np.sin(3.0 * t[:, None] + rng.uniform(0.0, 6.0, kin.robot.num_joints))
    axis = np.array([0.3, 0.4, np.sqrt(0.75)])
    root_quat = quat_from_axis_angle(axis, 0.2 + 1.5 * t)
    clip = clip_from_positions(50.0, kin.robot.joint_names, joint_pos, np.stack([t, 0.3 * t, 0.7 + 0.1 * t], 1),
                               root_quat)  # fmt: skip
    return kin.fill_bodies(clip)


def test_body_orders(kin: MotionKinematics) -> None:
    assert model_body_names(kin.model)[:3] == ("pelvis", "left_hip_pitch_link", "left_hip_roll_link")  # depth-first
    assert breadth_first_body_names(kin.model) == ISAAC_BODY_ORDER
    assert sorted(ISAAC_BODY_ORDER) == sorted(kin.body_names)
    joints = breadth_first_joint_names(kin.model, kin.robot)
    assert joints[:4] == ("left_hip_pitch_joint", "right_hip_pitch_joint", "waist_yaw_joint", "left_hip_roll_joint")
    assert sorted(joints) == sorted(kin.robot.joint_names)


def test_qvel_holds_the_root_angular_velocity_in_the_pelvis_frame(kin: MotionKinematics) -> None:
    clip = moving_clip(kin)
    qvel = kin.qvel(clip)
    a = kin.idx.root_qvel_adr
    np.testing.assert_allclose(qvel[:, a : a + 3], clip.root_lin_vel)
    np.testing.assert_allclose(qvel[:, a + 3 : a + 6], quat_apply_inverse(clip.root_quat, clip.root_ang_vel))
    np.testing.assert_array_equal(qvel[:, kin.idx.qvel_adr], clip.joint_vel)


def test_bodies_equal_mujoco_at_every_frame(kin: MotionKinematics) -> None:
    clip = moving_clip(kin)
    qpos, qvel = kin.qpos(clip), kin.qvel(clip)
    data = mujoco.MjData(kin.model)
    res = np.zeros(6)
    for k in (0, 5, 11):
        data.qpos[:], data.qvel[:] = qpos[k], qvel[k]
        mujoco.mj_forward(kin.model, data)
        for i, name in enumerate(clip.body_names):
            body = kin.model.body(name).id
            np.testing.assert_allclose(clip.body_pos_w[k, i], data.xpos[body], atol=1e-12)  # type: ignore[index]
            np.testing.assert_allclose(clip.body_quat_w[k, i], data.xquat[body], atol=1e-12)  # type: ignore[index]
            # the body frame origin's velocity, world axes (mjOBJ_XBODY; mjOBJ_BODY would be the COM's)
            mujoco.mj_objectVelocity(kin.model, data, mujoco.mjtObj.mjOBJ_XBODY, body, res, 0)
            np.testing.assert_allclose(clip.body_ang_vel_w[k, i], res[:3], atol=1e-10)  # type: ignore[index]
            np.testing.assert_allclose(clip.body_lin_vel_w[k, i], res[3:], atol=1e-10)  # type: ignore[index]
    pelvis = clip.body_index("pelvis")
    np.testing.assert_allclose(clip.body_pos_w[:, pelvis], clip.root_pos, atol=1e-12)  # type: ignore[index]
    np.testing.assert_allclose(clip.body_lin_vel_w[:, pelvis], clip.root_lin_vel, atol=1e-12)  # type: ignore[index]
    np.testing.assert_allclose(clip.body_ang_vel_w[:, pelvis], clip.root_ang_vel, atol=1e-12)  # type: ignore[index]


def test_body_velocities_agree_with_finite_differences_of_the_positions(kin: MotionKinematics) -> None:
    clip = moving_clip(kin, frames=40)
    fd = np.gradient(clip.body_pos_w, clip.dt, axis=0)  # type: ignore[arg-type]
    # second-order accurate: the difference is O(dt² · jerk), well under 1 cm/s inside the clip
    assert np.abs(fd[1:-1] - clip.body_lin_vel_w[1:-1]).max() < 0.01  # type: ignore[index]


def test_consistency_check_passes_its_own_fk(kin: MotionKinematics) -> None:
    report = kin.check(moving_clip(kin), lin_vel_tol=1e-9, ang_vel_tol=1e-9)
    assert report.ok and report.issues == ()
    assert report.pos_err.max() < 1e-12 and report.rot_err.max() < 1e-7
    assert report.as_dict()["ok"] is True


def test_swapped_body_labels_are_caught_and_named(kin: MotionKinematics) -> None:
    clip = moving_clip(kin)
    names = list(clip.body_names)
    a, b = names.index("left_knee_link"), names.index("right_wrist_yaw_link")
    names[a], names[b] = names[b], names[a]  # the data stays, the labels swap
    report = kin.check(clip.replace(body_names=tuple(names)))
    assert not report.ok
    messages = [i.message for i in report.issues if i.field == "body_pos_w"]
    assert len(messages) == 2
    assert any("'left_knee_link'" in m and "follows FK of 'right_wrist_yaw_link'" in m for m in messages)
    assert any(i.field == "body_quat_w" for i in report.issues)


def test_wrong_joint_data_is_caught(kin: MotionKinematics) -> None:
    clip = moving_clip(kin)
    q = clip.joint_pos.copy()
    q[6, clip.joint_index("left_knee_joint")] += 0.3  # the stored bodies no longer follow from the joints
    report = kin.check(clip.replace(joint_pos=q))
    assert not report.ok
    worst = report.as_dict()["worst_pos_m"]
    assert worst["body"] in ("left_ankle_pitch_link", "left_ankle_roll_link") and worst["frame"] == 6  # type: ignore[index]
    assert "frame 6" in report.issues[0].message


def test_a_subset_of_bodies_and_no_bodies(kin: MotionKinematics) -> None:
    clip = moving_clip(kin)
    subset = clip.with_body_order(("torso_link", "left_ankle_roll_link"))
    assert kin.check(subset).ok
    assert kin.fill_bodies(subset, subset.body_names).body_names == subset.body_names
    bare = clip_from_positions(50.0, clip.joint_names, clip.joint_pos, clip.root_pos, clip.root_quat)
    report = kin.check(bare)
    assert report.ok and report.pos_err.size == 0
    with pytest.raises(MotionError, match="no bodies \\['head_link'\\]"):
        kin.bodies(clip, ["head_link"])


def test_joints_are_mapped_by_name(kin: MotionKinematics) -> None:
    clip = moving_clip(kin)
    shuffled = clip.with_joint_order(tuple(reversed(clip.joint_names)))
    np.testing.assert_array_equal(kin.qpos(shuffled), kin.qpos(clip))
    np.testing.assert_array_equal(kin.bodies(shuffled).pos, clip.body_pos_w)


def test_a_clip_for_another_variant_is_refused(waist_locked_model: mujoco.MjModel) -> None:
    locked = MotionKinematics(waist_locked_model, g1_robot_spec("g1_29dof_waist_locked"))
    t = np.arange(3) / 50.0
    clip = clip_from_positions(50.0, g1_robot_spec().joint_names, np.zeros((3, 29)), np.zeros((3, 3)) + t[:, None],
                               np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))  # fmt: skip
    with pytest.raises(MotionError, match="waist_roll_joint") as info:
        locked.qpos(clip)
    assert info.value.field == "joint_names"


def test_lowest_point_of_the_default_pose_is_on_the_floor(kin: MotionKinematics) -> None:
    from g1stack.sim.g1_model import standing_pose

    qpos, _ = standing_pose(kin.model, kin.robot)
    a = kin.idx.root_qpos_adr
    clip = clip_from_positions(50.0, kin.robot.joint_names, np.tile(qpos[kin.idx.qpos_adr], (2, 1)),
                               np.tile(qpos[a : a + 3], (2, 1)), np.tile(qpos[a + 3 : a + 7], (2, 1)))  # fmt: skip
    np.testing.assert_allclose(kin.lowest_point_z(clip), 0.0, atol=1e-12)
