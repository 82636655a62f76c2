"""The reference motion of a tracking policy: the clip file read, checked and resampled once, and its per-tick table.

The clip the PolicySpec's MotionRef names is a ``<MotionRef.id>.npz`` file next to the ONNX (or in ``motion_dir``),
checked against ``MotionRef.sha256`` (the SHA-256 of the file's bytes). It is resampled once, at load, to the policy
period (``contract.motion.frame_blend``, the one function training resamples with), so a tick only copies one row.
NPZ keys (``np.savez``, no pickles):

=================  ===========  =====================================================================
key                shape        meaning
=================  ===========  =====================================================================
``joint_names``    (J,) str     joint of each column (mapped by name; extra joints are ignored)
``fps``            () or (1,)   frame rate, Hz; must equal MotionRef.fps
``joint_pos``      (T, J)       reference joint positions, rad; T must equal MotionRef.num_frames
``joint_vel``      (T, J)       reference joint velocities, rad/s
``anchor_pos_w``   (T, 3)       optional: MotionRef.anchor_body position in the world, m
``anchor_quat_w``  (T, 4)       optional: its orientation in the world, (w, x, y, z)
=================  ===========  =====================================================================

Tick k of a motion reads the clip at t = k·control_dt (linear interpolation between frames, normalised lerp for
the quaternion) and holds the last frame once t passes the end; ``phase`` is k / K for a clip of K ticks.

The motion table (``build_motion_table``) holds, per tick, the whole motion row the observation reads
(``layout.MotionRowLayout``), the tabulated terms' raw values included (``tabulate``); ``align_heading`` turns its
orientation columns at reset so the reference starts facing where the robot faces.
"""

from __future__ import annotations

import hashlib
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.lib.npyio import NpzFile

from g1stack.contract.errors import ContractMismatch, JointMapError
from g1stack.contract.joint_map import JointMap
from g1stack.contract.motion import frame_blend
from g1stack.contract.obs_terms import OBS_TERMS, ObsInputs, TermContext
from g1stack.contract.policy_spec import MotionRef
from g1stack.contract.rotations import quat_mul
from g1stack.deploy.errors import PolicyLoadError
from g1stack.deploy.policy_runtime.files import read_capped
from g1stack.deploy.policy_runtime.layout import MotionRowLayout

MAX_MOTION_BYTES = 256 << 20
"""Largest reference-motion file ``load_motion`` reads, bytes (256 MiB: a 29-joint clip at 50 fps with body poses
is ~1 MiB per minute)."""


@dataclass(frozen=True, eq=False)
class MotionReference:
    """A reference clip resampled at the policy period, in the policy's joint order. Arrays are read-only."""

    ref: MotionRef
    """The MotionRef of the policy this clip was checked against."""
    path: Path
    """The .npz file."""
    sha256: str
    """SHA-256 of the file (equal to ``ref.sha256``)."""
    control_dt: float
    """Period of one row, s (the policy's control_dt)."""
    joint_pos: np.ndarray
    """Reference joint positions per tick, rad. Shape: (num_ticks, num_joints)."""
    joint_vel: np.ndarray
    """Reference joint velocities per tick, rad/s. Shape: (num_ticks, num_joints)."""
    anchor_pos_w: np.ndarray | None
    """Anchor-body position per tick, m, world frame of the clip. Shape: (num_ticks, 3); None if the file has none."""
    anchor_quat_w: np.ndarray | None
    """Anchor-body orientation per tick, unit (w, x, y, z). Shape: (num_ticks, 4); None if the file has none."""

    @property
    def num_ticks(self) -> int:
        """Policy ticks the clip lasts: the last row is at (num_ticks − 1)·control_dt ≤ (T − 1)/fps."""
        return int(self.joint_pos.shape[0])

    @property
    def duration_s(self) -> float:
        """Clip length, s: (num_frames − 1) / fps."""
        return (self.ref.num_frames - 1) / self.ref.fps


# -- the clip file -------------------------------------------------------------------------------------------------

_MOTION_KEYS = frozenset({"joint_names", "fps", "joint_pos", "joint_vel", "anchor_pos_w", "anchor_quat_w"})
"""The NPZ keys the runtime reads; others (body_pos_w, …) are ignored."""


def _motion_problem(field: str, message: str) -> ContractMismatch:
    return ContractMismatch(f"motion.{field}" if field else "motion", message)


