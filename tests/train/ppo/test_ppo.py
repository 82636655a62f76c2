"""PPO loss terms, the adaptive-KL learning-rate rule and the update, against hand-worked numbers."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from g1stack.contract.errors import SpecError
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.ppo.ppo import (
    PPO,
    PPOConfig,
    adaptive_learning_rate,
    explained_variance,
    gaussian_kl,
    surrogate_loss,
    value_loss,
)
from g1stack.train.ppo.storage import RolloutStorage


def test_surrogate_clip_takes_effect_in_the_favoured_direction_only() -> None:
    ratio = torch.tensor([1.5, 1.5, 0.5, 0.5], requires_grad=True)
    adv = torch.tensor([1.0, -1.0, 1.0, -1.0])
    # per sample max(-A·r, -A·clip(r, 0.8, 1.2)):
    #   r=1.5, A=+1: max(-1.5, -1.2) = -1.2  (clipped: no credit for r beyond 1.2)
    #   r=1.5, A=-1: max( 1.5,  1.2) =  1.5  (unclipped: the full penalty stays)
    #   r=0.5, A=+1: max(-0.5, -0.8) = -0.5  (unclipped)
    #   r=0.5, A=-1: max( 0.5,  0.8) =  0.8  (clipped: no credit for r below 0.8)
    # mean = (-1.2 + 1.5 - 0.5 + 0.8) / 4 = 0.15
    loss = surrogate_loss(ratio, adv, 0.2)
    assert loss.item() == pytest.approx(0.15, abs=1e-7)
    loss.backward()
    # clipped samples carry no gradient; unclipped ones d(-A r)/dr / 4 = -A / 4
    assert ratio.grad is not None
    assert ratio.grad.tolist() == pytest.approx([0.0, 0.25, -0.25, 0.0])
    # inside the clip range it is the plain -mean(A r): r = [1.1, 0.9], A = [2, 1] -> -(2.2 + 0.9) / 2 = -1.55
    assert surrogate_loss(torch.tensor([1.1, 0.9]), torch.tensor([2.0, 1.0]), 0.2).item() == pytest.approx(-1.55)


def test_value_loss_clipped_and_unclipped() -> None:
    values = torch.tensor([1.0, 1.0, 3.0])
    old = torch.tensor([0.0, 0.0, 2.9])
    returns = torch.tensor([2.0, -1.0, 3.0])
    # clip 0.2: V_c = old + clamp(V - old, ±0.2) = [0.2, 0.2, 3.0]
    #   sample 0: max((1-2)², (0.2-2)²) = max(1, 3.24) = 3.24   (the clipped value is further from R: pessimistic)
    #   sample 1: max((1+1)², (0.2+1)²) = max(4, 1.44) = 4
    #   sample 2: change 0.1 is inside the clip, both 0
    # mean = 7.24 / 3
    assert value_loss(values, old, returns, 0.2).item() == pytest.approx(7.24 / 3, abs=1e-6)
    # unclipped: (1 + 4 + 0) / 3
    assert value_loss(values, old, returns, None).item() == pytest.approx(5.0 / 3, abs=1e-6)


def test_gaussian_kl_hand_value_and_against_torch_distributions() -> None:
    # N(0, 1) || N(1, 2²): log 2 + (1 + 1) / (2·4) - 1/2 = 0.693147 + 0.25 - 0.5 = 0.443147
    kl = gaussian_kl(torch.zeros(1, 1), torch.zeros(1), torch.ones(1, 1), torch.tensor([math.log(2.0)]))
    assert kl.item() == pytest.approx(math.log(2.0) - 0.25, abs=1e-6)
    g = torch.Generator().manual_seed(0)
    m0, m1 = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g)
    s0, s1 = torch.randn(3, generator=g) * 0.3, torch.randn(3, generator=g) * 0.3
    reference = torch.distributions.kl_divergence(
        torch.distributions.Normal(m0, s0.exp()), torch.distributions.Normal(m1, s1.exp())
    ).sum(-1)
    torch.testing.assert_close(gaussian_kl(m0, s0, m1, s1), reference)


def test_adaptive_learning_rate_steps_and_bounds() -> None:
    cfg = PPOConfig()  # desired_kl 0.01, factor 1.5, bounds 1e-5..1e-2
    assert adaptive_learning_rate(1e-3, 0.03, cfg) == pytest.approx(1e-3 / 1.5)  # KL > 0.02: slow down
    assert adaptive_learning_rate(1e-3, 0.004, cfg) == pytest.approx(1.5e-3)  # KL < 0.005: speed up
    assert adaptive_learning_rate(1e-3, 0.01, cfg) == 1e-3  # in the band: unchanged
    assert adaptive_learning_rate(1e-3, 0.02, cfg) == 1e-3  # the band edges are inclusive
    assert adaptive_learning_rate(1e-3, 0.0, cfg) == 1e-3  # KL exactly 0 (nothing moved yet): unchanged
    assert adaptive_learning_rate(1.2e-5, 1.0, cfg) == 1e-5  # 1.2e-5 / 1.5 = 8e-6, clamped up
    assert adaptive_learning_rate(8e-3, 1e-4, cfg) == 1e-2  # 8e-3 · 1.5 = 1.2e-2, clamped down


def test_explained_variance() -> None:
    target = torch.tensor([0.0, 1.0, 2.0, 3.0])  # var 5/3 (unbiased)
    assert explained_variance(target, target) == 1.0
    # predicting the mean everywhere: residual var = var(target) -> 0
    assert explained_variance(torch.full((4,), 1.5), target) == pytest.approx(0.0)
    assert math.isnan(explained_variance(target, torch.ones(4)))


def test_config_defaults_are_rsl_rl_and_validation() -> None:
    cfg = PPOConfig()
    assert (cfg.num_steps_per_env, cfg.num_learning_epochs, cfg.num_mini_batches) == (24, 5, 4)
    assert (cfg.clip_param, cfg.gamma, cfg.lam, cfg.learning_rate, cfg.desired_kl) == (0.2, 0.99, 0.95, 1e-3, 0.01)
    assert (cfg.min_learning_rate, cfg.max_learning_rate, cfg.max_grad_norm) == (1e-5, 1e-2, 1.0)
    assert cfg.entropy_coef == 0.0 and cfg.use_clipped_value_loss and cfg.normalize_advantage
    for change, field in [
        ({"schedule": "cosine"}, "schedule"),
        ({"gamma": 1.5}, "gamma"),
        ({"clip_param": 0.0}, "clip_param"),
        ({"num_mini_batches": 0}, "num_mini_batches"),
        ({"min_learning_rate": 1e-1}, "min_learning_rate"),
        ({"lr_factor": 1.0}, "lr_factor"),
    ]:
        with pytest.raises(SpecError) as err:
            dataclasses.replace(cfg, **change)
        assert err.value.field == field


def _bandit_storage(policy: ActorCritic, steps: int = 8, envs: int = 16) -> RolloutStorage:
    """obs 0 everywhere; action +0.5 has advantage +1, action -0.5 advantage -1 (half the samples each)."""
    storage = RolloutStorage(steps, envs, 1, 1, 1)
    obs = torch.zeros(envs, 1)
    actions = torch.where(torch.arange(envs) % 2 == 0, 0.5, -0.5)[:, None]
    with torch.no_grad():
        mean = policy.action_mean(obs)
        log_probs = policy.log_prob(actions, mean)
        values = policy.value(obs)
    for _ in range(steps):
        rewards, dones = actions[:, 0], torch.ones(envs, dtype=torch.bool)
        storage.add(obs, obs, actions, log_probs, mean, values, rewards, dones, torch.zeros(envs))
    # one-step episodes: A = r - V, so the +0.5 action is the better one
    storage.compute_returns(torch.zeros(envs), 0.99, 0.95, normalize_advantage=True)
    return storage


def test_update_moves_the_mean_towards_the_better_action_and_adapts_the_rate() -> None:
    torch.manual_seed(0)
    cfg = PolicyConfig(actor_hidden=(16,), critic_hidden=(16,), normalize_obs=False)
    policy = ActorCritic(1, 1, 1, cfg)
    ppo = PPO(policy, PPOConfig(num_mini_batches=2, num_learning_epochs=4))
    before = policy.act_inference(torch.zeros(1, 1)).item()
    log_std_before = policy.log_std.clone()
    stats = ppo.update(_bandit_storage(policy), torch.Generator().manual_seed(0))
    after = policy.act_inference(torch.zeros(1, 1)).item()
    assert after > before + 0.01
    assert set(stats) >= {"surrogate_loss", "value_loss", "entropy", "kl", "clip_fraction", "learning_rate"}
    assert 0.0 <= stats["clip_fraction"] <= 1.0 and stats["kl"] >= 0.0
    # the rate the optimiser uses is the one reported, and it moved from 1e-3 (8 adaptive steps)
    assert ppo.optimizer.param_groups[0]["lr"] == stats["learning_rate"] != 1e-3
    # fixed covariance: log_std is not optimised; entropy = 0.5 + 0.5 log(2 pi) + log 0.3 = 0.21496
    torch.testing.assert_close(policy.log_std, log_std_before)
    assert stats["entropy"] == pytest.approx(0.5 + 0.5 * math.log(2 * math.pi) + math.log(0.3), abs=1e-6)


def test_fixed_schedule_keeps_the_rate_and_a_learned_std_is_optimised() -> None:
    torch.manual_seed(0)
    cfg = PolicyConfig(actor_hidden=(16,), critic_hidden=(16,), normalize_obs=False, learn_std=True)
    policy = ActorCritic(1, 1, 1, cfg)
    ppo = PPO(policy, PPOConfig(schedule="fixed", learning_rate=3e-4, entropy_coef=0.01))
    log_std_before = policy.log_std.detach().clone()
    stats = ppo.update(_bandit_storage(policy))
    assert stats["learning_rate"] == 3e-4 and ppo.optimizer.param_groups[0]["lr"] == 3e-4
    assert not torch.equal(policy.log_std.detach(), log_std_before)
