"""The reference-motion format of g1stack: ``MotionClip``, its ``.npz`` file, validation and resampling.

A clip is a robot motion sampled at a fixed frame rate: joint angles, the floating base (pelvis) pose, and the
world poses of named bodies, each with its velocities. Training reads it (rewards, reference state initialisation),
export records its hash in the policy (``MotionRef``), and deploy reads the same file. numpy + stdlib only.

Conventions (the whole stack uses them):

- Quaternions are ``(w, x, y, z)``, scalar first, Hamilton product, unit norm; an orientation rotates body-frame
  vectors into the world frame (MuJoCo ``qpos``/``xquat``). Files from xyzw tools are converted by the importers.
- World frame: z up, the floor at z = 0. Positions in m, angles in rad, time in s.
- Every velocity in a clip is expressed in the **world** frame, including the angular ones. (MuJoCo's free-joint
  ``qvel[3:6]`` is in the pelvis frame: ``qvel[3:6] = Rᵀ · root_ang_vel``.) A body's linear velocity is that of its
  frame origin (the point ``body_pos_w``), not of its centre of mass.
- Bodies and joints are always addressed by NAME; the array order is only the order of ``body_names`` /
  ``joint_names``. (BeyondMimic stores bodies breadth-first, mjlab depth-first: positional indexing across stacks
  silently tracks the wrong bodies.)

Finite differences on SO(3): the angular velocity at frame i is ``log(q[i+1] ⊗ q[i−1]*) / (2·dt)`` (central, world
frame), one-sided at the two ends; exact for rotations at a constant rate. ``resample`` interpolates positions
linearly and orientations by slerp, then recomputes every velocity by finite differences at the new rate.

The file (``save_motion`` / ``load_motion``) is an uncompressed ``.npz`` with fixed zip timestamps, so the same
clip always gives the same bytes (hence the same file SHA-256). Keys: see ``docs/motion.md``; they are a superset of
what ``g1stack.deploy.policy_runtime.load_motion`` and the BeyondMimic/mjlab loaders read.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import secrets
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, SupportsFloat, SupportsIndex

import numpy as np

from g1stack.contract.errors import SpecError
from g1stack.contract.joint_map import JointMap
from g1stack.contract.robot_spec import RobotSpec
from g1stack.contract.rotations import quat_conjugate, quat_mul, quat_to_matrix

MOTION_FORMAT_VERSION = 1
"""Version of the ``.npz`` layout this code writes and the newest it reads (key ``format_version``)."""

QUAT_NORM_TOL = 1e-3
"""A stored quaternion must have norm 1 ± this (dimensionless)."""

LIMIT_TOL = 1e-4
"""Joint positions may exceed a hard limit by this much before it counts as a violation, rad (rounding in files)."""

DEFAULT_ANCHOR_BODY = "torso_link"
"""Body whose pose ``save_motion`` also writes as ``anchor_pos_w`` / ``anchor_quat_w`` (BeyondMimic's anchor)."""

_HASH_TAG = b"g1stack-motion-v1\0"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest zip date: fixed, so equal clips give equal file bytes


class MotionError(SpecError):
    """A motion clip or file is invalid. ``field`` names the key (``"root_quat"``, ``"joint_pos"``, ``"fps"``, …);
    the message names the frame, joint or body. A ValueError and a G1StackError (printed as one line by the CLI)."""


# -- quaternion and finite-difference helpers (numpy, batched) ----------------------------------------------------


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """``q / |q|``. Shape: ``(..., 4)`` → ``(..., 4)``."""
    q = np.asarray(q, dtype=np.float64)
    unit: np.ndarray = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return unit


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis · angle, rad) of unit quaternions, angle in [0, π] (the shorter way round).

    Shape: ``(..., 4)`` → ``(..., 3)``.
    """
    q = np.asarray(q, dtype=np.float64)
    # q and −q are the same rotation: take the representative with w ≥ 0, whose angle is ≤ π.
    q = np.where(q[..., :1] < 0.0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    # angle / s → 2 / w as s → 0 (series of 2·atan(s/w)/s); avoids 0/0 for the identity.
    small = s < 1e-12
    scale = np.where(small, 2.0 / np.where(small, w, 1.0), angle / np.where(small, 1.0, s))
    return v * scale[..., None]


def quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation vector (axis · angle, rad). Shape: ``(..., 3)`` → ``(..., 4)``."""
    r = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1)
    half = 0.5 * angle
    # sin(θ/2)/θ → 1/2 as θ → 0.
    small = angle < 1e-12
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half)[..., None], r * k[..., None]], axis=-1)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (t = 0) to ``q1`` (t = 1), the shorter way round.

    Shape: ``(..., 4)``, ``(..., 4)``, ``(...)`` → ``(..., 4)`` (broadcast); unit inputs give unit outputs.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)  # same hemisphere: interpolate the short arc
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9  # (almost) the same rotation: lerp, then renormalise
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


