"""The torso (``torso_link``) pose from the pelvis IMU and the three waist joints: forward kinematics in numpy.

Why: BeyondMimic/mjlab tracking policies use ``torso_link`` as their anchor body, so their observation
``motion_anchor_ori_b`` needs the torso's orientation in the world. The G1's main IMU sits in the pelvis; on the robot
the torso orientation is the IMU quaternion carried up the waist chain::

    pelvis ─ waist_yaw_joint (z) ─ waist_yaw_link ─ waist_roll_joint (x) ─ waist_roll_link
           ─ waist_pitch_joint (y) ─ torso_link

exactly as MuJoCo's ``mj_kinematics`` does it: a body's frame is its parent's frame moved by the body's fixed
``pos``/``quat``, then turned by its hinge about the hinge axis through the body origin::

    q_torso = q_pelvis ⊗ (q_yaw_link ⊗ rot_z(yaw)) ⊗ (q_roll_link ⊗ rot_x(roll)) ⊗ (q_torso_link ⊗ rot_y(pitch))
    rot_a(θ) = (cos θ/2, sin θ/2 · a)

Conventions (those of :mod:`g1stack.contract.rotations`): quaternions are ``(w, x, y, z)``, Hamilton product, body →
world. No hemisphere is chosen: each waist factor has ``w = cos θ/2 > 0`` for ``|θ| < π``, so the result carries the
sign of the pelvis quaternion and equals MuJoCo's ``data.xquat`` of ``torso_link`` component by component (not only
up to sign) for ``qpos[3:7] = q_pelvis``. Inputs are not renormalised and the result is not either: its norm is the
pelvis quaternion's up to rounding (a few 1e-16). NaN in gives NaN out; nothing here checks finiteness.

Variants: on the waist-locked G1 (``g1_29dof_waist_locked``, mode_machine 6) waist roll and pitch do not exist;
MuJoCo (``sim.g1_model`` deletes those joints) welds their bodies at angle 0, as the robot's lock does: pass 0.0.
Which columns of a policy's joint vector are the waist is the caller's business (map by name,
:data:`WAIST_JOINT_NAMES`).

Three forms of one computation:

- :func:`torso_pose_reference`: the readable definition, a walk over :data:`TORSO_CHAIN` with the rotations helpers;
  correct for any chain constants. The tests hold the fast forms to it and all of them to MuJoCo.
- :func:`torso_quat_w`, :func:`torso_pos_in_pelvis`: batched, ``(N, …)``, ``out=``.
- :func:`torso_quat_w_floats`, :func:`torso_pos_in_pelvis_floats`: one configuration as Python floats (deploy's
  50 Hz tick: no numpy call; the batched form costs ~27 µs at N = 1, nearly all of it numpy call overhead).

The batched and the float forms run the same Python expressions (:func:`_compose_quat`, :func:`_compose_pos`) on
numpy columns or on floats, so their arithmetic is the same IEEE double operations in the same order; their sines and
cosines both come from the ``math`` module (per row, in the batched form: numpy's AVX-512 builds compute float64
sin/cos with SVML, which can differ from the C library in the last bit, numpy issue #23523). A float64 row of the
batched result is therefore bit-identical to the float form on every platform. The batched call costs ~0.4 µs a row
(1.6 ms for N = 4096 on a 2-core dev VM), nothing beside the physics of a training step; the float form ~0.85 µs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from g1stack.contract.rotations import quat_apply, quat_from_axis_angle, quat_mul


@dataclass(frozen=True)
class ChainLink:
    """One body of the pelvis → torso chain and the hinge joint that turns it, as in the MJCF."""

    body: str
    """The body's name (MJCF ``<body name>``)."""
    parent: str
    """Its parent body's name."""
    pos: tuple[float, float, float]
    """Body origin in the parent body frame, m (MJCF ``pos``; absent = 0)."""
    quat: tuple[float, float, float, float]
    """Body frame orientation relative to the parent frame, (w, x, y, z) (MJCF ``quat``; absent = identity)."""
    joint: str
    """The hinge joint of the body (MJCF ``<joint name>``); its anchor is the body origin (MJCF joint ``pos`` 0)."""
    axis: tuple[float, float, float]
    """Hinge axis in the body frame, unit (MJCF ``axis``); positive angle = right-handed rotation about it."""


