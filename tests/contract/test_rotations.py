"""Quaternion helpers: hand-worked rotations and the identities between the batched functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from g1stack.contract.rotations import (
    projected_gravity,
    quat_apply,
    quat_apply_inverse,
    quat_conjugate,
    quat_from_axis_angle,
    quat_mul,
    quat_to_matrix,
)

S = math.sqrt(0.5)


@pytest.mark.parametrize(
    ("quat", "expected"),
    [
        # Upright: gravity straight down the body z axis.
        ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
        # Pitch +90° about y, q = (cos 45°, 0, sin 45°, 0): the body x axis now points down (R e_x = (0, 0, −1)),
        # so gravity lies along +x in the body frame: g_b = (2(wy − xz), −2(yz + wx), 2(x² + y²) − 1) = (1, 0, 0).
        ((S, 0.0, S, 0.0), (1.0, 0.0, 0.0)),
        # Roll +90° about x: the body z axis points along world −y, body y along world +z → g_b = (0, −1, 0).
        ((S, S, 0.0, 0.0), (0.0, -1.0, 0.0)),
        # Yaw only: gravity unchanged.
        ((S, 0.0, 0.0, S), (0.0, 0.0, -1.0)),
        # Upside down (180° about x): gravity along +z of the body.
        ((0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ],
)
def test_projected_gravity_hand_worked(quat: tuple[float, ...], expected: tuple[float, ...]) -> None:
    got = projected_gravity(np.array([quat]))
    np.testing.assert_allclose(got, [expected], atol=1e-15)


def test_quat_apply_rotates_x_into_y_for_yaw_90() -> None:
    q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(math.pi / 2))
    np.testing.assert_allclose(quat_apply(q, np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_apply_inverse(q, np.array([0.0, 1.0, 0.0])), [1.0, 0.0, 0.0], atol=1e-15)


def _random_quats(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_batched_functions_agree_with_the_rotation_matrix() -> None:
    q = _random_quats(256, 1)
    v = np.random.default_rng(2).normal(size=(256, 3))
    r = quat_to_matrix(q)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, v), quat_apply(q, v), atol=1e-12)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", r, v), quat_apply_inverse(q, v), atol=1e-12)
    np.testing.assert_allclose(projected_gravity(q), quat_apply_inverse(q, np.array([0.0, 0.0, -1.0])), atol=1e-12)
    # R is a proper rotation.
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_quat_mul_composes_rotations_and_conjugate_inverts() -> None:
    a, b = _random_quats(64, 3), _random_quats(64, 4)
    np.testing.assert_allclose(quat_to_matrix(quat_mul(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12)
    identity = quat_mul(quat_conjugate(a), a)
    np.testing.assert_allclose(identity, np.tile([1.0, 0.0, 0.0, 0.0], (64, 1)), atol=1e-12)


def test_out_buffer_is_written_and_checked() -> None:
    q = _random_quats(8, 5)
    out = np.empty((8, 3))
    assert projected_gravity(q, out=out) is out
    np.testing.assert_allclose(out, projected_gravity(q))
    with pytest.raises(ValueError, match=r"out has shape \(8, 4\), expected \(8, 3\)"):
        projected_gravity(q, out=np.empty((8, 4)))
