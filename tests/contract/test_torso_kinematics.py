"""Torso (anchor) pose from the pelvis IMU and the waist: hand-worked values, the three forms against each other.

The comparison with MuJoCo's own kinematics of the G1 model is in sim_tests/contract/.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from g1stack.contract import g1_robot_spec, g1_variants
from g1stack.contract import torso_kinematics as tk
from g1stack.contract.rotations import quat_mul, quat_to_matrix
from g1stack.contract.torso_kinematics import (
    TORSO_CHAIN,
    WAIST_JOINT_NAMES,
    torso_pos_in_pelvis,
    torso_pos_in_pelvis_floats,
    torso_pose_reference,
    torso_quat_w,
    torso_quat_w_floats,
)

S = math.sqrt(0.5)
ROLL_LINK_OFFSET = (-0.0039635, 0.0, 0.044)  # g1.xml: <body name="waist_roll_link" pos="-0.0039635 0 0.044">


def _random_quats(n: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _random_waist(n: int, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    # Within the joint limits (yaw ±2.618, roll/pitch ±0.52) times scale; the functions themselves clamp nothing.
    return rng.uniform(-1.0, 1.0, size=(n, 3)) * np.array([2.618, 0.52, 0.52]) * scale


def _one(q: tuple[float, ...]) -> np.ndarray:
    return np.array([q], dtype=np.float64)


# -- hand-worked values ---------------------------------------------------------------------------------------------


def test_zero_waist_gives_the_pelvis_composed_with_the_fixed_offsets() -> None:
    pelvis = _random_quats(64, np.random.default_rng(0))
    # The fixed body quats of the chain: all identity in the official model, so the torso is the pelvis, exactly.
    offset = _one(TORSO_CHAIN[0].quat)
    for link in TORSO_CHAIN[1:]:
        offset = quat_mul(offset, _one(link.quat))
    np.testing.assert_array_equal(offset, [[1.0, 0.0, 0.0, 0.0]])
    got = torso_quat_w(pelvis, np.zeros((64, 3)))
    np.testing.assert_array_equal(got, quat_mul(pelvis, offset))
    np.testing.assert_array_equal(got, pelvis)


@pytest.mark.parametrize("theta", [0.3, -1.2, math.pi / 2, 2.618])
def test_pure_waist_yaw_turns_the_torso_about_the_pelvis_z_axis(theta: float) -> None:
    # Identity pelvis: q = (cos θ/2, 0, 0, sin θ/2), and the torso's forward axis is (cos θ, sin θ, 0).
    got = torso_quat_w(_one((1.0, 0.0, 0.0, 0.0)), np.array([[theta, 0.0, 0.0]]))
    np.testing.assert_allclose(got, [[math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)]], rtol=0, atol=1e-16)
    np.testing.assert_allclose(quat_to_matrix(got)[0][:, 0], [math.cos(theta), math.sin(theta), 0.0], atol=1e-15)
    # Any pelvis: the same rotation, about the pelvis's own z (applied on the right).
    pelvis = _random_quats(16, np.random.default_rng(1))
    got = torso_quat_w(pelvis, np.tile([theta, 0.0, 0.0], (16, 1)))
    np.testing.assert_allclose(got, quat_mul(pelvis, _one((math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)))))


@pytest.mark.parametrize(
    ("waist", "expected"),
    [
        # Roll alone about x, pitch alone about y (identity pelvis): (cos θ/2, sin θ/2 · axis).
        ((0.0, 0.4, 0.0), (math.cos(0.2), math.sin(0.2), 0.0, 0.0)),
        ((0.0, 0.0, -0.5), (math.cos(-0.25), 0.0, math.sin(-0.25), 0.0)),
        # Yaw 90° then pitch 90°: (S, 0, 0, S) ⊗ (S, 0, S, 0) = (½, −½, ½, ½). Pitch turns the torso's forward axis
        # e_x to −e_z in the yawed frame, and yaw leaves −e_z alone: the torso faces straight down.
        ((math.pi / 2, 0.0, math.pi / 2), (0.5, -0.5, 0.5, 0.5)),
        # Yaw 90° then roll 90°: (S, 0, 0, S) ⊗ (S, S, 0, 0) = (½, ½, ½, ½), 120° about (1, 1, 1). The roll turns the
        # torso's up axis e_z to −e_y in the yawed frame; the yaw then takes −e_y to +e_x.
        ((math.pi / 2, math.pi / 2, 0.0), (0.5, 0.5, 0.5, 0.5)),
    ],
)
def test_identity_pelvis_hand_worked(waist: tuple[float, float, float], expected: tuple[float, ...]) -> None:
    got = torso_quat_w(_one((1.0, 0.0, 0.0, 0.0)), np.array([waist]))
    np.testing.assert_allclose(got, [expected], rtol=0, atol=2e-16)


def test_hand_worked_axes_of_the_composed_rotations() -> None:
    r = quat_to_matrix(torso_quat_w(_one((1.0, 0.0, 0.0, 0.0)), np.array([[math.pi / 2, 0.0, math.pi / 2]])))[0]
    np.testing.assert_allclose(r[:, 0], [0.0, 0.0, -1.0], atol=1e-15)  # forward points down
    r = quat_to_matrix(torso_quat_w(_one((1.0, 0.0, 0.0, 0.0)), np.array([[math.pi / 2, math.pi / 2, 0.0]])))[0]
    np.testing.assert_allclose(r[:, 2], [1.0, 0.0, 0.0], atol=1e-15)  # up points along world x


def test_torso_position_in_the_pelvis_frame() -> None:
    x, _, z = ROLL_LINK_OFFSET
    # Zero waist: the waist_roll_link offset (torso_link shares its origin).
    np.testing.assert_array_equal(torso_pos_in_pelvis(np.zeros((1, 3))), [[x, 0.0, z]])
    # Roll and pitch turn the torso about its own origin: no effect on the position.
    np.testing.assert_array_equal(torso_pos_in_pelvis(np.array([[0.0, 0.5, -0.5]])), [[x, 0.0, z]])
    # Yaw 90° about the pelvis z: (x, 0) → (0, x).
    np.testing.assert_allclose(torso_pos_in_pelvis(np.array([[math.pi / 2, 0.3, 0.1]])), [[0.0, x, z]], atol=1e-18)


# -- invariants -----------------------------------------------------------------------------------------------------


def test_unit_norm_and_sign_follows_the_pelvis() -> None:
    rng = np.random.default_rng(2)
    pelvis, waist = _random_quats(1000, rng), _random_waist(1000, rng)
    got = torso_quat_w(pelvis, waist)
    assert np.max(np.abs(np.linalg.norm(got, axis=1) - 1.0)) < 1e-15
    np.testing.assert_array_equal(torso_quat_w(-pelvis, waist), -got)


def test_fast_forms_equal_the_reference_chain_walk() -> None:
    rng = np.random.default_rng(3)
    pelvis, waist = _random_quats(500, rng), _random_waist(500, rng, scale=1.2)
    ref_quat, ref_pos = torso_pose_reference(pelvis, waist)
    # Same products (the fast forms leave out the exact zeros); only the sines and cosines may come from different
    # libraries (numpy's vs the C library's), hence a tolerance of a few ulp rather than equality.
    np.testing.assert_allclose(torso_quat_w(pelvis, waist), ref_quat, rtol=0, atol=1e-15)
    np.testing.assert_allclose(torso_pos_in_pelvis(waist), ref_pos, rtol=0, atol=1e-17)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_float_form_is_bit_identical_to_the_batched_rows(dtype: type) -> None:
    rng = np.random.default_rng(4)
    n = 400
    pelvis = _random_quats(n, rng).astype(dtype)
    waist = _random_waist(n, rng, scale=1.5).astype(dtype)  # beyond the limits too: nothing depends on them
    waist[:5] = 0.0  # exact zeros and special angles
    waist[5] = (math.pi, -math.pi, math.pi / 2)
    batched_quat, batched_pos = torso_quat_w(pelvis, waist), torso_pos_in_pelvis(waist)
    for i in range(n):
        quat = torso_quat_w_floats(pelvis[i].tolist(), waist[i].tolist())
        pos = torso_pos_in_pelvis_floats(waist[i].tolist())
        assert all(type(v) is float for v in (*quat, *pos))
        assert quat == tuple(batched_quat[i].tolist()), i
        assert pos == tuple(batched_pos[i].tolist()), i


def test_out_buffer_aliasing_and_dtype() -> None:
    rng = np.random.default_rng(5)
    pelvis, waist = _random_quats(8, rng), _random_waist(8, rng)
    expected = torso_quat_w(pelvis, waist)
    buf = pelvis.copy()
    assert torso_quat_w(buf, waist, out=buf) is buf  # out may alias the input
    np.testing.assert_array_equal(buf, expected)
    out32 = np.empty((8, 4), np.float32)
    torso_quat_w(pelvis, waist, out=out32)
    np.testing.assert_array_equal(out32, expected.astype(np.float32))
    pos = np.empty((8, 3))
    assert torso_pos_in_pelvis(waist, out=pos) is pos
    np.testing.assert_array_equal(pos, torso_pos_in_pelvis(waist))


def test_empty_batch() -> None:
    assert torso_quat_w(np.empty((0, 4)), np.empty((0, 3))).shape == (0, 4)
    assert torso_pos_in_pelvis(np.empty((0, 3))).shape == (0, 3)


@pytest.mark.parametrize(
    ("pelvis_shape", "waist_shape", "match"),
    [
        ((4,), (1, 3), r"pelvis_quat_wxyz must have shape \(N, 4\), got \(4,\)"),
        ((2, 3), (2, 3), r"pelvis_quat_wxyz must have shape \(N, 4\), got \(2, 3\)"),
        ((2, 4), (2, 2), r"waist_q must have shape \(N, 3\), got \(2, 2\)"),
        ((2, 4), (3,), r"waist_q must have shape \(N, 3\), got \(3,\)"),
        ((2, 4), (3, 3), r"waist_q has 3 rows, pelvis_quat_wxyz has 2"),
    ],
)
def test_shape_errors(pelvis_shape: tuple[int, ...], waist_shape: tuple[int, ...], match: str) -> None:
    pelvis, waist = np.zeros(pelvis_shape), np.zeros(waist_shape)
    with pytest.raises(ValueError, match=match):
        torso_quat_w(pelvis, waist)
    with pytest.raises(ValueError, match=match):
        torso_pose_reference(pelvis, waist)


def test_out_and_position_shape_errors() -> None:
    with pytest.raises(ValueError, match=r"out has shape \(2, 3\), expected \(2, 4\)"):
        torso_quat_w(np.zeros((2, 4)), np.zeros((2, 3)), out=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"waist_q must have shape \(N, 3\), got \(3,\)"):
        torso_pos_in_pelvis(np.zeros(3))
    with pytest.raises(ValueError, match=r"out has shape \(2, 4\), expected \(2, 3\)"):
        torso_pos_in_pelvis(np.zeros((2, 3)), out=np.zeros((2, 4)))
    with pytest.raises(ValueError):
        torso_quat_w_floats((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # unpacking: not enough values


# -- the constants --------------------------------------------------------------------------------------------------


def test_waist_joints_are_g1_joints_and_locked_variants_lock_only_waist_roll_pitch() -> None:
    assert WAIST_JOINT_NAMES == ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
    assert set(WAIST_JOINT_NAMES) <= set(g1_robot_spec("g1_29dof").joint_names)
    for variant in g1_variants():
        absent = set(WAIST_JOINT_NAMES) - set(g1_robot_spec(variant).joint_names)
        # Absent waist joints are passed as 0.0 (welded there); without the yaw the torso would not follow the waist.
        assert absent <= {"waist_roll_joint", "waist_pitch_joint"}, variant


def test_chain_is_connected_from_the_pelvis_to_the_torso() -> None:
    assert TORSO_CHAIN[0].parent == "pelvis"
    assert TORSO_CHAIN[-1].body == tk.ANCHOR_BODY == "torso_link"
    for parent, child in itertools.pairwise(TORSO_CHAIN):
        assert child.parent == parent.body
    for link in TORSO_CHAIN:
        assert math.isclose(math.hypot(*link.axis), 1.0) and math.isclose(math.hypot(*link.quat), 1.0)


def test_constants_the_fast_forms_cannot_express_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    tilted = dataclasses.replace(TORSO_CHAIN[2], quat=(S, 0.0, S, 0.0))
    monkeypatch.setattr(tk, "TORSO_CHAIN", (*TORSO_CHAIN[:2], tilted))
    with pytest.raises(RuntimeError, match="torso_pose_reference"):
        tk._check_fast_form_structure()