def finite_difference(values: np.ndarray, dt: float) -> np.ndarray:
    """Time derivative along axis 0: central differences inside, one-sided at both ends.

    Shape: ``(T, ...)`` → ``(T, ...)``, units of ``values`` per second. Needs T ≥ 2.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] < 2:
        raise MotionError("num_frames", f"finite differences need at least 2 frames, got {values.shape[0]}")
    rate: np.ndarray = np.gradient(values, dt, axis=0, edge_order=1)
    return rate


def angular_velocity(quat: np.ndarray, dt: float, frame: Literal["world", "body"] = "world") -> np.ndarray:
    """Angular velocity of an orientation sequence by central differences on SO(3), rad/s.

    Inside: ``ω_i = log(q[i+1] ⊗ q[i−1]*) / (2·dt)`` in the world frame (``log(q[i−1]* ⊗ q[i+1]) / (2·dt)`` in the
    body frame); at the ends the one-sided ``log(q[1] ⊗ q[0]*) / dt`` and ``log(q[T−1] ⊗ q[T−2]*) / dt``. Exact for
    a constant rate; assumes less than half a turn per two frames.
    Shape: ``(T, ..., 4)`` unit (w, x, y, z) → ``(T, ..., 3)``.
    """
    q = np.asarray(quat, dtype=np.float64)
    if q.shape[0] < 2:
        raise MotionError("num_frames", f"angular velocities need at least 2 frames, got {q.shape[0]}")
    nxt = np.concatenate([q[1:], q[-1:]], axis=0)  # q[i+1], clamped at the end
    prv = np.concatenate([q[:1], q[:-1]], axis=0)  # q[i−1], clamped at the start
    if frame == "world":
        delta = quat_mul(nxt, quat_conjugate(prv))
    elif frame == "body":
        delta = quat_mul(quat_conjugate(prv), nxt)
    else:
        raise ValueError(f"frame must be 'world' or 'body', got {frame!r}")
    span = np.full(q.shape[0], 2.0 * dt)
    span[0] = span[-1] = dt  # the ends span one frame
    omega: np.ndarray = quat_log(delta) / span.reshape(-1, *([1] * (q.ndim - 1)))
    return omega


# -- the clip ------------------------------------------------------------------------------------------------------


_ARRAY_FIELDS: tuple[tuple[str, tuple[str | int, ...]], ...] = (
    # name, symbolic shape (T frames, J joints, B bodies); the order is also the content-hash order
    ("joint_pos", ("T", "J")),
    ("joint_vel", ("T", "J")),
    ("root_pos", ("T", 3)),
    ("root_quat", ("T", 4)),
    ("root_lin_vel", ("T", 3)),
    ("root_ang_vel", ("T", 3)),
    ("body_pos_w", ("T", "B", 3)),
    ("body_quat_w", ("T", "B", 4)),
    ("body_lin_vel_w", ("T", "B", 3)),
    ("body_ang_vel_w", ("T", "B", 3)),
)  # fmt: skip
_BODY_FIELDS = ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


@dataclass(frozen=True, eq=False)
class MotionClip:
    """One reference motion of the robot, validated at construction (``MotionError`` naming key and frame).

    Arrays are float64, C-contiguous and read-only; T ≥ 2 frames, J joints, B ≥ 0 bodies. Frame i is at time
    ``i / fps``. Build a changed copy with ``clip.replace(field=value)`` (validated and re-hashed again).
    """

    fps: float
    """Frame rate, Hz (> 0)."""
    joint_names: tuple[str, ...]
    """Joint of each column of ``joint_pos`` / ``joint_vel`` (unique names, any order; matched by name)."""
    joint_pos: np.ndarray
    """Joint positions, rad. Shape: (T, J)."""
    joint_vel: np.ndarray
    """Joint velocities, rad/s. Shape: (T, J)."""
    root_pos: np.ndarray
    """Floating-base (pelvis) frame origin in the world, m. Shape: (T, 3)."""
    root_quat: np.ndarray
    """Floating-base orientation, unit (w, x, y, z), body → world. Shape: (T, 4)."""
    root_lin_vel: np.ndarray
    """Floating-base linear velocity, m/s, world frame (= MuJoCo free-joint ``qvel[0:3]``). Shape: (T, 3)."""
    root_ang_vel: np.ndarray
    """Floating-base angular velocity, rad/s, WORLD frame (MuJoCo ``qvel[3:6]`` = Rᵀ · this). Shape: (T, 3)."""
    body_names: tuple[str, ...] = ()
    """Body of each entry of the ``body_*`` arrays (unique names; matched by name, never by index)."""
    body_pos_w: np.ndarray | None = None
    """Body frame origins in the world, m. Shape: (T, B, 3) (None → no bodies, B = 0)."""
    body_quat_w: np.ndarray | None = None
    """Body orientations, unit (w, x, y, z), body → world. Shape: (T, B, 4)."""
    body_lin_vel_w: np.ndarray | None = None
    """Linear velocity of each body frame origin, m/s, world frame. Shape: (T, B, 3)."""
    body_ang_vel_w: np.ndarray | None = None
    """Angular velocity of each body, rad/s, world frame. Shape: (T, B, 3)."""
    source: str = ""
    """Where the clip came from (free text: file, dataset, generator and its version, licence). Not hashed."""
    sha256: str = field(init=False)
    """SHA-256 of the content (fps, names, every array as float64), 64 hex digits; set at construction."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        given_fps: object = self.fps  # whatever the caller passed: checked here
        if isinstance(given_fps, np.ndarray):
            given_fps = given_fps.reshape(-1)[0] if given_fps.size == 1 else given_fps
        try:
            if not isinstance(given_fps, (str, bytes, bytearray, SupportsFloat, SupportsIndex)):
                raise TypeError  # what float() itself raises for such a value
            fps = float(given_fps)
        except (TypeError, ValueError):
            raise MotionError("fps", f"must be a number, got {self.fps!r}") from None
        if not math.isfinite(fps) or fps <= 0.0:
            raise MotionError("fps", f"must be a finite number > 0 Hz, got {fps!r}")
        set_(self, "fps", fps)
        set_(self, "joint_names", _names("joint_names", self.joint_names))
        set_(self, "body_names", _names("body_names", self.body_names, allow_empty=True))
        if not isinstance(self.source, str):
            raise MotionError("source", f"must be a string, got {type(self.source).__name__}")

        joint_pos = _float_array("joint_pos", self.joint_pos)
        if joint_pos.ndim != 2:
            raise MotionError("joint_pos", f"must have shape (T, J), got {joint_pos.shape}")
        t = joint_pos.shape[0]
        if t < 2:
            raise MotionError("joint_pos", f"a clip needs at least 2 frames, got {t}")
        b = len(self.body_names)
        given = [name for name in _BODY_FIELDS if getattr(self, name) is not None]
        if b == 0 and not given:
            for name in _BODY_FIELDS:
                set_(self, name, np.zeros((t, 0, 4 if name == "body_quat_w" else 3)))
        elif len(given) != len(_BODY_FIELDS):
            missing = [n for n in _BODY_FIELDS if n not in given]
            raise MotionError(missing[0], f"body arrays come together with body_names; missing {missing}")
        dims = {"T": t, "J": len(self.joint_names), "B": b}
        for name, shape in _ARRAY_FIELDS:
            a = _float_array(name, getattr(self, name))
            want = tuple(dims[d] if isinstance(d, str) else d for d in shape)
            if a.shape != want:
                spelled = ", ".join(f"{d}={dims[d]}" if isinstance(d, str) else str(d) for d in shape)
                raise MotionError(name, f"has shape {a.shape}, expected {want} ({spelled})")
            _check_finite(name, a, self.joint_names, self.body_names)
            set_(self, name, a)
        _check_unit("root_quat", self.root_quat, self.body_names)
        assert self.body_quat_w is not None  # set above
        _check_unit("body_quat_w", self.body_quat_w, self.body_names)
        set_(self, "sha256", _content_hash(self))

    # -- sizes and lookups ------------------------------------------------------------------------------------

    @property
    def num_frames(self) -> int:
        """T, frames in the clip."""
        return int(self.joint_pos.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_bodies(self) -> int:
        return len(self.body_names)

    @property
    def dt(self) -> float:
        """Time between frames, s (1 / fps)."""
        return 1.0 / self.fps

    @property
    def duration_s(self) -> float:
        """Time of the last frame, s: (T − 1) / fps."""
        return (self.num_frames - 1) / self.fps

    @property
    def times(self) -> np.ndarray:
        """Time of each frame, s. Shape: (T,)."""
        return np.arange(self.num_frames) / self.fps

    def joint_index(self, name: str) -> int:
        """Column of joint ``name``; MotionError if the clip has no such joint."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise MotionError("joint_names", f"the clip has no joint {name!r}") from None

    def body_index(self, name: str) -> int:
        """Index of body ``name`` in the ``body_*`` arrays; MotionError if the clip has no such body."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise MotionError(
                "body_names", f"the clip has no body {name!r} (bodies: {list(self.body_names)})"
            ) from None

    def body(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(pos (T, 3), quat (T, 4), lin_vel (T, 3), ang_vel (T, 3))`` of body ``name``, world frame."""
        i = self.body_index(name)
        assert self.body_pos_w is not None and self.body_quat_w is not None  # set in __post_init__
        assert self.body_lin_vel_w is not None and self.body_ang_vel_w is not None
        return self.body_pos_w[:, i], self.body_quat_w[:, i], self.body_lin_vel_w[:, i], self.body_ang_vel_w[:, i]

    # -- derived copies ---------------------------------------------------------------------------------------

    def replace(self, **changes: object) -> MotionClip:
        """A copy with ``changes`` applied (validated and hashed again)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        values.update(changes)
        return MotionClip(**values)

    def with_joint_order(self, joint_names: Sequence[str]) -> MotionClip:
        """The same clip with its joint columns in ``joint_names`` order (same set of joints; JointMapError else)."""
        mapping = JointMap.between(self.joint_names, tuple(joint_names))
        return self.replace(
            joint_names=mapping.dst_names,
            joint_pos=mapping.apply(self.joint_pos),
            joint_vel=mapping.apply(self.joint_vel),
        )

    def with_body_order(self, body_names: Sequence[str]) -> MotionClip:
        """The same clip keeping only ``body_names``, in that order (MotionError names a body the clip lacks)."""
        index = [self.body_index(n) for n in body_names]
        assert self.body_pos_w is not None and self.body_quat_w is not None
        assert self.body_lin_vel_w is not None and self.body_ang_vel_w is not None
        return self.replace(
            body_names=tuple(body_names),
            body_pos_w=self.body_pos_w[:, index],
            body_quat_w=self.body_quat_w[:, index],
            body_lin_vel_w=self.body_lin_vel_w[:, index],
            body_ang_vel_w=self.body_ang_vel_w[:, index],
        )

    def slice(self, start: int, stop: int | None = None) -> MotionClip:
        """Frames ``start:stop`` (at least 2) as a new clip; time restarts at 0."""
        sl = np.s_[start:stop]
        changes = {name: getattr(self, name)[sl] for name, _ in _ARRAY_FIELDS}
        return self.replace(**changes)

    def summary(self) -> dict[str, object]:
        """Sizes, timing, names and ranges, JSON-ready (``g1stack motion info``)."""
        root_z = self.root_pos[:, 2]
        travel = float(np.linalg.norm(self.root_pos[-1, :2] - self.root_pos[0, :2]))
        return {
            "fps": self.fps,
            "num_frames": self.num_frames,
            "duration_s": self.duration_s,
            "num_joints": self.num_joints,
            "num_bodies": self.num_bodies,
            "sha256": self.sha256,
            "source": self.source,
            "root_height_m": {"min": float(root_z.min()), "max": float(root_z.max())},
            "root_travel_xy_m": travel,
            "max_abs_joint_vel_rad_s": float(np.abs(self.joint_vel).max()) if self.num_joints else 0.0,
            "joint_names": list(self.joint_names),
            "joint_pos_min": self.joint_pos.min(axis=0).tolist(),
            "joint_pos_max": self.joint_pos.max(axis=0).tolist(),
            "body_names": list(self.body_names),
        }


def _names(label: str, names: object, *, allow_empty: bool = False) -> tuple[str, ...]:
    if isinstance(names, np.ndarray):
        names = names.tolist()
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise MotionError(label, f"must be a sequence of names, got {type(names).__name__}")
    out = tuple(n.decode() if isinstance(n, bytes) else n for n in names)
    bad = [n for n in out if not isinstance(n, str) or not n]
    if bad:
        raise MotionError(label, f"names must be non-empty strings, got {bad!r}")
    dupes = sorted({n for n in out if out.count(n) > 1})
    if dupes:
        raise MotionError(label, f"duplicate names {dupes}")
    if not out and not allow_empty:
        raise MotionError(label, "must not be empty")
    return out


def _float_array(name: str, value: object) -> np.ndarray:
    if value is None:
        raise MotionError(name, "is missing")
    a = np.asarray(value)
    if a.dtype.kind not in "fiu":
        raise MotionError(name, f"must hold numbers, got dtype {a.dtype}")
    a = np.array(a, dtype=np.float64, order="C", copy=True)  # own copy: the caller's array may change later
    a.flags.writeable = False
    return a


def _where(index: tuple[int, ...], joint_names: Sequence[str], body_names: Sequence[str], name: str) -> str:
    """'frame 3, joint 'left_knee_joint'' for an index into array ``name``."""
    parts = [f"frame {index[0]}"]
    if name.startswith("joint") and len(index) > 1:
        parts.append(f"joint {joint_names[index[1]]!r}")
    elif name.startswith("body") and len(index) > 1:
        parts.append(f"body {body_names[index[1]]!r}")
        if len(index) > 2:
            parts.append(f"component {index[2]}")
    elif len(index) > 1:
        parts.append(f"component {index[1]}")
    return ", ".join(parts)


def _check_finite(name: str, a: np.ndarray, joint_names: Sequence[str], body_names: Sequence[str]) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise MotionError(
            name,
            f"not finite ({a[first]!r}) at {_where(first, joint_names, body_names, name)} "
            f"({int(bad.sum())} non-finite value(s) in all)",
        )


def _check_unit(name: str, q: np.ndarray, body_names: Sequence[str]) -> None:
    if q.size == 0:
        return
    err = np.abs(np.linalg.norm(q, axis=-1) - 1.0)
    worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(err)), err.shape))
    if err[worst] > QUAT_NORM_TOL:
        where = f"frame {worst[0]}" + (f", body {body_names[worst[1]]!r}" if len(worst) > 1 else "")
        raise MotionError(
            name,
            f"quaternion at {where} has norm {float(np.linalg.norm(q[worst])):.6g}; quaternions must be unit "
            f"(w, x, y, z) within {QUAT_NORM_TOL:g} ({int((err > QUAT_NORM_TOL).sum())} quaternion(s) off)",
        )


