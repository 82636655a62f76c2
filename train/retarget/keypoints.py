"""Reader of global joint-position sequences (markerless capture, other tools' exports) stored as ``.npz``.

Keys (no pickles):

==================  ===========================================================================================
key                 content
==================  ===========================================================================================
``positions``       float, shape (T, J, 3): world position of each joint per frame, in file units
``joint_names``     string array, shape (J,): the joint of each column (unique)
``fps``             number (scalar or shape (1,)), Hz
==================  ===========================================================================================

``unit_m`` (metres per file unit) and ``up`` (``"z"`` or ``"y"``, the file's up axis, converted like a BVH file's)
are arguments, not keys. Errors are SpecError naming the file, key, frame and joint. numpy only.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from g1stack.contract.errors import SpecError
from g1stack.train.retarget.bvh import UP_AXES
from g1stack.train.retarget.source import SourceMotion

KEYPOINT_KEYS = ("positions", "joint_names", "fps")


def read_keypoints(path: str | os.PathLike[str], *, unit_m: float = 1.0, up: str = "z") -> SourceMotion:
    """Read a keypoint ``.npz`` into a :class:`SourceMotion` (m, z up).

    Raises SpecError (field = key, message starting with the file name) for a missing file, a missing key, a wrong
    shape or dtype, non-finite positions (frame and joint named), duplicate names, fps ≤ 0 or fewer than 2 frames.
    """
    p = Path(path)
    if not p.is_file():
        raise SpecError("", f"{p}: no such file")
    if up not in UP_AXES:
        raise SpecError("up", f"must be one of {sorted(UP_AXES)}, got {up!r}")
    if not (np.isfinite(unit_m) and unit_m > 0.0):
        raise SpecError("unit_m", f"must be a number > 0 (metres per file unit), got {unit_m!r}")
    try:
        with np.load(p, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except Exception as exc:  # BadZipFile, pickled object arrays (ValueError), OSError
        raise SpecError("", f"{p}: not a readable .npz without pickles ({type(exc).__name__}: {exc})") from None
    missing = [k for k in KEYPOINT_KEYS if k not in arrays]
    if missing:
        raise SpecError(
            missing[0], f"{p.name} has no key(s) {missing} (keys: {sorted(arrays)}; expected {list(KEYPOINT_KEYS)})"
        )
    names = arrays["joint_names"]
    if names.ndim != 1 or names.dtype.kind not in "US":
        raise SpecError("joint_names", f"{p.name}: must be a 1-D string array, got {names.dtype} {names.shape}")
    pos = arrays["positions"]
    if pos.dtype.kind not in "fiu":
        raise SpecError("positions", f"{p.name}: must hold numbers, got dtype {pos.dtype}")
    if pos.ndim != 3 or pos.shape[1:] != (names.size, 3):
        raise SpecError(
            "positions", f"{p.name}: has shape {pos.shape}, expected (T, {names.size}, 3) for {names.size} joint names"
        )
    fps = arrays["fps"]
    if fps.size != 1 or fps.dtype.kind not in "fiu":
        raise SpecError("fps", f"{p.name}: must be one number, got {fps.dtype} {fps.shape}")
    axes = UP_AXES[up]
    try:
        return SourceMotion(
            joint_names=tuple(str(n) for n in names.tolist()),
            positions=(pos.astype(np.float64) * unit_m) @ axes.T,
            fps=float(fps.reshape(-1)[0]),
            source=f"{p.name} (keypoints npz)",
        )
    except SpecError as exc:
        raise SpecError(exc.field, f"{p.name}: {exc.message}") from None


def write_keypoints(path: str | os.PathLike[str], motion: SourceMotion) -> Path:
    """Write ``motion`` in the keypoint format (m, z up: read it back with ``unit_m=1, up="z"``)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez(p, positions=motion.positions, joint_names=np.array(motion.joint_names), fps=np.array(motion.fps))
    return p
