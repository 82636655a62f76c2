"""AMP's Φ(s) and ADD's Δ against a hand-built 2-joint, 2-body toy state (body 0 = root, body 1 = end-effector)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from g1stack.contract.motion import quat_exp
from g1stack.contract.rotations import quat_mul
from g1stack.train.adversarial.features import (
    add_delta,
    add_delta_dim,
    amp_feature_dim,
    amp_features,
    heading_frame,
    rotation_difference,
)
from g1stack.train.env.rewards import TrackingState

S45 = math.sqrt(0.5)
YAW90 = np.array([S45, 0.0, 0.0, S45])  # 90° about world z: the root faces world +y


def toy_state() -> TrackingState:
    """One env. Root at (1, 2, 0.8) facing +y, moving at 1.5 m/s along +y, spinning at 0.7 rad/s about z; the
    end-effector at (1, 4, 0.3), i.e. 2 m in front of the root and 0.5 m below it; joints (0.1, −0.2) rad at
    (1, 2) rad/s."""
    return TrackingState(
        joint_pos=np.array([[0.1, -0.2]]),
        joint_vel=np.array([[1.0, 2.0]]),
        root_pos=np.array([[1.0, 2.0, 0.8]]),
        root_quat=YAW90[None],
        root_ang_vel=np.array([[0.0, 0.0, 0.7]]),
        body_pos=np.array([[[1.0, 2.0, 0.8], [1.0, 4.0, 0.3]]]),
        body_quat=np.array([[YAW90, YAW90]]),
        body_lin_vel=np.array([[[0.0, 1.5, 0.0], [0.0, 1.5, 0.0]]]),
        body_ang_vel=np.array([[[0.0, 0.0, 0.7], [0.0, 0.0, 0.7]]]),
        com_pos=np.array([[1.0, 2.5, 0.6]]),
    )


def test_heading_frame_ignores_roll_and_pitch() -> None:
    c, s = heading_frame(YAW90[None])
    assert (c[0], s[0]) == pytest.approx((0.0, 1.0))
    # ZYX Euler angles: yaw 30°, pitch 0.2 rad, roll 0.4 rad (q = q_z ⊗ q_y ⊗ q_x). The body x-axis is
    # R_z R_y e_x (the roll about it leaves it alone), which the pitch tilts out of the ground plane but keeps
    # at yaw 30°: the heading is 30°.
    q = quat_mul(quat_exp(np.array([0.0, 0.0, math.radians(30)])), quat_exp(np.array([0.0, 0.2, 0.0])))
    q = quat_mul(q, quat_exp(np.array([0.4, 0.0, 0.0])))
    c, s = heading_frame(q[None])
    assert (c[0], s[0]) == pytest.approx((math.cos(math.radians(30)), math.sin(math.radians(30))))


def test_amp_features_of_the_toy_state() -> None:
    phi = amp_features(toy_state(), root_body=0, end_effectors=np.array([1]))
    # In the heading frame (x forward = world +y, y left = world −x, z up): end-effector (2, 0, −0.5) m, root
    # velocity (1.5, 0, 0) m/s forward, angular velocity (0, 0, 0.7) rad/s.
    expected = np.concatenate([[0.1, -0.2], [2.0, 0.0, -0.5], [1.5, 0.0, 0.0], [0.0, 0.0, 0.7], [1.0, 2.0]])
    assert phi.shape == (1, amp_feature_dim(2, 1)) == (1, 13)
    np.testing.assert_allclose(phi[0], expected, atol=1e-12)
    # The notes' ablation drops root and joint velocities: joint angles and end-effector positions remain.
    no_vel = amp_features(toy_state(), 0, np.array([1]), velocities=False)
    assert no_vel.shape == (1, amp_feature_dim(2, 1, velocities=False)) == (1, 5)
    np.testing.assert_allclose(no_vel[0], [0.1, -0.2, 2.0, 0.0, -0.5], atol=1e-12)


def test_amp_features_do_not_depend_on_where_the_character_is_or_which_way_it_faces() -> None:
    a = toy_state()
    turn = quat_exp(np.array([0.0, 0.0, 1.1]))  # rotate the whole scene 1.1 rad about z and move it
    shift = np.array([5.0, -3.0, 0.0])
    rot = lambda v: np.einsum("ij,...j->...i", _matrix(turn), v)  # noqa: E731
    b = dataclasses.replace(
        a,
        root_pos=rot(a.root_pos) + shift,
        root_quat=quat_mul(turn, a.root_quat),
        body_pos=rot(a.body_pos) + shift,
        body_quat=quat_mul(turn, a.body_quat),
        body_lin_vel=rot(a.body_lin_vel),
        body_ang_vel=rot(a.body_ang_vel),
        root_ang_vel=rot(a.root_ang_vel),
    )
    np.testing.assert_allclose(amp_features(b, 0, np.array([1])), amp_features(a, 0, np.array([1])), atol=1e-12)


def test_add_delta_is_zero_for_perfect_tracking() -> None:
    s = toy_state()
    delta = add_delta(s, s, root_body=0)
    assert delta.shape == (1, add_delta_dim(2, 2)) == (1, 20)
    np.testing.assert_array_equal(delta, 0.0)


def test_add_delta_of_the_toy_state_reference_minus_robot() -> None:
    robot = toy_state()
    ref = toy_state()
    ref.root_pos = ref.root_pos + np.array([0.1, 0.0, 0.0])
    ref.body_pos = ref.body_pos + np.array(
        [0.1, 0.0, 0.0]
    )  # whole body 0.1 m further along world x: local poses unchanged
    ref.body_quat = ref.body_quat.copy()
    ref.body_quat[0, 1] = quat_mul(quat_exp(np.array([0.3, 0.0, 0.0])), YAW90)  # end-effector tilted 0.3 rad about x
    ref.body_lin_vel = ref.body_lin_vel.copy()
    ref.body_lin_vel[0, 0] = [0.0, 2.0, 0.0]  # the root 0.5 m/s faster forward (world +y = local x)
    ref.joint_vel = np.array([[1.5, 2.0]])
    delta = add_delta(ref, robot, root_body=0)
    expected = np.concatenate(
        [
            [0.1, 0.0, 0.0],  # root position, global, m
            [0.0, 0.0, 0.0],  # root rotation, rad
            [0.0, 0.0, 0.0],  # end-effector position in the local frame, m
            [0.3, 0.0, 0.0],  # end-effector rotation, global rotation vector of q̂ ⊗ q*, rad
            [0.5, 0.0, 0.0, 0.0, 0.0, 0.0],  # root linear / angular velocity, local frame
            [0.5, 0.0],  # joint velocities, rad/s
        ]
    )
    np.testing.assert_allclose(delta[0], expected, atol=1e-12)
    # Reference minus robot: swapping the roles flips every sign.
    np.testing.assert_allclose(add_delta(robot, ref, 0)[0], -expected, atol=1e-12)


def test_rotation_difference_is_the_shorter_way_round() -> None:
    a = quat_exp(np.array([0.0, 0.0, 3.0]))
    b = quat_exp(np.array([0.0, 0.0, -3.0]))
    # 3 − (−3) = 6 rad about z is −(2π − 6) = −0.283 rad the short way; q and −q are the same rotation.
    np.testing.assert_allclose(rotation_difference(a, b), [0.0, 0.0, 6.0 - 2 * math.pi], atol=1e-12)
    np.testing.assert_allclose(rotation_difference(a, -a), 0.0, atol=1e-12)


def _matrix(q: np.ndarray) -> np.ndarray:
    from g1stack.contract.rotations import quat_to_matrix

    return quat_to_matrix(q)