# Read off the official G1 MJCF g1stack installs: g1.xml (model "g1_29dof_rev_1_0") of the mjlab 1.6.0 wheel,
# mjlab/asset_zoo/robots/unitree_g1/xmls/ (wheel sha256 03d00385…8540b; `g1stack assets info` prints the installed
# path), lines 169–181. waist_yaw_link and torso_link have no pos/quat attribute, no body in the chain has a quat,
# and no joint has a pos. sim_tests/contract/test_torso_kinematics_vs_mujoco.py checks every number against the
# compiled model and the poses against mj_kinematics.
_IDENTITY = (1.0, 0.0, 0.0, 0.0)
TORSO_CHAIN: tuple[ChainLink, ...] = (
    ChainLink(
        body="waist_yaw_link",
        parent="pelvis",
        pos=(0.0, 0.0, 0.0),
        quat=_IDENTITY,
        joint="waist_yaw_joint",
        axis=(0.0, 0.0, 1.0),
    ),
    ChainLink(
        body="waist_roll_link",
        parent="waist_yaw_link",
        pos=(-0.0039635, 0.0, 0.044),
        quat=_IDENTITY,
        joint="waist_roll_joint",
        axis=(1.0, 0.0, 0.0),
    ),
    ChainLink(
        body="torso_link",
        parent="waist_roll_link",
        pos=(0.0, 0.0, 0.0),
        quat=_IDENTITY,
        joint="waist_pitch_joint",
        axis=(0.0, 1.0, 0.0),
    ),
)
"""pelvis → torso_link, root first."""

WAIST_JOINT_NAMES: tuple[str, ...] = tuple(link.joint for link in TORSO_CHAIN)
"""The order of the angles in ``waist_q``: waist_yaw_joint, waist_roll_joint, waist_pitch_joint."""

ANCHOR_BODY = TORSO_CHAIN[-1].body
"""``torso_link``: the body whose pose this module computes."""


def _check_fast_form_structure() -> None:
    """The fast forms are TORSO_CHAIN's product written out: refuse to import if the constants stop fitting them."""
    axes = tuple(link.axis for link in TORSO_CHAIN)
    fits = (
        all(link.quat == _IDENTITY for link in TORSO_CHAIN)
        and axes == ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        and TORSO_CHAIN[0].pos == (0.0, 0.0, 0.0)
        and TORSO_CHAIN[2].pos == (0.0, 0.0, 0.0)
    )
    if not fits:
        raise RuntimeError(
            "TORSO_CHAIN no longer has identity body quats, axes z, x, y and offsets only on waist_roll_link: "
            "rewrite _compose_quat/_compose_pos from torso_pose_reference, which holds the general chain"
        )


_check_fast_form_structure()
_ROLL_LINK_X, _ROLL_LINK_Y, _ROLL_LINK_Z = TORSO_CHAIN[1].pos  # m, in the waist_yaw_link frame


# -- the arithmetic, shared by the batched and the float forms ---------------------------------------------------

# a Python float (float form) or a float64 column of shape (N,) (batched form); one or the other in a call
_Num = TypeVar("_Num", float, np.ndarray)


