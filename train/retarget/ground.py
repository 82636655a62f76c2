"""Feet on the ground: stance detection on the source, pinning of stance feet, and the root height correction.

- :func:`detect_stance`: a foot is in stance on a frame when every one of its source keypoints (ankle, toe) is
  within ``height_m`` of its resting level and moves slower than ``speed_m_s`` horizontally. The resting level of
  keypoint k is the 5th percentile of its height over the clip and over both feet (pooled, so a foot held up for
  the whole clip does not count its raised height as rest). Short runs are then cleaned up (gaps shorter than
  ``min_swing_s`` filled, stances shorter than ``min_stance_s`` dropped).
- :func:`pin_stance`: during each stance run the foot target keeps one horizontal position (the run's mean) and one
  yaw (circular mean): no foot sliding.
- :func:`root_height_correction`: after IK, the vertical shift of the whole robot per frame that puts the lowest
  stance sole on the floor (no floating) and nothing below it beyond the tolerance (no penetration), smoothed.

pure numpy; Shapes use T frames, F feet, K keypoints per foot.
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.contract.errors import SpecError
from g1stack.train.retarget.mapping import StanceSpec

REST_PERCENTILE = 5.0
"""Percentile of a keypoint's height taken as its resting (on the floor) level, %."""


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), …]`` of the True runs of a 1-D mask (stop exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def clean_mask(mask: np.ndarray, min_true: int, min_false: int) -> np.ndarray:
    """Fill interior False gaps shorter than ``min_false`` frames, then drop True runs shorter than ``min_true``.

    Shape: (T,) → (T,) bool.
    """
    out = np.asarray(mask, dtype=bool).copy()
    t = out.size
    for a, b in runs(~out):
        if a > 0 and b < t and b - a < min_false:  # a gap between two stances, not at the clip's ends
            out[a:b] = True
    for a, b in runs(out):
        if b - a < min_true:
            out[a:b] = False
    return out


def detect_stance(keypoints: np.ndarray, fps: float, spec: StanceSpec) -> np.ndarray:
    """Stance mask of each foot from its source keypoints (see the module docstring).

    ``keypoints``: world positions, m, z up. Shape: (T, F, K, 3) → (T, F) bool.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 4 or kp.shape[-1] != 3:
        raise SpecError("keypoints", f"must have shape (T, feet, keypoints, 3), got {kp.shape}")
    if kp.shape[0] < 2:
        raise SpecError("keypoints", f"stance detection needs at least 2 frames, got {kp.shape[0]}")
    z = kp[..., 2]
    rest = np.percentile(z, REST_PERCENTILE, axis=(0, 1))  # (K,): pooled over frames and feet
    low = np.all(z - rest < spec.height_m, axis=-1)  # (T, F)
    vel = np.gradient(kp[..., :2], 1.0 / fps, axis=0, edge_order=1)
    slow = np.all(np.linalg.norm(vel, axis=-1) < spec.speed_m_s, axis=-1)
    raw = low & slow
    min_true = max(1, math.ceil(spec.min_stance_s * fps))
    min_false = max(1, math.ceil(spec.min_swing_s * fps))
    return np.stack([clean_mask(raw[:, f], min_true, min_false) for f in range(raw.shape[1])], axis=1)


def yaw_of(rot: np.ndarray) -> np.ndarray:
    """Heading of a rotation's x axis in the horizontal plane, rad. Shape: (..., 3, 3) → (...)."""
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """Rotation about world z by ``yaw`` rad. Shape: (...) → (..., 3, 3)."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((*np.shape(yaw), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def pin_stance(pos: np.ndarray, yaw: np.ndarray, stance: np.ndarray, rest_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Foot targets with each stance run held at one place: mean xy, circular-mean yaw, height ``rest_z`` (m).

    Shapes: pos (T, F, 3) m, yaw (T, F) rad, stance (T, F) bool → (pos, yaw) of the same shapes (copies).
    """
    pos = np.array(pos, dtype=np.float64, copy=True)
    yaw = np.array(yaw, dtype=np.float64, copy=True)
    for f in range(stance.shape[1]):
        for a, b in runs(stance[:, f]):
            pos[a:b, f, :2] = pos[a:b, f, :2].mean(axis=0)
            pos[a:b, f, 2] = rest_z
            yaw[a:b, f] = math.atan2(np.sin(yaw[a:b, f]).mean(), np.cos(yaw[a:b, f]).mean())
    return pos, yaw


def gaussian_smooth(values: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing along axis 0 (edges padded with the end values); a convex combination of
    neighbouring frames, so values inside a box (joint limits) stay inside it. Shape: (T, ...) → (T, ...)."""
    v = np.asarray(values, dtype=np.float64)
    if sigma_frames <= 0.0 or v.shape[0] < 2:
        return v.copy()
    radius = max(1, math.ceil(3.0 * sigma_frames))
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_frames) ** 2)
    k /= k.sum()
    padded = np.concatenate([np.repeat(v[:1], radius, axis=0), v, np.repeat(v[-1:], radius, axis=0)], axis=0)
    flat = padded.reshape(padded.shape[0], -1)
    # sliding windows (T, n, 2r+1) · kernel: vectorised over frames and channels
    windows = np.lib.stride_tricks.sliding_window_view(flat, 2 * radius + 1, axis=0)
    return (windows @ k).reshape(v.shape)


def lowpass_sigma_frames(cutoff_hz: float, fps: float) -> float:
    """σ (frames) of the Gaussian whose −3 dB point is ``cutoff_hz``: |H(f)| = exp(−2π²σ²f²) = 1/√2 at
    f = √(ln 2) / (2πσ) ≈ 0.1325 / σ (σ in s)."""
    return math.sqrt(math.log(2.0)) / (2.0 * math.pi * cutoff_hz) * fps


def root_height_correction(
    lowest_z: np.ndarray,
    foot_lowest_z: np.ndarray,
    stance: np.ndarray,
    *,
    tolerance_m: float,
    smooth_frames: float = 1.0,
) -> np.ndarray:
    """Vertical shift of the robot per frame, m: stance soles onto the floor, nothing below −``tolerance_m``.

    On a frame with a stance foot the shift puts the lowest stance sole at z = 0; otherwise it lifts the robot only
    when something penetrates. The shift is smoothed (Gaussian, ``smooth_frames`` σ), then raised where needed so
    that no frame penetrates beyond the tolerance (the floor constraint wins over smoothness).

    Shapes: lowest_z (T,) lowest robot collision point, foot_lowest_z (T, F) lowest sole point of each foot, stance
    (T, F) bool → (T,).
    """
    lowest_z = np.asarray(lowest_z, dtype=np.float64)
    stance_low = np.where(stance, foot_lowest_z, np.inf).min(axis=1)  # lowest stance sole, +inf without stance
    shift = np.where(np.isfinite(stance_low), -stance_low, np.maximum(0.0, -lowest_z))
    shift = gaussian_smooth(shift, smooth_frames)
    return np.maximum(shift, -lowest_z - tolerance_m + 1e-4)  # a little inside the tolerance
