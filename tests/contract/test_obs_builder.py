"""ObsBuilder: history layouts written out by hand, reset semantics, processing order, noise, batching."""

from __future__ import annotations

import dataclasses
import tracemalloc
from collections.abc import Callable

import numpy as np
import pytest

from g1stack.contract import (
    ContractMismatch,
    ObsBuilder,
    ObsInputs,
    ObsSpec,
    ObsTermSpec,
    PolicySpec,
    TermContext,
    term_spec,
)

# A toy policy: 1 joint, 2 actions; term "a" = last_action (size 2), term "b" = joint_vel (size 1).
TOY = TermContext(num_joints=1, num_actions=2, default_pos=np.zeros(1))


def _toy_inputs(*steps: float) -> ObsInputs:
    """Step t of env k gives last_action = (t, 10 t) and joint_vel = 100 t."""
    t = np.asarray(steps, dtype=np.float64)
    return ObsInputs(last_action=np.stack([t, 10 * t], axis=1), joint_vel=100 * t[:, None])


def _toy(layout: str, history: int = 3, num_envs: int = 1, **kwargs: object) -> ObsBuilder:
    terms = (
        ObsTermSpec("last_action", 2, history_length=history, **kwargs),  # type: ignore[arg-type]
        ObsTermSpec("joint_vel", 1, history_length=history),
    )
    return ObsBuilder(ObsSpec(terms, history_layout=layout), TOY, num_envs)


def test_term_major_history_of_three_frames() -> None:
    # Each term's frames oldest → newest, then the next term: [a(t−2) a(t−1) a(t) | b(t−2) b(t−1) b(t)].
    # The first compute fills the whole history with frame 1.
    b = _toy("term_major")
    np.testing.assert_array_equal(b.compute(_toy_inputs(1)), [[1, 10, 1, 10, 1, 10, 100, 100, 100]])
    np.testing.assert_array_equal(b.compute(_toy_inputs(2)), [[1, 10, 1, 10, 2, 20, 100, 100, 200]])
    np.testing.assert_array_equal(b.compute(_toy_inputs(3)), [[1, 10, 2, 20, 3, 30, 100, 200, 300]])
    np.testing.assert_array_equal(b.compute(_toy_inputs(4)), [[2, 20, 3, 30, 4, 40, 200, 300, 400]])


def test_frame_major_history_of_three_frames() -> None:
    # Whole frames oldest → newest: [a(t−2) b(t−2) | a(t−1) b(t−1) | a(t) b(t)].
    b = _toy("frame_major")
    b.compute(_toy_inputs(1))
    b.compute(_toy_inputs(2))
    np.testing.assert_array_equal(b.compute(_toy_inputs(3)), [[1, 10, 100, 2, 20, 200, 3, 30, 300]])
    np.testing.assert_array_equal(b.compute(_toy_inputs(4)), [[2, 20, 200, 3, 30, 300, 4, 40, 400]])


def test_mixed_history_lengths_in_term_major() -> None:
    obs = ObsSpec((ObsTermSpec("last_action", 2, history_length=1), ObsTermSpec("joint_vel", 1, history_length=2)))
    b = ObsBuilder(obs, TOY, 1)
    b.compute(_toy_inputs(1))
    np.testing.assert_array_equal(b.compute(_toy_inputs(2)), [[2, 20, 100, 200]])


def test_reset_refills_only_the_given_envs() -> None:
    b = _toy("term_major", num_envs=2)
    for t in (1, 2, 3):
        b.compute(_toy_inputs(t, t))
    assert b.reset(np.array([1])) is None  # env 1 is refilled by the next frame
    out = b.compute(_toy_inputs(4, 4))
    np.testing.assert_array_equal(out[0], [2, 20, 3, 30, 4, 40, 200, 300, 400])
    np.testing.assert_array_equal(out[1], [4, 40, 4, 40, 4, 40, 400, 400, 400])
    # With inputs the history is refilled at once; the other env and the step counter are untouched.
    out = b.reset(np.array([True, False]), _toy_inputs(5, 99))
    assert out is not None
    np.testing.assert_array_equal(out[0], [5, 50, 5, 50, 5, 50, 500, 500, 500])
    np.testing.assert_array_equal(out[1], [4, 40, 4, 40, 4, 40, 400, 400, 400])
    out = b.compute(_toy_inputs(6, 6))
    np.testing.assert_array_equal(out[0], [5, 50, 5, 50, 6, 60, 500, 500, 600])
    np.testing.assert_array_equal(out[1], [4, 40, 4, 40, 6, 60, 400, 400, 600])
    b.reset()  # all envs
    np.testing.assert_array_equal(b.compute(_toy_inputs(7, 8))[:, :2], [[7, 70], [8, 80]])
    np.testing.assert_array_equal(b.out[:, 6:], [[700] * 3, [800] * 3])


