"""Reference state initialisation (train/env/start_states.py): bins, modes, adaptive weights, clip weights, noise."""

from __future__ import annotations

import numpy as np
import pytest

from g1stack.contract.errors import SpecError
from g1stack.contract.motion import quat_exp
from g1stack.train.env.start_states import ResetNoiseConfig, StartSampler, reset_noise

CHI2_9_DOF_P999 = 27.877  # χ²(9) 0.999 quantile: a uniform sampler exceeds it 1 time in 1000


def test_bins_are_equal_and_at_most_bin_s_wide() -> None:
    s = StartSampler([10.0, 2.5, 0.0], mode="adaptive", rng=0)
    # 10 s → 10 bins of 1 s; 2.5 s → ⌈2.5⌉ = 3 bins of 0.8333 s; a single-frame clip → 1 bin of 0 s
    np.testing.assert_array_equal(s.num_bins, [10, 3, 1])
    np.testing.assert_allclose(s.bin_width_s, [1.0, 2.5 / 3, 0.0])
    np.testing.assert_array_equal(s.bin_offsets, [0, 10, 13, 14])
    # clip time → flat bin, clamped into the clip: 10 s (the end) is the last bin, −1 s the first
    np.testing.assert_array_equal(
        s.bins_of(np.array([0, 0, 0, 1, 1, 2]), np.array([0.0, 9.99, 10.0, 1.7, -1.0, 0.0])), [0, 9, 9, 12, 10, 13]
    )


def test_start_mode_always_starts_at_zero() -> None:
    clip_ids, times = StartSampler([10.0, 4.0], mode="start", rng=1).sample(100)
    np.testing.assert_array_equal(times, np.zeros(100))
    assert set(clip_ids.tolist()) == {0, 1}


def test_uniform_mode_is_uniform_even_after_failures() -> None:
    s = StartSampler([10.0], mode="uniform", ema_alpha=0.5, rng=2)
    s.record(np.zeros(50, int), np.full(50, 3.5), np.ones(50, bool))  # ignored by uniform sampling
    _, times = s.sample(20_000)
    assert times.min() >= 0.0 and times.max() < 10.0
    counts = np.bincount(times.astype(int), minlength=10)
    # χ² = Σ (O − E)² / E with E = 2000 per 1-s bin, 9 degrees of freedom
    chi2 = float(((counts - 2000.0) ** 2 / 2000.0).sum())
    assert chi2 < CHI2_9_DOF_P999
    np.testing.assert_allclose(s.probabilities(0), np.full(10, 0.1))


def test_adaptive_without_failures_is_uniform() -> None:
    s = StartSampler([10.0], mode="adaptive", rng=3)
    # every bin holds only the floor 0.1 / 10 → 0.1 each
    np.testing.assert_allclose(s.probabilities(0), np.full(10, 0.1), rtol=1e-12)
    _, times = s.sample(20_000)
    chi2 = float(((np.bincount(times.astype(int), minlength=10) - 2000.0) ** 2 / 2000.0).sum())
    assert chi2 < CHI2_9_DOF_P999


def test_adaptive_concentrates_on_the_failing_bin() -> None:
    s = StartSampler([10.0], mode="adaptive", ema_alpha=0.1, rng=4)
    # 10 episodes failed at t = 7.5 s (bin 7), 5 others timed out elsewhere: ema[7] = 0.1·10 = 1.0
    s.record(np.zeros(15, int), np.r_[np.full(10, 7.5), np.full(5, 2.0)], np.r_[np.ones(10, bool), np.zeros(5, bool)])
    np.testing.assert_allclose(s.failure_ema(0), np.eye(1, 10, 7).ravel(), rtol=1e-12)
    # p_7 = (1.0 + 0.01) / (1.0 + 10·0.01) = 0.918182; the rest 0.01 / 1.1 = 0.0090909
    expected = np.full(10, 0.01 / 1.1)
    expected[7] = 1.01 / 1.1
    np.testing.assert_allclose(s.probabilities(0), expected, rtol=1e-12)
    _, times = s.sample(5000)
    frac = np.mean((times >= 7.0) & (times < 8.0))
    assert abs(frac - 0.918182) < 0.02  # binomial σ = √(0.918·0.082/5000) = 0.0039
    # one step without failures decays the EMA: ema[7] = 0.9 → p_7 = 0.91 / 1.0 = 0.91
    s.record(np.zeros(0, int), np.zeros(0), np.zeros(0, bool))
    assert s.probabilities(0)[7] == pytest.approx(0.91, rel=1e-12)


