"""The AMP and ADD reward hooks: per-step rewards (hand-computed), what they store, discriminator training on fixed
data vs policy distributions, and the checkpoint round trip of the discriminator."""

from __future__ import annotations

import dataclasses
import io
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from g1stack.train.adversarial.add import ADDReward
from g1stack.train.adversarial.amp import AMPReward
from g1stack.train.adversarial.config import ADDConfig, AMPConfig, DiscriminatorConfig
from g1stack.train.adversarial.dataset import ArrayTransitions
from g1stack.train.adversarial.discriminator import add_reward, amp_style_reward
from g1stack.train.adversarial.protocol import AdversarialReward, EnvObserver

"""A small discriminator; 8 steps per 256 new samples (epochs 8), so a few updates train it."""
SMALL = DiscriminatorConfig(hidden=(32, 32), learning_rate=1e-3, weight_decay=0.0, batch_size=256, epochs=8.0)


class _FeatureEnv:
    """An 'env' whose AMP features / ADD Δ are whatever the test puts in ``value`` (N rows)."""

    def __init__(self, value: np.ndarray) -> None:
        self.value = value
        self.num_envs = value.shape[0]


def _result(terminated: list[bool], truncated: list[bool] | None = None) -> SimpleNamespace:
    term = np.array(terminated)
    trunc = np.zeros_like(term) if truncated is None else np.array(truncated)
    return SimpleNamespace(terminated=term, truncated=trunc)


def _constant_output(hook: AMPReward | ADDReward, value: float) -> None:
    """Make D(x) = ``value`` for every input: zero output weights, the bias set."""
    layer = hook.discriminator.output_layer
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.fill_(value)


def _amp(data: np.ndarray, **cfg: object) -> AMPReward:
    return AMPReward(
        AMPConfig(discriminator=SMALL, **cfg),  # type: ignore[arg-type]
        lambda env: env.value.copy(),
        ArrayTransitions(data),
        seed=0,
    )


def _add(dim: int, **cfg: object) -> ADDReward:
    return ADDReward(ADDConfig(discriminator=SMALL, **cfg), lambda env: env.value.copy(), dim, seed=0)  # type: ignore[arg-type]


def test_both_hooks_implement_the_protocol() -> None:
    assert isinstance(_amp(np.zeros((4, 2))), AdversarialReward)
    assert isinstance(_add(3), AdversarialReward)


def test_amp_step_reward_is_the_weighted_style_reward_of_the_transition() -> None:
    hook = _amp(np.zeros((4, 2)), style_weight=0.5)
    _constant_output(hook, 2.0)  # D = 2: r_S = 1 − 0.25·(2 − 1)² = 0.75, weighted by w_S = 0.5 → 0.375
    env = _FeatureEnv(np.array([[0.0], [1.0], [2.0]]))
    hook.reset(env)
    env.value = np.array([[0.5], [1.5], [2.5]])
    hook.observe(env)  # s' captured before the env's reset
    env.value = np.array([[9.0], [9.0], [9.0]])  # after the step (finished envs reset): not the s' of this step
    r = hook.reward(env, _result([False, True, False]))
    assert r.dtype == np.float32
    assert r.tolist() == pytest.approx([0.375] * 3)
    # Every env's (s, s') goes to the replay buffer, the reset env's too (its s' was captured before the reset).
    stored = hook.replay.latest(3).tolist()
    assert stored == [[0.0, 0.5], [1.0, 1.5], [2.0, 2.5]]
    # The next step starts from the state after the step.
    env.value = np.array([[9.5], [9.5], [9.5]])
    hook.observe(env)
    hook.reward(env, _result([False, False, False]))
    assert hook.replay.latest(1).tolist() == [[9.0, 9.5]]


def test_amp_without_the_pre_reset_capture_drops_the_reset_crossing_transitions() -> None:
    hook = _amp(np.zeros((4, 2)))
    env = _FeatureEnv(np.array([[0.0], [1.0], [2.0]]))
    hook.reset(env)
    env.value = np.array([[0.5], [7.0], [2.5]])  # env 1 finished and was reset: its "next" state is a new episode's
    with torch.no_grad():  # a D that varies with the input, so the neutral value is visible
        hook.discriminator.output_layer.weight.mul_(100.0)
    r = hook.reward(env, _result([False, False, False], [False, True, False]))
    assert len(hook.replay) == 2
    assert hook.replay.latest(2).tolist() == [[0.0, 0.5], [2.0, 2.5]]
    assert r[1] == pytest.approx(0.5 * (r[0] + r[2]))  # the mean of the others (both weighted by w_S)


def test_add_step_reward_is_minus_log_one_minus_d() -> None:
    hook = _add(2, reward_scale=2.0)
    _constant_output(hook, math.log(3.0))  # D = 0.75: −log(0.25) = log 4, times the scale 2 → 2.772589
    env = _FeatureEnv(np.array([[0.1, -0.2], [0.0, 0.0]]))
    hook.reset(env)
    hook.observe(env)
    env.value = np.zeros((2, 2))
    r = hook.reward(env, _result([True, False]))
    assert r.tolist() == pytest.approx([2.0 * math.log(4.0)] * 2)
    np.testing.assert_allclose(torch.cat(hook._rollout).numpy(), [[0.1, -0.2], [0.0, 0.0]], rtol=1e-6)  # captured