def test_clip_applies_before_scale_in_raw_units() -> None:
    # joint_vel raw (2, −5, 0.5) rad/s, clip ±1 rad/s, scale 10: (10, −10, 5). Scaling first would give (1, −1, 1).
    ctx = TermContext(num_joints=3, num_actions=3, default_pos=np.zeros(3))
    b = ObsBuilder(ObsSpec((ObsTermSpec("joint_vel", 3, scale=10.0, clip=1.0),)), ctx, 1)
    np.testing.assert_array_equal(b.compute(ObsInputs(joint_vel=np.array([[2.0, -5.0, 0.5]]))), [[10, -10, 5]])
    per_element = ObsBuilder(ObsSpec((ObsTermSpec("joint_vel", 3, scale=(1.0, 2.0, 4.0)),)), ctx, 1)
    np.testing.assert_array_equal(per_element.compute(ObsInputs(joint_vel=np.array([[1.0, 1.0, 1.0]]))), [[1, 2, 4]])


def _noise_builder(rng: np.random.Generator | None, num_envs: int = 2000) -> ObsBuilder:
    # velocity_command: noise ±0.5, no clip. joint_vel (3 joints): noise ±0.5, clip ±0.2 (after noise), scale 2.
    # last_action: no noise.
    ctx = TermContext(num_joints=3, num_actions=2, default_pos=np.zeros(3))
    obs = ObsSpec(
        (
            ObsTermSpec("velocity_command", 3, noise=0.5),
            ObsTermSpec("joint_vel", 3, noise=0.5, clip=0.2, scale=2.0),
            ObsTermSpec("last_action", 2),
        )
    )
    return ObsBuilder(obs, ctx, num_envs, rng=rng)


def _zero_inputs(num_envs: int) -> ObsInputs:
    return ObsInputs(
        velocity_command=np.zeros((num_envs, 3)),
        joint_vel=np.zeros((num_envs, 3)),
        last_action=np.full((num_envs, 2), 0.25),
    )


def test_noise_is_uniform_in_raw_units_then_clipped_then_scaled() -> None:
    b = _noise_builder(np.random.default_rng(0))
    assert b.noise_enabled
    out = b.compute(_zero_inputs(2000)).astype(np.float64)
    cmd, vel, act = out[:, :3], out[:, 3:6], out[:, 6:]
    assert cmd.min() >= -0.5
    assert cmd.max() < 0.5
    assert cmd.min() < -0.49
    assert cmd.max() > 0.49
    assert abs(cmd.mean()) < 0.02  # mean of U(−0.5, 0.5) over 6000 draws: σ ≈ 0.0037
    # Clip (±0.2) after noise, then ×2: values lie in ±0.4 and many sit exactly on the bound.
    assert np.abs(vel).max() == pytest.approx(0.4)
    assert (np.abs(vel) == np.float32(0.4)).mean() > 0.4
    np.testing.assert_array_equal(act, 0.25)  # noise 0 → untouched


def test_noise_needs_an_rng_and_is_reproducible() -> None:
    quiet = _noise_builder(None)
    assert not quiet.noise_enabled
    np.testing.assert_array_equal(quiet.compute(_zero_inputs(2000))[:, :6], 0.0)
    a = _noise_builder(np.random.default_rng(7)).compute(_zero_inputs(2000)).copy()
    b = _noise_builder(np.random.default_rng(7)).compute(_zero_inputs(2000))
    c = _noise_builder(np.random.default_rng(8)).compute(_zero_inputs(2000))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_the_clean_frame_is_the_frame_without_the_noise_clipped_and_scaled() -> None:
    ctx = TermContext(num_joints=3, num_actions=2, default_pos=np.zeros(3))
    obs = ObsSpec(
        (
            ObsTermSpec("velocity_command", 3, noise=0.5),
            ObsTermSpec("joint_vel", 3, noise=0.5, clip=0.2, scale=2.0),
            ObsTermSpec("last_action", 2),
        )
    )
    noisy = ObsBuilder(obs, ctx, 64, rng=np.random.default_rng(0), keep_clean_frame=True)
    quiet = ObsBuilder(obs, ctx, 64)
    rng = np.random.default_rng(1)
    inputs = ObsInputs(
        velocity_command=rng.normal(size=(64, 3)),
        joint_vel=rng.normal(size=(64, 3)),  # |values| beyond the 0.2 clip too
        last_action=rng.normal(size=(64, 2)),
    )
    out = noisy.compute(inputs)
    clean = noisy.clean_frame
    assert clean.dtype == np.float64 and clean.shape == (64, 8)
    # the noise-free builder's output is this frame, cast to float32: e.g. joint_vel = 2 · clip(v, ±0.2)
    np.testing.assert_array_equal(clean.astype(np.float32), quiet.compute(inputs))
    np.testing.assert_array_equal(clean[:, 3:6], 2.0 * np.clip(inputs.joint_vel, -0.2, 0.2))
    assert not np.array_equal(out[:, :3], clean[:, :3].astype(np.float32))  # the actor obs did get its noise
    with pytest.raises(ValueError, match="keep_clean_frame"):
        _ = quiet.clean_frame


def _row(inputs: ObsInputs, k: int) -> ObsInputs:
    return ObsInputs(
        **{f.name: None if (v := getattr(inputs, f.name)) is None else v[k : k + 1] for f in dataclasses.fields(inputs)}
    )