def _content_hash(clip: MotionClip) -> str:
    """SHA-256 of everything but ``source``: tag, fps, names, then each array's shape and float64 bytes."""
    h = hashlib.sha256(_HASH_TAG)
    h.update(np.float64(clip.fps).tobytes())
    for names in (clip.joint_names, clip.body_names):
        h.update(("\0".join(names) + "\n").encode("utf-8"))
    for name, _ in _ARRAY_FIELDS:
        a = getattr(clip, name)
        h.update(f"{name}{a.shape}".encode())
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


# -- building clips from positions ----------------------------------------------------------------------------------


def with_finite_difference_velocities(clip: MotionClip, *, bodies: bool = True) -> MotionClip:
    """The clip with joint, root (and, if ``bodies``, body) velocities recomputed from its positions by finite
    differences at its own rate (central inside, one-sided at the ends; SO(3) log map for rotations)."""
    dt = clip.dt
    changes: dict[str, object] = {
        "joint_vel": finite_difference(clip.joint_pos, dt),
        "root_lin_vel": finite_difference(clip.root_pos, dt),
        "root_ang_vel": angular_velocity(clip.root_quat, dt),
    }
    if bodies and clip.num_bodies:
        changes["body_lin_vel_w"] = finite_difference(clip.body_pos_w, dt)  # type: ignore[arg-type]
        changes["body_ang_vel_w"] = angular_velocity(clip.body_quat_w, dt)  # type: ignore[arg-type]
    return clip.replace(**changes)


