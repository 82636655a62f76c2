"""Batched quaternion helpers (numpy), shared by the observation terms of training and deploy.

Convention, everywhere in g1stack: a quaternion is ``(w, x, y, z)``, scalar first, Hamilton product, unit norm
(as MuJoCo ``qpos``/``xquat`` and the G1 IMU report it); a body orientation quaternion rotates vectors from the body
frame into the world frame (``v_world = q ⊗ v_body ⊗ q*``). Inputs are not renormalised: pass unit quaternions.

Every function takes arrays with any leading batch shape: quaternions ``(..., 4)``, vectors ``(..., 3)``, and
broadcasts between them. ``out=`` lets a caller write into a preallocated buffer.

The ``*_floats`` variants do the same for one quaternion given as Python floats (deploy's N = 1). They perform the
same IEEE double operations in the same order as the batched functions, so their results are bit-identical to a
float64 row of the batched result (elementwise +, −, × are correctly rounded in numpy and CPython alike); they exist
because a dozen numpy calls on 1-element arrays cost ~10 µs per tick, the Python arithmetic well under 1 µs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _as_float(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a if a.dtype.kind == "f" else a.astype(np.float64)


def _result(out: np.ndarray | None, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype=dtype)
    if out.shape != shape:
        raise ValueError(f"out has shape {out.shape}, expected {shape}")
    return out


def quat_conjugate(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Conjugate (= inverse for unit quaternions) ``(w, −x, −y, −z)``.

    Shape: ``(..., 4)`` → ``(..., 4)``.
    """
    q = _as_float(q)
    res = _result(out, q.shape, q.dtype)
    res[..., 0] = q[..., 0]
    np.negative(q[..., 1:], out=res[..., 1:])
    return res


def quat_conjugate_floats(q: Sequence[float]) -> tuple[float, float, float, float]:
    """``quat_conjugate`` of one quaternion ``(w, x, y, z)`` of Python floats."""
    w, x, y, z = q
    return w, -x, -y, -z


def quat_mul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``).

    Shape: ``(..., 4)``, ``(..., 4)`` → ``(..., 4)`` (broadcast).
    """
    a, b = _as_float(a), _as_float(b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    shape = np.broadcast_shapes(a.shape, b.shape)
    res = _result(out, shape, np.result_type(a, b))
    # Products are formed before writing, so out may alias a or b.
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    res[..., 0], res[..., 1], res[..., 2], res[..., 3] = w, x, y, z
    return res


def quat_mul_floats(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """``quat_mul`` of one pair of quaternions of Python floats; bit-identical to the float64 batched product."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    # Same expressions, same left-to-right order as quat_mul.
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _rotate(q: np.ndarray, v: np.ndarray, out: np.ndarray | None, *, inverse: bool) -> np.ndarray:
    """``v + w·t + u × t`` with ``t = 2 u × v`` (``−w·t`` when ``inverse``). Shape: ``(..., 4)``, ``(..., 3)`` →
    ``(..., 3)``."""
    q, v = _as_float(q), _as_float(v)
    shape = (*np.broadcast_shapes(q.shape[:-1], v.shape[:-1]), 3)
    res = _result(out, shape, np.result_type(q, v))
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    wt = q[..., :1] * t
    res[...] = (v - wt if inverse else v + wt) + np.cross(u, t)
    return res


def quat_apply(q: np.ndarray, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotate ``v`` by ``q``: body-frame vector → world frame for a body orientation ``q``.

    Uses ``v' = v + 2w (u × v) + 2 u × (u × v)`` with ``u = (x, y, z)``.
    Shape: ``(..., 4)``, ``(..., 3)`` → ``(..., 3)`` (broadcast).
    """
    return _rotate(q, v, out, inverse=False)


def quat_apply_inverse(q: np.ndarray, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotate ``v`` by the inverse of ``q``: world-frame vector → body frame for a body orientation ``q``.

    Shape: ``(..., 4)``, ``(..., 3)`` → ``(..., 3)`` (broadcast).
    """
    # Inverse rotation of a unit quaternion: same formula with w → −w (u → −u flips both cross terms' signs
    # pairwise, leaving the double cross product unchanged).
    return _rotate(q, v, out, inverse=True)


def quat_apply_inverse_floats(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``quat_apply_inverse`` of one quaternion and vector of Python floats; bit-identical to the float64 batched
    result (np.cross forms a1·b2 − a2·b1, a2·b0 − a0·b2, a0·b1 − a1·b0, as written here)."""
    w, ux, uy, uz = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
    return (
        vx - w * tx + (uy * tz - uz * ty),
        vy - w * ty + (uz * tx - ux * tz),
        vz - w * tz + (ux * ty - uy * tx),
    )


def quat_to_matrix(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotation matrix ``R`` of ``q`` (``v_world = R @ v_body``).

    Shape: ``(..., 4)`` → ``(..., 3, 3)``.
    """
    q = _as_float(q)
    res = _result(out, (*q.shape[:-1], 3, 3), q.dtype)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    res[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    res[..., 0, 1] = 2.0 * (xy - wz)
    res[..., 0, 2] = 2.0 * (xz + wy)
    res[..., 1, 0] = 2.0 * (xy + wz)
    res[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    res[..., 1, 2] = 2.0 * (yz - wx)
    res[..., 2, 0] = 2.0 * (xz - wy)
    res[..., 2, 1] = 2.0 * (yz + wx)
    res[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return res


def projected_gravity(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Unit gravity direction ``(0, 0, −1)`` expressed in the body frame of orientation ``q``.

    ``Rᵀ (0, 0, −1)`` is minus the third row of ``R``; ``(0, 0, −1)`` when upright.
    Shape: ``(..., 4)`` → ``(..., 3)``.
    """
    q = _as_float(q)
    res = _result(out, (*q.shape[:-1], 3), q.dtype)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    res[..., 0] = 2.0 * (w * y - x * z)
    res[..., 1] = -2.0 * (y * z + w * x)
    res[..., 2] = 2.0 * (x * x + y * y) - 1.0
    return res


def projected_gravity_floats(q: Sequence[float]) -> tuple[float, float, float]:
    """``projected_gravity`` of one quaternion of Python floats; bit-identical to the float64 batched result."""
    w, x, y, z = q
    return 2.0 * (w * y - x * z), -2.0 * (y * z + w * x), 2.0 * (x * x + y * y) - 1.0


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` (rad) about the unit ``axis``.

    Shape: ``(..., 3)``, ``(...)`` → ``(..., 4)`` (broadcast).
    """
    axis, angle = _as_float(axis), _as_float(angle)
    half = 0.5 * angle[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)