def test_one_env_and_4096_envs_agree_row_by_row(
    bm_policy: PolicySpec, inputs_factory: Callable[..., ObsInputs]
) -> None:
    # The BeyondMimic actor (arithmetic only) must agree bit for bit; deploy runs N = 1, training N = 4096.
    n, j = 4096, bm_policy.robot.num_joints
    steps = [inputs_factory(n, j, j, seed=s) for s in range(3)]
    big = ObsBuilder.from_policy(bm_policy, n)
    for inputs in steps:
        out_big = big.compute(inputs)
    assert out_big.shape == (n, 160)
    assert out_big.dtype == np.float32
    for k in (0, 1, 2047, 4095):
        small = ObsBuilder.from_policy(bm_policy, 1)
        for inputs in steps:
            out_small = small.compute(_row(inputs, k))
        np.testing.assert_array_equal(out_small[0], out_big[k])


def test_one_env_and_many_envs_agree_with_history_phase_and_gravity(inputs_factory: Callable[..., ObsInputs]) -> None:
    ctx = TermContext(num_joints=29, num_actions=29, default_pos=np.linspace(-0.3, 0.3, 29))
    obs = ObsSpec(
        tuple(
            term_spec(name, num_joints=29, num_actions=29, history_length=4, scale=0.5, clip=3.0)
            for name in ("projected_gravity", "phase", "joint_pos_rel", "velocity_command")
        ),
        history_layout="frame_major",
    )
    steps = [inputs_factory(512, 29, 29, seed=10 + s) for s in range(5)]
    big = ObsBuilder(obs, ctx, 512)
    for inputs in steps:
        out_big = big.compute(inputs)
    for k in (0, 511):
        small = ObsBuilder(obs, ctx, 1)
        for inputs in steps:
            out_small = small.compute(_row(inputs, k))
        # sin/cos may take a different SIMD path for 1 and 512 elements: allow one float32 ulp.
        np.testing.assert_allclose(out_small[0], out_big[k], rtol=0, atol=1e-6)


def test_float32_inputs_are_accepted(bm_policy: PolicySpec, inputs_factory: Callable[..., ObsInputs]) -> None:
    inputs = inputs_factory(4, 29, 29, seed=1)
    as32 = ObsInputs(**{f.name: getattr(inputs, f.name).astype(np.float32) for f in dataclasses.fields(inputs)})
    out32 = ObsBuilder.from_policy(bm_policy, 4).compute(as32)
    out64 = ObsBuilder.from_policy(bm_policy, 4).compute(inputs)
    np.testing.assert_allclose(out32, out64, atol=1e-5)


def test_steady_state_compute_does_not_allocate_batch_sized_arrays(inputs_factory: Callable[..., ObsInputs]) -> None:
    # With 16384 envs a single (N, 3) float64 temporary is 393 KB and an (N, 29) one 3.8 MB. numpy's ufunc
    # machinery may still take its fixed 8192-element (64 KiB) buffers when broadcasting, whatever N is.
    n, j = 16384, 29
    ctx = TermContext(num_joints=j, num_actions=j, default_pos=np.full(j, 0.1))
    obs = ObsSpec(
        tuple(
            term_spec(name, num_joints=j, num_actions=j, history_length=3, clip=5.0, scale=0.5, noise=0.1)
            for name in ("joint_pos_rel", "joint_vel", "last_action", "base_ang_vel", "velocity_command")
        )
    )
    builder = ObsBuilder(obs, ctx, n, rng=np.random.default_rng(0))
    inputs = inputs_factory(n, j, j)
    first = builder.compute(inputs)
    builder.compute(inputs)
    tracemalloc.start()
    try:
        for _ in range(5):
            out = builder.compute(inputs)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert out is first  # the same preallocated buffer every step
    assert peak < 256 * 1024, f"steady-state compute allocated {peak} bytes"


def test_builder_refuses_unknown_terms_wrong_sizes_and_bad_inputs(bm_policy: PolicySpec) -> None:
    with pytest.raises(ContractMismatch, match="unknown observation term 'base_height'") as info:
        ObsBuilder(ObsSpec((ObsTermSpec("joint_vel", 1), ObsTermSpec("base_height", 1))), TOY, 1)
    assert info.value.field == "obs.terms[1].name"
    with pytest.raises(ContractMismatch, match=r"term 'last_action' has size 3 in the policy, but 2") as info:
        ObsBuilder(ObsSpec((ObsTermSpec("last_action", 3),)), TOY, 1)
    assert info.value.field == "obs.terms[0].size"
    with pytest.raises(ValueError, match="num_envs must be >= 1"):
        ObsBuilder.from_policy(bm_policy, 0)
    builder = ObsBuilder.from_policy(bm_policy, 2)
    assert "base_lin_vel" in builder.required_inputs()
    assert "phase" not in builder.required_inputs()
    with pytest.raises(ValueError, match=r"needs ObsInputs\.motion_joint_pos, which is None"):
        builder.compute(ObsInputs())
    with pytest.raises(ValueError, match=r"ObsInputs.last_action has shape \(1, 2\), expected \(2, 2\) \(N, A\)"):
        _toy("term_major", num_envs=2).compute(_toy_inputs(1))