def clip_from_positions(
    fps: float,
    joint_names: Sequence[str],
    joint_pos: np.ndarray,
    root_pos: np.ndarray,
    root_quat: np.ndarray,
    *,
    source: str = "",
) -> MotionClip:
    """A body-less clip from positions only; every velocity by finite differences (fill bodies with FK later).

    Shapes: joint_pos (T, J) rad, root_pos (T, 3) m, root_quat (T, 4) unit (w, x, y, z).
    """
    t = np.asarray(joint_pos).shape[0]
    zeros3 = np.zeros((max(t, 0), 3))
    clip = MotionClip(
        fps=fps,
        joint_names=tuple(joint_names),
        joint_pos=joint_pos,
        joint_vel=np.zeros_like(np.asarray(joint_pos, dtype=np.float64)),
        root_pos=root_pos,
        root_quat=root_quat,
        root_lin_vel=zeros3,
        root_ang_vel=zeros3,
        source=source,
    )
    return with_finite_difference_velocities(clip)


# -- resampling ---------------------------------------------------------------------------------------------------


def resample_times(num_frames: int, fps: float, new_fps: float) -> np.ndarray:
    """Source frame position (fractional) of each output frame ``k / new_fps``, up to the clip's last frame.

    Shape: (K,), K = ⌊(T − 1)·new_fps / fps⌋ + 1 (a tiny tolerance keeps an exact last frame).
    """
    if not (math.isfinite(new_fps) and new_fps > 0.0):
        raise MotionError("fps", f"target frame rate must be a finite number > 0 Hz, got {new_fps!r}")
    ratio = fps / new_fps  # source frames per output frame
    count = math.floor((num_frames - 1) / ratio + 1e-9) + 1
    position = np.arange(count) * ratio
    rounded = np.round(position)
    # exact frames stay exact (an fps ratio such as 30 → 50 gives 0.6·k, not always representable)
    position = np.where(np.abs(position - rounded) < 1e-9, rounded, position)
    clamped: np.ndarray = np.minimum(position, num_frames - 1)
    return clamped