def _compose_quat(
    w: _Num, x: _Num, y: _Num, z: _Num, cy: _Num, sy: _Num, cr: _Num, sr: _Num, cp: _Num, sp: _Num
) -> tuple[_Num, _Num, _Num, _Num]:
    """``q ⊗ rot_z(yaw) ⊗ rot_x(roll) ⊗ rot_y(pitch)`` from the half-angle cosines ``c*`` and sines ``s*``.

    Each line is rotations.quat_mul with a factor ``(c, s·e_k)`` and its terms that multiply an exact 0 left out,
    which gives quat_mul's values (up to the sign of a zero): the identity body quats are left out the same way.
    """
    # ⊗ (cy, 0, 0, sy): waist yaw about z
    w, x, y, z = w * cy - z * sy, x * cy + y * sy, y * cy - x * sy, w * sy + z * cy
    # ⊗ (cr, sr, 0, 0): waist roll about x
    w, x, y, z = w * cr - x * sr, w * sr + x * cr, y * cr + z * sr, z * cr - y * sr
    # ⊗ (cp, 0, sp, 0): waist pitch about y
    return w * cp - y * sp, x * cp - z * sp, w * sp + y * cp, z * cp + x * sp


def _compose_pos(c: _Num, s: _Num) -> tuple[_Num, _Num, float]:
    """Torso origin in the pelvis frame from ``c, s = cos yaw, sin yaw``: rot_z(yaw) · waist_roll_link offset.

    Roll and pitch turn frames about the torso origin itself (waist_roll_link and torso_link share it), so only the
    yaw moves it.
    """
    return c * _ROLL_LINK_X - s * _ROLL_LINK_Y, s * _ROLL_LINK_X + c * _ROLL_LINK_Y, _ROLL_LINK_Z


# -- batched ----------------------------------------------------------------------------------------------------


def _rows(a: np.ndarray, width: int, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (N, {width}), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} rows, pelvis_quat_wxyz has {n}")
    return arr


def _out(out: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype=np.float64)
    if out.shape != shape:
        raise ValueError(f"out has shape {out.shape}, expected {shape}")
    return out


def _libm(fn: Callable[[float], float], a: np.ndarray) -> np.ndarray:
    """``fn`` (math.cos or math.sin) of every element of ``a``, as the float form computes it. Shape kept."""
    return np.fromiter(map(fn, a.ravel().tolist()), dtype=np.float64, count=a.size).reshape(a.shape)


