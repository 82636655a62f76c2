"""Stance detection, pinning, the height correction and the Gaussian low-pass, on hand-made numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from g1stack.train.retarget.ground import (
    clean_mask,
    detect_stance,
    gaussian_smooth,
    lowpass_sigma_frames,
    pin_stance,
    root_height_correction,
    runs,
)
from g1stack.train.retarget.mapping import StanceSpec


def test_runs_and_clean_mask() -> None:
    m = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 1], dtype=bool)
    assert runs(m) == [(0, 2), (3, 6), (9, 10)]
    # gap of 1 (frame 2) filled with min_false=2; the lone last frame (a 1-frame run) dropped with min_true=2
    assert clean_mask(m, 2, 2).astype(int).tolist() == [1, 1, 1, 1, 1, 1, 0, 0, 0, 0]


def test_detect_stance_low_and_slow() -> None:
    fps = 10.0
    t = 20
    kp = np.zeros((t, 2, 1, 3))  # 2 feet, 1 keypoint
    # foot 0 stands still on the floor for frames 0-9, then rises 0.1 m (height above rest 0.1 > 0.05)
    kp[10:, 0, 0, 2] = 0.1
    # foot 1 stays on the floor but slides 0.1 m per frame (1 m/s > 0.35 m/s) from x = 0 at frame 4 to 1.0 at 14
    x = np.zeros(t)
    x[5:15] = np.arange(1, 11) * 0.1
    x[15:] = 1.0
    kp[:, 1, 0, 0] = x
    spec = StanceSpec(height_m=0.05, speed_m_s=0.35, min_stance_s=0.2, min_swing_s=0.2)
    s = detect_stance(kp, fps, spec)
    assert s[:, 0].astype(int).tolist() == [1] * 10 + [0] * 10
    # central differences see the slide on frames 4-14 (frame 4: (x5 − x3)/0.2 s = 0.1/0.2 = 0.5 m/s; frame 14:
    # (x15 − x13)/0.2 = 0.5 m/s; frame 15: (x16 − x14)/0.2 = 0)
    assert s[:, 1].astype(int).tolist() == [1] * 4 + [0] * 11 + [1] * 5


def test_pin_stance_holds_mean_xy_and_yaw() -> None:
    pos = np.zeros((4, 1, 3))
    pos[:, 0, 0] = [0.0, 0.01, 0.03, 0.5]
    yaw = np.array([[0.1], [0.2], [0.3], [1.0]])
    stance = np.array([[1], [1], [1], [0]], dtype=bool)
    p, y = pin_stance(pos, yaw, stance, rest_z=0.035)
    np.testing.assert_allclose(p[:3, 0, 0], 0.04 / 3)  # mean of 0, 0.01, 0.03
    np.testing.assert_allclose(p[:3, 0, 2], 0.035)
    assert p[3, 0, 0] == 0.5 and p[3, 0, 2] == 0.0  # swing frame untouched
    np.testing.assert_allclose(y[:3, 0], math.atan2(np.sin([0.1, 0.2, 0.3]).mean(), np.cos([0.1, 0.2, 0.3]).mean()))


def test_root_height_correction() -> None:
    # frame 0: stance foot 2 cm above the floor → shift −0.02; frame 1: no stance, lowest point −1 cm → +0.01;
    # frame 2: no stance, all above → 0.
    lowest = np.array([0.02, -0.01, 0.05])
    feet = np.array([[0.02], [0.0], [0.05]])
    stance = np.array([[True], [False], [False]])
    shift = root_height_correction(lowest, feet, stance, tolerance_m=0.005, smooth_frames=0.0)
    np.testing.assert_allclose(shift, [-0.02, 0.01, 0.0])
    # smoothing never lets a frame penetrate beyond the tolerance: lowest + shift ≥ −tolerance
    smooth = root_height_correction(lowest, feet, stance, tolerance_m=0.005, smooth_frames=2.0)
    assert np.all(lowest + smooth >= -0.005)


def test_gaussian_smooth_is_convex_and_zero_phase() -> None:
    step = np.r_[np.zeros(10), np.ones(10)]
    out = gaussian_smooth(step, 2.0)
    assert out.min() >= 0.0 and out.max() <= 1.0  # a convex combination: joint limits hold
    np.testing.assert_allclose(out[9] + out[10], 1.0, atol=1e-12)  # symmetric about the step: no delay
    np.testing.assert_allclose(gaussian_smooth(np.full((5, 2), 3.0), 1.5), 3.0)  # constants unchanged


def test_lowpass_sigma() -> None:
    # σ_t = √(ln 2)/(2π f_c); at f_c = 5 Hz σ_t = 0.026500 s → 1.3250 frames at 50 fps
    assert lowpass_sigma_frames(5.0, 50.0) == pytest.approx(1.3250, abs=1e-4)