@dataclass(frozen=True)
class FrameBlend:
    """Where each output frame falls between two source frames: the one rule training and deploy both resample
    by (``frame_blend``), so a reference motion is the same, bit for bit, on both sides at any clip rate."""

    i0: np.ndarray
    """Source frame before each output frame. Shape: (K,), int64."""
    i1: np.ndarray
    """Source frame after it (the last frame past the end). Shape: (K,), int64."""
    w: np.ndarray
    """Weight of ``i1``, in [0, 1) (0 exactly on a source frame). Shape: (K,)."""

    def lerp(self, values: np.ndarray) -> np.ndarray:
        """Linear interpolation of ``values`` (T, …) at the output frames. Shape: (K, …)."""
        w = self.w.reshape(-1, *([1] * (values.ndim - 1)))
        blended: np.ndarray = values[self.i0] * (1.0 - w) + values[self.i1] * w
        return blended

    def slerp(self, quats: np.ndarray) -> np.ndarray:
        """Spherical interpolation of (w, x, y, z) quaternions (T, …, 4) at the output frames. Shape: (K, …, 4)."""
        return quat_slerp(quats[self.i0], quats[self.i1], self.w.reshape(-1, *([1] * (quats.ndim - 2))))


def frame_blend(num_frames: int, fps: float, new_fps: float) -> FrameBlend:
    """The frames and weights that resample a ``num_frames`` clip at ``fps`` to ``new_fps`` (see resample_times).

    Deploy passes ``new_fps = 1 / control_dt``, exactly as training does, so the two compute the same floats."""
    position = resample_times(num_frames, fps, new_fps)
    i0 = np.floor(position).astype(np.int64)
    return FrameBlend(i0=i0, i1=np.minimum(i0 + 1, num_frames - 1), w=position - i0)