def torso_quat_w(pelvis_quat_wxyz: np.ndarray, waist_q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Orientation of ``torso_link`` in the world, (w, x, y, z), from the pelvis orientation and the waist angles.

    Args:
        pelvis_quat_wxyz: pelvis (IMU body) orientation in the world, unit (w, x, y, z). Shape: (N, 4).
        waist_q: waist_yaw_joint, waist_roll_joint, waist_pitch_joint angles, rad (0.0 for joints a variant
            locks). Shape: (N, 3).
        out: optional result buffer, shape (N, 4), any float dtype (written by assignment).

    Returns:
        The torso orientation, unit if the input is, sign as the pelvis quaternion's (module docstring).
        Shape: (N, 4), float64 (or ``out``). Computed in float64 whatever the input dtype.

    Raises:
        ValueError: an argument of another shape, or row counts that differ.
    """
    pelvis = _rows(pelvis_quat_wxyz, 4, "pelvis_quat_wxyz")
    n = pelvis.shape[0]
    waist = _rows(waist_q, 3, "waist_q", n)
    res = _out(out, (n, 4))
    half = 0.5 * waist
    c, s = _libm(math.cos, half), _libm(math.sin, half)
    pw, px, py, pz = pelvis[:, 0], pelvis[:, 1], pelvis[:, 2], pelvis[:, 3]
    w, x, y, z = _compose_quat(pw, px, py, pz, c[:, 0], s[:, 0], c[:, 1], s[:, 1], c[:, 2], s[:, 2])
    # Assigned after all four are formed, so out may alias pelvis_quat_wxyz.
    res[:, 0], res[:, 1], res[:, 2], res[:, 3] = w, x, y, z
    return res


def torso_pos_in_pelvis(waist_q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Position of the ``torso_link`` origin relative to the pelvis origin, in the pelvis frame, m.

    Only the waist yaw moves it (about 4.5 cm above the pelvis origin, 4 mm behind the yaw axis). World position:
    ``pelvis_pos_w + quat_apply(pelvis_quat_wxyz, torso_pos_in_pelvis(waist_q))``.

    Args:
        waist_q: waist yaw, roll, pitch angles, rad (:data:`WAIST_JOINT_NAMES`). Shape: (N, 3).
        out: optional result buffer, shape (N, 3), any float dtype.

    Returns:
        Shape: (N, 3), float64 (or ``out``).

    Raises:
        ValueError: ``waist_q`` or ``out`` of another shape.
    """
    waist = np.asarray(waist_q, dtype=np.float64)
    if waist.ndim != 2 or waist.shape[1] != 3:
        raise ValueError(f"waist_q must have shape (N, 3), got {waist.shape}")
    res = _out(out, (waist.shape[0], 3))
    yaw = waist[:, 0]
    x, y, z = _compose_pos(_libm(math.cos, yaw), _libm(math.sin, yaw))
    res[:, 0], res[:, 1], res[:, 2] = x, y, z
    return res


# -- one configuration, Python floats (deploy's N = 1) ------------------------------------------------------------


def torso_quat_w_floats(
    pelvis_quat_wxyz: Sequence[float], waist_q: Sequence[float]
) -> tuple[float, float, float, float]:
    """:func:`torso_quat_w` of one configuration: ``(w, x, y, z)`` and ``(yaw, roll, pitch)`` rad as Python floats.

    Bit-identical to a row of the batched result (module docstring). No numpy call; numpy float64 scalars work too
    (slower).
    """
    pw, px, py, pz = pelvis_quat_wxyz
    yaw, roll, pitch = waist_q
    hy, hr, hp = 0.5 * yaw, 0.5 * roll, 0.5 * pitch
    return _compose_quat(
        pw, px, py, pz, math.cos(hy), math.sin(hy), math.cos(hr), math.sin(hr), math.cos(hp), math.sin(hp)
    )


def torso_pos_in_pelvis_floats(waist_q: Sequence[float]) -> tuple[float, float, float]:
    """:func:`torso_pos_in_pelvis` of one configuration ``(yaw, roll, pitch)`` rad; bit-identical to a batched row."""
    yaw = waist_q[0]
    return _compose_pos(math.cos(yaw), math.sin(yaw))


# -- the reference -------------------------------------------------------------------------------------------------


def torso_pose_reference(pelvis_quat_wxyz: np.ndarray, waist_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The readable definition: walk :data:`TORSO_CHAIN` as ``mj_kinematics`` does, with the rotations helpers.

    For each link: ``p ← p + R(q)·pos``, ``q ← q ⊗ quat ⊗ rot_axis(angle)`` (the hinge turns the body about its own
    origin, so it moves the children, not the body). Valid for any chain constants; slow (allocates per link).

    Args:
        pelvis_quat_wxyz: Shape: (N, 4). waist_q: Shape: (N, 3), in :data:`WAIST_JOINT_NAMES` order.

    Returns:
        ``(torso quat in the world (N, 4), torso position relative to the pelvis in the pelvis frame (N, 3))``.
    """
    pelvis = _rows(pelvis_quat_wxyz, 4, "pelvis_quat_wxyz")
    waist = _rows(waist_q, 3, "waist_q", pelvis.shape[0])
    q_w = pelvis  # the current body's orientation in the world
    q_rel = np.array([1.0, 0.0, 0.0, 0.0])  # ... and in the pelvis frame, for the position
    pos = np.zeros((pelvis.shape[0], 3))  # the current body's origin in the pelvis frame, m
    for i, link in enumerate(TORSO_CHAIN):
        body_quat, joint_rot = np.array(link.quat), quat_from_axis_angle(np.array(link.axis), waist[:, i])
        pos = pos + quat_apply(q_rel, np.array(link.pos))
        q_w = quat_mul(quat_mul(q_w, body_quat), joint_rot)
        q_rel = quat_mul(quat_mul(q_rel, body_quat), joint_rot)
    return q_w, pos