def test_adaptive_with_bm_defaults_over_many_steps() -> None:
    s = StartSampler([10.0], mode="adaptive", rng=5)  # α = 0.001, floor 0.1
    for _ in range(1000):
        s.record(np.array([0]), np.array([3.2]), np.array([True]))
    # ema[3] = 1 − 0.999^1000 = 0.632305 → p_3 = (0.632305 + 0.01) / (0.632305 + 0.1) = 0.877100
    assert s.probabilities(0)[3] == pytest.approx(0.8771003172117947, rel=1e-9)
    _, times = s.sample(4000)
    assert abs(np.mean((times >= 3.0) & (times < 4.0)) - 0.8771) < 0.025


def test_kernel_lends_weight_to_the_bins_before_a_failure() -> None:
    s = StartSampler([10.0], mode="adaptive", ema_alpha=0.1, kernel_size=3, kernel_lambda=0.8, rng=6)
    s.record(np.zeros(10, int), np.full(10, 7.5), np.ones(10, bool))
    # weights w = 0.01 everywhere, 1.01 at bin 7; kernel k = (1, 0.8, 0.64) / 2.44, p'_b = Σ_i k_i w_{b+i}:
    # p'_5 = (0.01 + 0.008 + 0.6464) / 2.44 = 0.272295, p'_6 = 0.8244 / 2.44 = 0.337869, p'_7 = 1.0244 / 2.44 =
    # 0.419836, others (bins 8, 9 included: the last bin is replicated) 0.01; Σ = 1.1 → divide by 1.1
    expected = np.full(10, 0.01 / 1.1)
    expected[5:8] = [0.24754098360655738, 0.30715350223546944, 0.38166915052160955]
    np.testing.assert_allclose(s.probabilities(0), expected, rtol=1e-12)


def test_clip_weights_are_respected_and_clips_keep_their_own_bins() -> None:
    s = StartSampler([10.0, 2.5, 5.0], mode="adaptive", ema_alpha=0.5, rng=7, clip_weights=[1.0, 3.0, 0.0])
    # clip 1 fails in its last bin [1.667, 2.5): only clip 1's probabilities move
    s.record(np.array([1, 1]), np.array([2.4, 2.5]), np.array([True, True]))
    np.testing.assert_allclose(s.probabilities(0), np.full(10, 0.1), rtol=1e-12)
    # clip 1: ema = (0, 0, 0.5·2 = 1) + floor 0.1/3 → p = (0.0333, 0.0333, 1.0333) / 1.1
    np.testing.assert_allclose(s.probabilities(1), np.array([0.1 / 3, 0.1 / 3, 1 + 0.1 / 3]) / 1.1, rtol=1e-12)
    clip_ids, times = s.sample(10_000)
    assert not np.any(clip_ids == 2)  # weight 0
    assert abs(np.mean(clip_ids == 1) - 0.75) < 0.02  # 3 / (1 + 3); σ = 0.0043
    t1 = times[clip_ids == 1]
    assert t1.min() >= 0.0 and t1.max() < 2.5
    assert abs(np.mean(t1 >= 2.5 * 2 / 3) - (1 + 0.1 / 3) / 1.1) < 0.02  # 0.939394
    t0 = times[clip_ids == 0]
    assert t0.min() >= 0.0 and t0.max() < 10.0