def resample(
    clip: MotionClip, fps: float, *, velocities: Literal["finite_difference", "interpolate"] = "finite_difference"
) -> MotionClip:
    """The clip at another frame rate: positions lerped, orientations slerped (root and bodies).

    ``velocities="finite_difference"`` (default, as the BeyondMimic/mjlab converters do) recomputes every velocity
    from the resampled positions at the new rate; ``"interpolate"`` lerps the stored velocities instead.
    The output spans the same time: frame k at k / fps, the last at or before the source's last frame.
    """
    fps = float(fps)
    blend = frame_blend(clip.num_frames, clip.fps, fps)
    lerp, slerp = blend.lerp, blend.slerp

    assert clip.body_pos_w is not None and clip.body_quat_w is not None
    assert clip.body_lin_vel_w is not None and clip.body_ang_vel_w is not None
    out = clip.replace(
        fps=fps,
        joint_pos=lerp(clip.joint_pos),
        joint_vel=lerp(clip.joint_vel),
        root_pos=lerp(clip.root_pos),
        root_quat=slerp(clip.root_quat),
        root_lin_vel=lerp(clip.root_lin_vel),
        root_ang_vel=lerp(clip.root_ang_vel),
        body_pos_w=lerp(clip.body_pos_w),
        body_quat_w=slerp(clip.body_quat_w),
        body_lin_vel_w=lerp(clip.body_lin_vel_w),
        body_ang_vel_w=lerp(clip.body_ang_vel_w),
    )
    if velocities == "finite_difference":
        return with_finite_difference_velocities(out)
    if velocities != "interpolate":
        raise ValueError(f"velocities must be 'finite_difference' or 'interpolate', got {velocities!r}")
    return out


# -- validation against a robot -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotionIssue:
    """One problem a validator found. ``severity`` "error" fails validation, "warning" is reported only."""

    severity: Literal["error", "warning"]
    field: str
    """Key the problem is about (``"joint_pos"``, ``"joint_names"``, ``"body_pos_w"``, …)."""
    message: str
    """What is wrong, naming the joint/body and frame."""

    def __str__(self) -> str:
        return f"{self.severity}: {self.field}: {self.message}"


