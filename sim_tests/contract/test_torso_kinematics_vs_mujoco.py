"""contract.torso_kinematics against MuJoCo: the chain constants against the official MJCF, and the torso pose
against ``mj_kinematics`` of the G1 model for random configurations of every G1 variant."""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np
import pytest

from g1stack.contract import g1_robot_spec, g1_variants
from g1stack.contract.rotations import quat_apply, quat_apply_inverse, quat_conjugate, quat_mul
from g1stack.contract.torso_kinematics import (
    ANCHOR_BODY,
    TORSO_CHAIN,
    WAIST_JOINT_NAMES,
    torso_pos_in_pelvis,
    torso_pos_in_pelvis_floats,
    torso_pose_reference,
    torso_quat_w,
    torso_quat_w_floats,
)
from g1stack.sim.g1_model import ROOT_BODY, build_g1_model

N_CONFIGS = 256
MAX_ANGLE_ERROR = 1e-9  # rad
MAX_POS_ERROR = 1e-12  # m


@functools.cache
def _model(variant: str) -> mujoco.MjModel:
    return build_g1_model(g1_robot_spec(variant))


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of a* ⊗ b, rad, robust near 0 (atan2 of the vector and scalar parts). Shape: (N,)."""
    d = quat_mul(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(d[:, 1:], axis=1), np.abs(d[:, 0]))


def _check_chain_in(model: mujoco.MjModel, locked: frozenset[str] = frozenset()) -> None:
    for link in TORSO_CHAIN:
        body = model.body(link.body)
        assert model.body(int(body.parentid[0])).name == link.parent, link.body
        assert tuple(body.pos) == link.pos, link.body
        assert tuple(body.quat) == link.quat, link.body
        if link.joint in locked:  # deleted by sim.g1_model: the body is welded to its parent at angle 0
            assert body.jntnum[0] == 0, link.body
            continue
        assert body.jntnum[0] == 1, link.body
        joint = model.joint(int(body.jntadr[0]))
        assert joint.name == link.joint
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE, link.joint
        assert tuple(joint.axis) == link.axis, link.joint
        assert tuple(joint.pos) == (0.0, 0.0, 0.0), link.joint  # the hinge turns about the body origin


def test_chain_constants_equal_the_official_mjcf(official_mjcf: Path) -> None:
    model = mujoco.MjModel.from_xml_path(str(official_mjcf))
    assert model.body(TORSO_CHAIN[0].parent).name == ROOT_BODY
    assert model.jnt_type[int(model.body(ROOT_BODY).jntadr[0])] == mujoco.mjtJoint.mjJNT_FREE
    _check_chain_in(model)


@pytest.mark.parametrize("variant", g1_variants())
def test_chain_constants_hold_in_the_built_model(variant: str) -> None:
    robot = g1_robot_spec(variant)
    _check_chain_in(_model(variant), frozenset(WAIST_JOINT_NAMES) - set(robot.joint_names))


def _random_configurations(model: mujoco.MjModel, variant: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random qpos rows (free joint: any position and unit quaternion of either sign; every hinge uniform in its
    range) and the waist angles they hold (0.0 for the joints the variant locks). Shapes: (N, nq), (N, 3)."""
    rng = np.random.default_rng(seed)
    qpos = np.zeros((N_CONFIGS, model.nq))
    quat = rng.normal(size=(N_CONFIGS, 4))
    qpos[:, 0:3] = rng.uniform(-2.0, 2.0, size=(N_CONFIGS, 3))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            lo, hi = model.jnt_range[j]
            qpos[:, model.jnt_qposadr[j]] = rng.uniform(lo, hi, size=N_CONFIGS)
    names = set(g1_robot_spec(variant).joint_names)
    waist = np.zeros((N_CONFIGS, 3))
    for k, name in enumerate(WAIST_JOINT_NAMES):
        if name in names:
            waist[:, k] = qpos[:, model.joint(name).qposadr[0]]
    return qpos, waist


@pytest.mark.parametrize("variant", g1_variants())
def test_torso_pose_equals_mj_kinematics(variant: str) -> None:
    model = _model(variant)
    data = mujoco.MjData(model)
    qpos, waist = _random_configurations(model, variant, seed=len(variant))
    pelvis_id, torso_id = model.body(ROOT_BODY).id, model.body(ANCHOR_BODY).id
    mj_quat, mj_pos_w = np.empty((N_CONFIGS, 4)), np.empty((N_CONFIGS, 3))
    for i in range(N_CONFIGS):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_array_equal(data.xquat[pelvis_id], qpos[i, 3:7])  # the IMU body's orientation, as read
        mj_quat[i], mj_pos_w[i] = data.xquat[torso_id], data.xpos[torso_id]
    pelvis_quat, pelvis_pos = qpos[:, 3:7], qpos[:, 0:3]
    mj_pos_in_pelvis = quat_apply_inverse(pelvis_quat, mj_pos_w - pelvis_pos)

    quat, pos = torso_quat_w(pelvis_quat, waist), torso_pos_in_pelvis(waist)
    ref_quat, ref_pos = torso_pose_reference(pelvis_quat, waist)
    floats_quat = np.array(
        [torso_quat_w_floats(p.tolist(), w.tolist()) for p, w in zip(pelvis_quat, waist, strict=True)]
    )
    floats_pos = np.array([torso_pos_in_pelvis_floats(w.tolist()) for w in waist])
    for name, q, p in (("batched", quat, pos), ("floats", floats_quat, floats_pos), ("reference", ref_quat, ref_pos)):
        angle = float(np.max(_angle_between(mj_quat, q)))
        assert angle < MAX_ANGLE_ERROR, (name, angle)
        # Same sign as MuJoCo's xquat, component by component (not just the same rotation).
        assert float(np.max(np.abs(q - mj_quat))) < 1e-12, name
        assert float(np.max(np.abs(p - mj_pos_in_pelvis))) < MAX_POS_ERROR, name
        world = pelvis_pos + quat_apply(pelvis_quat, p)
        assert float(np.max(np.abs(world - mj_pos_w))) < MAX_POS_ERROR, name
