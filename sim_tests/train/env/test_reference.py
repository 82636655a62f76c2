"""ReferenceMotions: clips packed into one table, looked up per (clip, tick) with the last row held, bodies and
joints matched by name, resampled to the control rate, the centre of mass per row from the model, and the MuJoCo
(qpos, qvel) of reference state initialisation."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from g1stack.contract.motion import MotionClip, MotionError
from g1stack.contract.robot_spec import RobotSpec
from g1stack.sim.g1_model import ROOT_BODY, G1Indices
from g1stack.train.env.reference import ReferenceMotions
from g1stack.train.env.tracking_env import load_clips
from g1stack.train.env.tracking_model import TRACKED_BODIES

CONTROL_DT = 0.02  # s: 50 Hz, the env's default policy period


@pytest.fixture(scope="module")
def clips() -> dict[str, MotionClip]:
    """The bundled clips at 50 fps: stand 151 frames (3 s), arm_wave and squat 201 frames (4 s)."""
    loaded, names = load_clips(["stand", "arm_wave", "squat"])
    return dict(zip(names, loaded, strict=True))


@pytest.fixture(scope="module")
def idx(g1_model: mujoco.MjModel, robot: RobotSpec) -> G1Indices:
    return G1Indices.from_model(g1_model, robot)


def _reference(
    clip_list: list[MotionClip],
    model: mujoco.MjModel,
    idx: G1Indices,
    robot: RobotSpec,
    body_names: tuple[str, ...] = TRACKED_BODIES,
    weights: list[float] | None = None,
) -> ReferenceMotions:
    names = [f"clip{i}" for i in range(len(clip_list))]
    return ReferenceMotions(
        clip_list,
        names,
        robot.joint_names,
        body_names,
        CONTROL_DT,
        model,
        idx.root_qpos_adr,
        idx.qpos_adr,
        weights=weights,
    )


def test_two_clips_pack_into_one_table_with_offsets(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    stand, wave = clips["stand"], clips["arm_wave"]
    ref = _reference([stand, wave], g1_model, idx, robot, weights=[3.0, 1.0])
    assert ref.num_clips == 2
    np.testing.assert_array_equal(ref.num_ticks, [151, 201])
    np.testing.assert_array_equal(ref.offsets, [0, 151])  # clip 1 starts after clip 0's 151 rows
    np.testing.assert_allclose(ref.weights, [0.75, 0.25])  # 3 : 1 normalised
    assert [c.duration_s for c in ref.clips] == [3.0, 4.0]  # (151 − 1) / 50, (201 − 1) / 50
    assert ref.clips[1].sha256 == wave.sha256
    # Envs on different clips, one lookup: clip 1 tick 7 is wave frame 7, clip 0 tick 7 is stand frame 7.
    state = ref.state(np.array([1, 0]), np.array([7, 7]))
    np.testing.assert_array_equal(state.joint_pos[0], wave.joint_pos[7])
    np.testing.assert_array_equal(state.joint_pos[1], stand.joint_pos[7])
    np.testing.assert_array_equal(state.root_pos[0], wave.root_pos[7])
    assert state.body_pos.shape == (2, len(TRACKED_BODIES), 3)
    np.testing.assert_array_equal(ref.root_lin_vel(np.array([1]), np.array([7]))[0], wave.root_lin_vel[7])


def test_rows_hold_the_last_row_past_the_end(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    stand, wave = clips["stand"], clips["arm_wave"]
    ref = _reference([stand, wave], g1_model, idx, robot)
    # clip 0: rows 0…150; clip 1: rows 151…351 (151 + 200). Past the end the last row is held.
    rows = ref.rows(np.array([0, 0, 0, 1, 1, 1]), np.array([0, 150, 1000, 0, 200, 250]))
    np.testing.assert_array_equal(rows, [0, 150, 150, 151, 351, 351])
    held = ref.state(np.array([1]), np.array([10_000]))
    np.testing.assert_array_equal(held.joint_pos[0], wave.joint_pos[-1])
    np.testing.assert_array_equal(held.body_quat[0], ref.state(np.array([1]), np.array([200])).body_quat[0])


def test_state_follows_the_requested_body_and_joint_order(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    wave = clips["arm_wave"]
    # A clip storing its bodies and joints in reversed order: the lookups must go by name.
    scrambled = wave.with_body_order(tuple(reversed(wave.body_names))).with_joint_order(
        tuple(reversed(wave.joint_names))
    )
    assert scrambled.body_names[0] != wave.body_names[0]
    ref = _reference([scrambled], g1_model, idx, robot)
    k = 120
    state = ref.state(np.array([0]), np.array([k]))
    for i, name in enumerate(TRACKED_BODIES):
        pos, quat, lin, ang = wave.body(name)
        np.testing.assert_array_equal(state.body_pos[0, i], pos[k], err_msg=name)
        np.testing.assert_array_equal(state.body_quat[0, i], quat[k], err_msg=name)
        np.testing.assert_array_equal(state.body_lin_vel[0, i], lin[k], err_msg=name)
        np.testing.assert_array_equal(state.body_ang_vel[0, i], ang[k], err_msg=name)
    np.testing.assert_array_equal(state.joint_pos[0], wave.joint_pos[k])  # canonical (robot) order again
    np.testing.assert_array_equal(state.joint_vel[0], wave.joint_vel[k])


def test_a_clip_without_a_tracked_body_is_refused_by_name(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    wave = clips["arm_wave"]
    no_torso = wave.with_body_order(tuple(b for b in wave.body_names if b != "torso_link"))
    with pytest.raises(MotionError, match="torso_link"):
        _reference([no_torso], g1_model, idx, robot)


def test_bad_construction_arguments_are_refused(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    stand = clips["stand"]
    with pytest.raises(MotionError, match="at least one"):
        _reference([], g1_model, idx, robot)
    with pytest.raises(ValueError, match="weights"):
        _reference([stand, stand], g1_model, idx, robot, weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="weights"):
        _reference([stand, stand], g1_model, idx, robot, weights=[0.0, 0.0])
    with pytest.raises(ValueError, match="names"):
        ReferenceMotions([stand], ["a", "b"], robot.joint_names, TRACKED_BODIES, CONTROL_DT, g1_model, 0, idx.qpos_adr)


def test_a_30_fps_clip_is_resampled_to_50_hz(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    wave = clips["arm_wave"]
    slow = wave.replace(fps=30.0)  # the same 201 frames, now 1/30 s apart: 200/30 = 6.67 s
    ref = _reference([slow], g1_model, idx, robot)
    # ⌊(T − 1)·50/30⌋ + 1 = ⌊200·5/3⌋ + 1 = ⌊333.3⌋ + 1 = 334 rows; the last one at 333/50 = 6.66 s.
    expected_rows = math.floor((slow.num_frames - 1) * 50 / 30) + 1
    assert expected_rows == 334
    np.testing.assert_array_equal(ref.num_ticks, [334])
    assert ref.clips[0].duration_s == pytest.approx(6.66)
    assert ref.clips[0].sha256 == slow.sha256  # the source clip's hash, not the resampled copy's
    # Row k lies at source frame 0.6·k. Row 5 → frame 3 exactly; row 3 → frame 1.8 = 0.2·f1 + 0.8·f2.
    s5 = ref.state(np.array([0]), np.array([5]))
    np.testing.assert_allclose(s5.joint_pos[0], wave.joint_pos[3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s5.root_quat[0], wave.root_quat[3], rtol=0, atol=1e-12)
    s3 = ref.state(np.array([0]), np.array([3]))
    np.testing.assert_allclose(s3.joint_pos[0], 0.2 * wave.joint_pos[1] + 0.8 * wave.joint_pos[2], atol=1e-12)
    # Stored velocities are interpolated (velocities="interpolate"), not recomputed.
    np.testing.assert_allclose(s3.joint_vel[0], 0.2 * wave.joint_vel[1] + 0.8 * wave.joint_vel[2], atol=1e-12)
    np.testing.assert_allclose(
        s3.body_pos[0, 0], 0.2 * wave.body("pelvis")[0][1] + 0.8 * wave.body("pelvis")[0][2], atol=1e-12
    )


def test_centre_of_mass_per_row_is_the_root_subtree_com(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    squat = clips["squat"]
    ref = _reference([squat], g1_model, idx, robot)
    k = 100  # mid-squat: knees bent, the COM well away from the pelvis origin
    # Hand check, independent of mj_comPos: COM = Σ m_b·x_b / Σ m_b over the bodies under the pelvis, with x_b each
    # body's inertial-frame position from forward kinematics.
    data = mujoco.MjData(g1_model)
    data.qpos[:] = g1_model.qpos0
    r = idx.root_qpos_adr
    data.qpos[r : r + 3] = squat.root_pos[k]
    data.qpos[r + 3 : r + 7] = squat.root_quat[k]
    data.qpos[idx.qpos_adr] = squat.joint_pos[k]
    mujoco.mj_kinematics(g1_model, data)
    pelvis = mujoco.mj_name2id(g1_model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    under = g1_model.body_rootid == pelvis
    mass = g1_model.body_mass[under]
    com = (mass[:, None] * data.xipos[under]).sum(axis=0) / mass.sum()
    got = ref.state(np.array([0]), np.array([k])).com_pos[0]
    np.testing.assert_allclose(got, com, rtol=0, atol=1e-9)
    assert np.linalg.norm(got - squat.root_pos[k]) > 0.01  # it is not the pelvis origin
    # The COM follows the motion: standing (frame 0) and squatting differ in height.
    assert abs(ref.state(np.array([0]), np.array([0])).com_pos[0, 2] - got[2]) > 0.05


def test_qpos_qvel_put_the_root_angular_velocity_in_the_pelvis_frame(
    clips: dict[str, MotionClip], g1_model: mujoco.MjModel, idx: G1Indices, robot: RobotSpec
) -> None:
    stand = clips["stand"]
    t = stand.num_frames
    h = math.sqrt(0.5)
    # Pelvis yawed +90°, spinning about world x at 1 rad/s. R maps body x → world y, so Rᵀ·(1, 0, 0) = (0, −1, 0).
    turned = stand.replace(
        root_quat=np.tile([h, 0.0, 0.0, h], (t, 1)),
        root_ang_vel=np.tile([1.0, 0.0, 0.0], (t, 1)),
        root_lin_vel=np.tile([0.2, 0.0, 0.0], (t, 1)),
    )
    ref = _reference([turned], g1_model, idx, robot)
    qpos, qvel = ref.qpos_qvel(
        np.array([0, 0]),
        np.array([4, 500]),  # tick 500 holds the last row (150)
        g1_model.nq,
        g1_model.nv,
        idx.root_qpos_adr,
        idx.root_qvel_adr,
        idx.qpos_adr,
        idx.qvel_adr,
        g1_model.qpos0,
    )
    assert qpos.shape == (2, g1_model.nq) and qvel.shape == (2, g1_model.nv)
    r, v = idx.root_qpos_adr, idx.root_qvel_adr
    np.testing.assert_array_equal(qpos[0, r : r + 3], stand.root_pos[4])
    np.testing.assert_array_equal(qpos[0, r + 3 : r + 7], [h, 0.0, 0.0, h])
    np.testing.assert_array_equal(qpos[0, idx.qpos_adr], stand.joint_pos[4])
    np.testing.assert_array_equal(qpos[1, idx.qpos_adr], stand.joint_pos[150])
    np.testing.assert_array_equal(qvel[:, v : v + 3], [[0.2, 0.0, 0.0]] * 2)  # linear: world frame, as stored
    np.testing.assert_allclose(qvel[:, v + 3 : v + 6], [[0.0, -1.0, 0.0]] * 2, atol=1e-12)
    np.testing.assert_array_equal(qvel[0, idx.qvel_adr], stand.joint_vel[4])