def test_same_seed_same_starts_and_the_stream_can_be_swapped() -> None:
    a, b = StartSampler([10.0, 3.0], rng=13), StartSampler([10.0, 3.0], rng=13)
    for x, y in zip(a.sample(50), b.sample(50), strict=True):
        np.testing.assert_array_equal(x, y)
    a.rng, b.rng = np.random.default_rng(14), np.random.default_rng(14)
    np.testing.assert_array_equal(a.sample(50)[1], b.sample(50)[1])


def test_state_dict_round_trip() -> None:
    a = StartSampler([10.0, 3.0], rng=8, ema_alpha=0.2)
    a.record(np.array([1]), np.array([1.5]), np.array([True]))
    b = StartSampler([10.0, 3.0], rng=9, ema_alpha=0.2)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(b.probabilities(1), a.probabilities(1))
    with pytest.raises(ValueError, match="bins"):
        StartSampler([10.0, 4.0]).load_state_dict(a.state_dict())


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"clip_durations_s": []}, "clip_durations_s"),
        ({"clip_durations_s": [-1.0]}, "clip_durations_s"),
        ({"mode": "random"}, "mode"),
        ({"bin_s": 0.0}, "bin_s"),
        ({"ema_alpha": 0.0}, "ema_alpha"),
        ({"uniform_floor": 0.0}, "uniform_floor"),
        ({"kernel_size": 0}, "kernel_size"),
        ({"kernel_lambda": 1.5}, "kernel_lambda"),
        ({"clip_weights": [1.0, 2.0]}, "clip_weights"),
    ],
)
def test_sampler_arguments_are_validated(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"clip_durations_s": [5.0], **kwargs}
    with pytest.raises(SpecError) as info:
        StartSampler(**args)  # type: ignore[arg-type]
    assert info.value.field == field


# ----- reset noise -------------------------------------------------------------------------------------------------


def _zyx_euler(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of q = q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll). Shape: (n, 4) → (n, 3)."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            np.arcsin(np.clip(2 * (w * y - z * x), -1, 1)),
            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
        ],
        axis=1,
    )


def test_reset_noise_ranges() -> None:
    cfg = ResetNoiseConfig()
    pos, rotvec, joints = reset_noise(4000, np.random.default_rng(10), cfg, num_joints=29)
    assert pos.shape == rotvec.shape == (4000, 3) and joints.shape == (4000, 29)
    # x/y ±0.05, z ±0.01 m; joints ±0.1 rad; each range filled almost to its edge
    for got, half in ((np.abs(pos).max(axis=0), [0.05, 0.05, 0.01]), (np.abs(joints).max(), 0.1)):
        assert np.all(got <= half) and np.all(got > 0.98 * np.asarray(half))
    # roll/pitch ±0.1, yaw ±0.2 rad, recovered from the composed rotation
    rpy = np.abs(_zyx_euler(quat_exp(rotvec))).max(axis=0)
    assert np.all(rpy <= np.array([0.1, 0.1, 0.2]) + 1e-12) and np.all(rpy > [0.098, 0.098, 0.196])


def test_reset_noise_single_axis_and_off() -> None:
    _, rotvec, _ = reset_noise(100, np.random.default_rng(11), ResetNoiseConfig(root_rot=(0.0, 0.0, 0.2)), num_joints=2)
    # yaw only: the rotation vector is (0, 0, ψ)
    np.testing.assert_allclose(rotvec[:, :2], 0.0, atol=1e-15)
    assert np.abs(rotvec[:, 2]).max() <= 0.2
    off = ResetNoiseConfig(root_pos=(0.0, 0.0, 0.0), root_rot=(0.0, 0.0, 0.0), joint_pos=0.0)
    for arr in reset_noise(5, np.random.default_rng(12), off, num_joints=3):
        np.testing.assert_array_equal(arr, 0.0)
    with pytest.raises(SpecError, match="root_rot"):
        ResetNoiseConfig(root_rot=(0.1, 0.1))  # type: ignore[arg-type]