def validate_against_robot(
    clip: MotionClip,
    robot: RobotSpec,
    *,
    allow_extra_joints: bool = False,
    limit_tol: float = LIMIT_TOL,
) -> list[MotionIssue]:
    """Check a (structurally valid) clip against a robot: joint names, hard and soft limits, speeds, orientation.

    Errors: a robot joint the clip lacks; a clip joint the robot lacks (unless ``allow_extra_joints``); a joint
    beyond its hard limit by more than ``limit_tol`` rad (one issue per joint, worst frame first, the worst joint
    first). Warnings: beyond the soft limits (``robot.soft_limit_factor``), faster than the joint's rated speed,
    and a pelvis upside down (the classic sign of xyzw quaternions read as wxyz).
    """
    issues: list[MotionIssue] = []
    robot_names = robot.joint_names
    missing = [n for n in robot_names if n not in clip.joint_names]
    extra = [n for n in clip.joint_names if n not in robot_names]
    if missing:
        issues.append(
            MotionIssue("error", "joint_names", f"robot {robot.variant!r} joints missing from the clip: {missing}")
        )
    if extra and not allow_extra_joints:
        issues.append(
            MotionIssue("error", "joint_names", f"clip joints robot {robot.variant!r} does not have: {extra}")
        )

    common = [n for n in robot_names if n in clip.joint_names]
    if common:
        cols = np.array([clip.joint_index(n) for n in common])
        rows = np.array([robot.joint_index(n) for n in common])
        q = clip.joint_pos[:, cols]
        checks = (
            ("error", "hard", robot.lower[rows], robot.upper[rows], limit_tol),
            ("warning", "soft", robot.soft_lower[rows], robot.soft_upper[rows], 0.0),
        )
        for severity, kind, lower, upper, tol in checks:
            below = lower - q  # > 0 where below the lower limit, rad
            above = q - upper
            excess = np.maximum(below, above)
            bad = excess > tol
            found = []
            for j in np.flatnonzero(bad.any(axis=0)):
                frame = int(np.argmax(excess[:, j]))
                side = "lower" if below[frame, j] > above[frame, j] else "upper"
                limit = lower[j] if side == "lower" else upper[j]
                found.append((float(excess[frame, j]), common[j], frame, side, float(limit), float(q[frame, j]),
                              int(bad[:, j].sum())))  # fmt: skip
            for amount, name, frame, side, limit, value, count in sorted(found, reverse=True):
                issues.append(
                    MotionIssue(
                        severity,  # type: ignore[arg-type]
                        "joint_pos",
                        f"{name!r} is {value:.4f} rad at frame {frame} (t = {frame / clip.fps:.3f} s), beyond its "
                        f"{kind} {side} limit {limit:.4f} by {amount:.4f} rad ({count} frame(s) beyond)",
                    )
                )
        speed = np.abs(clip.joint_vel[:, cols])
        over = speed - robot.velocity[rows]
        for j in np.flatnonzero((over > 0.0).any(axis=0)):
            frame = int(np.argmax(over[:, j]))
            issues.append(
                MotionIssue(
                    "warning",
                    "joint_vel",
                    f"{common[j]!r} moves at {speed[frame, j]:.2f} rad/s at frame {frame}, faster than its rated "
                    f"{robot.velocity[rows][j]:.1f} rad/s",
                )
            )
    up_z = quat_to_matrix(clip.root_quat)[:, 2, 2]  # world z of the pelvis z axis
    flipped = np.flatnonzero(up_z < 0.0)
    if np.all(np.abs(clip.root_quat[:, 0]) < 0.15):
        # xyzw of a roughly upright robot read as wxyz: w = x_true ≈ 0 on every frame (a 180° turn throughout)
        issues.append(
            MotionIssue(
                "warning",
                "root_quat",
                "the scalar part w is about 0 on every frame (the pelvis turned 180° throughout); quaternions must "
                "be (w, x, y, z) — were (x, y, z, w) values stored?",
            )
        )
    elif flipped.size:
        issues.append(
            MotionIssue(
                "warning",
                "root_quat",
                f"the pelvis is upside down in {flipped.size} frame(s) (first: frame {int(flipped[0])}); "
                "quaternions must be (w, x, y, z) — were (x, y, z, w) values stored?",
            )
        )
    return issues


def raise_on_errors(issues: Sequence[MotionIssue]) -> None:
    """Raise the first error of ``issues`` as a MotionError (its message counts the others); no-op without errors."""
    errors = [i for i in issues if i.severity == "error"]
    if errors:
        more = f" (and {len(errors) - 1} more error(s))" if len(errors) > 1 else ""
        raise MotionError(errors[0].field, errors[0].message + more)


# -- the .npz file ------------------------------------------------------------------------------------------------

_REQUIRED_KEYS = frozenset(
    {"format_version", "fps", "joint_names", "source", "sha256", "body_names", *(name for name, _ in _ARRAY_FIELDS)}
)
_OPTIONAL_KEYS = frozenset({"anchor_body", "anchor_pos_w", "anchor_quat_w"})


def motion_arrays(clip: MotionClip, *, anchor_body: str | None = DEFAULT_ANCHOR_BODY) -> dict[str, np.ndarray]:
    """The arrays ``save_motion`` writes, by key (see docs/motion.md). ``anchor_pos_w`` / ``anchor_quat_w`` (the
    deploy runtime's optional keys) are copies of body ``anchor_body``'s arrays, written when the clip has it."""
    out: dict[str, np.ndarray] = {
        "format_version": np.array(MOTION_FORMAT_VERSION, dtype=np.int64),
        "fps": np.array([clip.fps], dtype=np.float64),  # shape (1,), as BeyondMimic/mjlab store it
        "joint_names": np.array(clip.joint_names, dtype=np.str_),
        "body_names": np.array(clip.body_names, dtype=np.str_).reshape(len(clip.body_names)),
        "source": np.array(clip.source, dtype=np.str_),
        "sha256": np.array(clip.sha256, dtype=np.str_),
    }
    for name, _ in _ARRAY_FIELDS:
        out[name] = getattr(clip, name)
    if anchor_body and anchor_body in clip.body_names:
        pos, quat, _, _ = clip.body(anchor_body)
        out["anchor_body"] = np.array(anchor_body, dtype=np.str_)
        out["anchor_pos_w"] = pos
        out["anchor_quat_w"] = quat
    return out