def _npz_array(data: NpzFile, key: str, path: Path) -> np.ndarray:
    try:
        return np.asarray(data[key])
    except ValueError as exc:  # an object array saved with pickles (refused: allow_pickle=False)
        raise _motion_problem(key, f"{path.name}: cannot read {key!r} without pickles ({exc})") from None


def load_motion(
    path: str | Path,
    ref: MotionRef,
    joint_names: Sequence[str],
    control_dt: float,
    *,
    max_bytes: int = MAX_MOTION_BYTES,
) -> MotionReference:
    """Read and check the clip ``ref`` names from ``path``; resample it to ``control_dt``.

    The file is read once (at most ``max_bytes``, else PolicyLoadError); the SHA-256 is that of the bytes parsed.

    Raises ContractMismatch (``motion``, ``motion.sha256``, ``motion.fps``, ``motion.num_frames``,
    ``motion.joint_names``, ``motion.<key>``) when the file does not fit, PolicyLoadError when a file with the
    right hash still cannot be parsed.
    """
    path = Path(path)
    if not path.is_file():
        raise _motion_problem("", f"reference motion {ref.id!r} not found: {path} does not exist")
    # One read: the bytes hashed are the bytes parsed (re-opening the file after hashing it would let a file
    # swapped in between pass the check).
    raw = read_capped(path, max_bytes, what="reference motion")
    digest = hashlib.sha256(raw).hexdigest()
    if digest != ref.sha256:
        raise _motion_problem(
            "sha256",
            f"policy was trained on motion {ref.id!r} with sha256 {ref.sha256}, {path} has sha256 {digest}",
        )
    try:
        data = np.load(io.BytesIO(raw), allow_pickle=False)
    except Exception as exc:  # zipfile.BadZipFile, OSError, EOFError, ValueError
        raise PolicyLoadError(path, f"reference motion is not a readable .npz ({type(exc).__name__}: {exc})") from None
    with data:
        missing = [k for k in ("joint_names", "fps", "joint_pos", "joint_vel") if k not in data.files]
        if missing:
            raise _motion_problem(missing[0], f"{path.name} has no {missing} (keys: {sorted(data.files)})")
        arrays = {k: _npz_array(data, k, path) for k in data.files if k in _MOTION_KEYS}
    names = arrays["joint_names"]
    if names.dtype.kind not in "US" or names.ndim != 1:
        raise _motion_problem("joint_names", f"must be a 1-D string array, got {names.dtype} {names.shape}")
    clip_names = [str(n.decode() if isinstance(n, bytes) else n) for n in names.tolist()]
    fps = arrays["fps"].reshape(-1)
    if fps.size != 1 or not math.isclose(float(fps[0]), ref.fps, rel_tol=1e-9):
        raise _motion_problem("fps", f"the policy was trained on {ref.fps!r} fps, {path.name} has {fps.tolist()}")
    try:
        to_policy = JointMap.between(clip_names, tuple(joint_names), allow_extra=True)
    except JointMapError as exc:
        raise _motion_problem("joint_names", f"{path.name}: {exc}") from None
    t = ref.num_frames
    for key, width in (
        ("joint_pos", len(clip_names)),
        ("joint_vel", len(clip_names)),
        ("anchor_pos_w", 3),
        ("anchor_quat_w", 4),
    ):
        if key not in arrays:
            continue
        a = arrays[key]
        if a.shape != (t, width) or a.dtype.kind != "f":
            raise _motion_problem(
                "num_frames" if a.ndim == 2 and a.shape[1] == width else key,
                f"{path.name}: {key} has shape {a.shape} {a.dtype}, the policy expects ({t}, {width}) floats "
                f"(MotionRef.num_frames = {t})",
            )
        if not np.all(np.isfinite(a)):
            raise _motion_problem(key, f"{path.name}: {key} holds NaN or infinity")
    quat = arrays.get("anchor_quat_w")
    if quat is not None:
        norms = np.linalg.norm(quat, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            raise _motion_problem("anchor_quat_w", f"{path.name}: anchor_quat_w is not unit (norms {norms.min():g}…)")

    # Rows at t_k = k·control_dt, k = 0 … K−1, the last at or before the clip's end: the frames and weights
    # training resampled the clip with (contract.motion.frame_blend, at 1 / control_dt exactly as training asks),
    # so the reference is the same bits on both sides at any clip rate (sim_tests: the 30 fps parity test).
    blend = frame_blend(t, ref.fps, 1.0 / control_dt)

    def policy_order(a: np.ndarray) -> np.ndarray:
        return to_policy.apply(a.astype(np.float64))

    def frozen(a: np.ndarray) -> np.ndarray:
        a = np.ascontiguousarray(a, dtype=np.float64)
        a.flags.writeable = False
        return a

    anchor_pos = arrays.get("anchor_pos_w")
    return MotionReference(
        ref=ref,
        path=path,
        sha256=digest,
        control_dt=control_dt,
        joint_pos=frozen(blend.lerp(policy_order(arrays["joint_pos"]))),
        joint_vel=frozen(blend.lerp(policy_order(arrays["joint_vel"]))),
        anchor_pos_w=None if anchor_pos is None else frozen(blend.lerp(anchor_pos.astype(np.float64))),
        anchor_quat_w=None if quat is None else frozen(blend.slerp(quat.astype(np.float64))),
    )


# -- the per-tick table --------------------------------------------------------------------------------------------


def tabulate(table: np.ndarray, columns: dict[str, int], ctx: TermContext, j: int) -> None:
    """Fill the tabulated terms' columns of motion ``table`` (K, W) from each row's phase (column 2J + 7), with each
    term's numpy function at N = 1, as the ObsBuilder calls it."""
    phase_col = MotionRowLayout(j).phase
    for name, col in columns.items():
        term = OBS_TERMS[name]
        size = term.size_for(ctx.num_joints, ctx.num_actions)
        phase = np.zeros(1)
        inputs = ObsInputs(phase=phase)
        for row in table:
            phase[0] = row[phase_col]
            term.fn(inputs, ctx, row[None, col : col + size])


def build_motion_table(
    motion: MotionReference, j: int, width: int, tabulated: dict[str, int], ctx: TermContext
) -> tuple[np.ndarray, np.ndarray | None]:
    """Per motion tick k, the whole row the inputs read: joint_pos, joint_vel, anchor position and orientation
    (identity / zeros where the clip has none), phase k / K, and the tabulated terms' raw values (the phase term's
    sin, cos) computed by the contract's own term functions (kernels do not re-derive transcendental functions).

    Returns the table (K, ``width``) float64 and, where the clip has an anchor orientation, a view of its orientation
    columns (K, 4), which ``align_heading`` turns at reset (None otherwise).
    """
    row = MotionRowLayout(j)
    k = motion.num_ticks
    table = np.zeros((k, width))
    table[:, row.joint_pos : row.joint_vel] = motion.joint_pos
    table[:, row.joint_vel : row.anchor_pos_w] = motion.joint_vel
    if motion.anchor_pos_w is not None:
        table[:, row.anchor_pos_w : row.anchor_quat_w] = motion.anchor_pos_w
    table[:, row.anchor_quat_w] = 1.0
    quat_table = None
    if motion.anchor_quat_w is not None:
        table[:, row.anchor_quat_w : row.phase] = motion.anchor_quat_w
        quat_table = table[:, row.anchor_quat_w : row.phase]
    table[:, row.phase] = np.arange(k) / k  # the same division as k / num_ticks in Python
    tabulate(table, tabulated, ctx, j)
    return table, quat_table


def _yaw(q: np.ndarray) -> float:
    """Heading of a (w, x, y, z) quaternion, rad (rotation about world z)."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def align_heading(quat_table: np.ndarray, original: np.ndarray, robot_anchor_quat: np.ndarray, align: bool) -> None:
    """Write into ``quat_table`` (K, 4) the clip's anchor orientations ``original`` (K, 4) rotated about world z so
    the first row faces where the robot's anchor (``robot_anchor_quat``, (1, 4)) faces.

    The IMU's heading is arbitrary; training started every episode with the robot on the reference. A robot
    orientation that is not finite, or ``align`` False (heading "none": a graph reference used in its own world
    frame), writes the clip unturned.
    """
    delta = _yaw(robot_anchor_quat[0]) - _yaw(original[0]) if np.all(np.isfinite(robot_anchor_quat)) else 0.0
    if not align:
        delta = 0.0
    turn = np.array([math.cos(0.5 * delta), 0.0, 0.0, math.sin(0.5 * delta)])
    np.copyto(quat_table, quat_mul(turn, original))