def test_env_observer_captures_then_returns_the_weighted_task_reward() -> None:
    seen: list[np.ndarray] = []

    class Hook:
        def observe(self, env: object) -> None:
            seen.append(env.value.copy())  # type: ignore[attr-defined]

    env = _FeatureEnv(np.array([[1.0], [2.0]]))
    observer = EnvObserver(Hook(), lambda e: np.array([1.0, 0.5]), task_weight=0.5)  # type: ignore[arg-type]
    assert observer(env).tolist() == [0.5, 0.25]
    assert EnvObserver(Hook()).__call__(env).tolist() == [0.0, 0.0]  # type: ignore[arg-type]
    assert len(seen) == 2


def _fill_amp(hook: AMPReward, policy: np.ndarray, steps: int = 4) -> None:
    """Rollout steps whose transitions are rows of ``policy`` (N, 2)."""
    env = _FeatureEnv(policy[:, :1])
    hook.reset(env)
    for _ in range(steps):
        env.value = policy[:, 1:]
        hook.observe(env)
        hook.reward(env, _result([False] * policy.shape[0]))
        env.value = policy[:, :1]
        hook._prev = env.value.copy()


def test_amp_discriminator_separates_data_from_policy() -> None:
    rng = np.random.default_rng(0)
    data = rng.normal(1.0, 0.1, (512, 2))  # data transitions around (+1, +1), policy ones around (−1, −1)
    hook = _amp(data, grad_penalty_weight=10.0)
    policy = rng.normal(-1.0, 0.1, (256, 2))
    stats = {}
    for _ in range(30):
        _fill_amp(hook, policy, steps=1)
        stats = hook.update()
    assert stats["d_data"] > 0.5 and stats["d_policy"] < -0.5  # towards the targets +1 / −1
    assert stats["accuracy"] == pytest.approx(1.0)
    assert stats["grad_penalty"] > 0.0
    with torch.no_grad():
        r_data = amp_style_reward(hook.discriminator(torch.tensor(data, dtype=torch.float32))).mean().item()
        r_policy = amp_style_reward(hook.discriminator(torch.tensor(policy, dtype=torch.float32))).mean().item()
    assert r_data > 0.8 > 0.3 > r_policy


def test_add_discriminator_learns_that_only_zero_error_is_perfect() -> None:
    rng = np.random.default_rng(0)
    # 64 error features (the G1's Δ has 119), all well away from 0. The gradient penalty (λ 2) bounds D's slope, so
    # how far D(0) and D(Δ) can part grows with the distance between 0 and the policy's normalised Δ (≈ √64 here).
    cfg = ADDConfig(discriminator=dataclasses.replace(SMALL, learning_rate=3e-3))
    hook = ADDReward(cfg, lambda env: env.value.copy(), 64, seed=0)
    env = _FeatureEnv(rng.normal(0.0, 1.0, (256, 64)) + 2.0)
    stats = {}
    for _ in range(30):
        hook.reset(env)
        hook.observe(env)
        hook.reward(env, _result([False] * 256))
        stats = hook.update()
    # The normaliser holds the mean |Δ| of what it saw (≈ 2 per feature for N(2, 1)).
    np.testing.assert_allclose(hook.normalizer.mean_abs.numpy(), 2.0, atol=0.2)
    assert stats["d_data"] > 0.6 and stats["d_policy"] < 0.3  # D(0) → 1, D(Δ) → 0
    assert stats["accuracy"] == pytest.approx(1.0)
    with torch.no_grad():
        r_zero = add_reward(hook.discriminator(torch.zeros(1, 64))).item()
        r_policy = add_reward(hook.discriminator(torch.tensor(env.value, dtype=torch.float32))).mean().item()
    # −log(1 − D): large at perfect tracking, small far from it. r_policy lands at 0.20–0.30 depending on torch's
    # thread count and what ran before in the process (0.302 once in the full suite), so the bound has margin.
    assert r_zero > 1.0 > 0.4 > r_policy
    assert r_zero > 3.0 * r_policy
    assert len(hook.replay) == 30 * 256  # every iteration's Δ joined the replay buffer


@pytest.mark.parametrize("where", ["both", "policy"])
def test_add_gradient_penalty_modes(where: str) -> None:
    hook = _add(2, grad_penalty_on=where)
    env = _FeatureEnv(np.full((64, 2), 0.5))
    hook.reset(env)
    hook.observe(env)
    hook.reward(env, _result([False] * 64))
    assert hook.update()["grad_penalty"] > 0.0


@pytest.mark.parametrize("kind", ["amp", "add"])
def test_discriminator_checkpoint_round_trip(kind: str) -> None:
    rng = np.random.default_rng(1)
    if kind == "amp":
        make = lambda: _amp(rng.normal(1.0, 0.1, (64, 2)))  # noqa: E731
        hook = make()
        _fill_amp(hook, rng.normal(-1.0, 0.1, (32, 2)))
    else:
        make = lambda: _add(2)  # noqa: E731
        hook = make()
        env = _FeatureEnv(rng.normal(1.0, 0.5, (32, 2)))
        hook.reset(env)
        hook.observe(env)
        hook.reward(env, _result([False] * 32))
    hook.update()
    # Through torch.save / weights_only load, as the runner's checkpoint goes.
    buf = io.BytesIO()
    torch.save(hook.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    other = make()
    other.load_state_dict(state)
    x = torch.tensor(rng.normal(0.0, 1.0, (8, 2)), dtype=torch.float32)
    with torch.no_grad():
        assert torch.equal(other.discriminator(x), hook.discriminator(x))  # weights and normaliser
    assert other.updates == hook.updates > 0
    assert torch.equal(other.generator.get_state(), hook.generator.get_state())
    assert other.optimizer.state_dict()["state"].keys() == hook.optimizer.state_dict()["state"].keys()
    wrong = _add(2) if kind == "amp" else _amp(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="state of a"):
        wrong.load_state_dict(state)