def write_npz(path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` as an uncompressed .npz, atomically (temp file in the same folder + ``os.replace``).

    Zip entries carry a fixed date, so equal arrays give equal bytes. The parent folder is created. ``np.load``
    reads the file (no pickles). Returns the path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A unique name opened exclusively ("xb"), not tempfile.mkstemp: mkstemp makes 0600 files, ignoring the umask.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as raw:
            with zipfile.ZipFile(raw, "w", compression=zipfile.ZIP_STORED) as zf:
                for key, value in arrays.items():
                    info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
                    info.external_attr = 0o644 << 16
                    with zf.open(info, "w", force_zip64=True) as f:
                        np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
            raw.flush()
            os.fsync(raw.fileno())
        os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one, never half of it
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_motion(
    clip: MotionClip, path: str | os.PathLike[str], *, anchor_body: str | None = DEFAULT_ANCHOR_BODY
) -> Path:
    """Write ``clip`` to ``path`` (.npz, atomic, deterministic bytes). Returns the path."""
    return write_npz(path, motion_arrays(clip, anchor_body=anchor_body))


def _scalar_str(data: Mapping[str, np.ndarray], key: str, path: Path) -> str:
    a = data[key]
    if a.dtype.kind not in "US" or a.ndim != 0:
        raise MotionError(key, f"{path.name}: must be a string scalar, got {a.dtype} {a.shape}")
    value = a.item()
    return value.decode() if isinstance(value, bytes) else str(value)


def read_npz(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Every array of an .npz file by key (no pickles). MotionError (field "") when the file is not a readable npz."""
    path = Path(path)
    if not path.is_file():
        raise MotionError("", f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: np.asarray(data[key]) for key in data.files}
    except ValueError as exc:  # an object array (pickles), a malformed header, or not a zip at all
        raise MotionError("", f"{path}: not a readable .npz file without pickles ({exc})") from None
    except Exception as exc:  # zipfile.BadZipFile, OSError, EOFError
        raise MotionError("", f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None


def load_motion(path: str | os.PathLike[str], *, verify_hash: bool = True) -> MotionClip:
    """Read a clip written by ``save_motion``; validates it like construction does.

    Raises MotionError naming the key when a key is missing or unknown, the version is newer than this code, the
    content does not match its stored ``sha256`` (edited or damaged; skip with ``verify_hash=False``), or the
    anchor copies disagree with their body. Files of other tools go through ``g1stack motion import``.
    """
    path = Path(path)
    data = read_npz(path)
    if "format_version" not in data:
        raise MotionError(
            "format_version",
            f"{path.name} is not a g1stack motion file (no 'format_version'; keys {sorted(data)}); "
            "convert it with `g1stack motion import --format npz`",
        )
    version = data["format_version"]
    if version.dtype.kind not in "iu" or version.size != 1:
        raise MotionError("format_version", f"{path.name}: must be an integer, got {version.dtype} {version.shape}")
    if int(version.reshape(-1)[0]) > MOTION_FORMAT_VERSION:
        raise MotionError(
            "format_version",
            f"{path.name} was written by a newer g1stack (motion format v{int(version.reshape(-1)[0])}, this is "
            f"v{MOTION_FORMAT_VERSION}); upgrade g1stack",
        )
    missing = sorted(_REQUIRED_KEYS - set(data))
    if missing:
        raise MotionError(missing[0], f"{path.name} has no key(s) {missing}")
    unknown = sorted(set(data) - _REQUIRED_KEYS - _OPTIONAL_KEYS)
    if unknown:
        raise MotionError(unknown[0], f"{path.name} has unknown key(s) {unknown}")
    for key in ("joint_names", "body_names"):
        a = data[key]
        if a.ndim != 1 or (a.size and a.dtype.kind not in "US"):
            raise MotionError(key, f"{path.name}: must be a 1-D string array, got {a.dtype} {a.shape}")
    fps = data["fps"]
    if fps.size != 1:
        raise MotionError("fps", f"{path.name}: must hold one number, got shape {fps.shape}")
    try:
        clip = MotionClip(
            fps=float(fps.reshape(-1)[0]),
            joint_names=tuple(str(n) for n in data["joint_names"].tolist()),
            body_names=tuple(str(n) for n in data["body_names"].tolist()),
            source=_scalar_str(data, "source", path),
            **{name: data[name] for name, _ in _ARRAY_FIELDS},
        )
    except MotionError as exc:
        raise MotionError(exc.field, f"{path.name}: {exc.message}") from None
    stored = _scalar_str(data, "sha256", path)
    if verify_hash and stored != clip.sha256:
        raise MotionError(
            "sha256",
            f"{path.name}: content hash {clip.sha256} differs from the stored {stored}: the file was edited or "
            "damaged after it was written (rewrite it with save_motion)",
        )
    if "anchor_body" in data:
        anchor = _scalar_str(data, "anchor_body", path)
        pos, quat, _, _ = clip.body(anchor)
        for key, expected in (("anchor_pos_w", pos), ("anchor_quat_w", quat)):
            if key not in data or not np.array_equal(np.asarray(data[key], dtype=np.float64), expected):
                raise MotionError(key, f"{path.name}: must be an exact copy of body {anchor!r}'s array")
    return clip
