"""ActorCritic: layer layout the exporter relies on, Gaussian maths, initial actions, the folded inference policy."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from g1stack.contract.errors import SpecError
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.ppo.normalizer import EmpiricalNormalizer

SMALL = PolicyConfig(actor_hidden=(32, 16), critic_hidden=(24,))


def test_default_config_and_layer_layout() -> None:
    cfg = PolicyConfig()
    assert (cfg.actor_hidden, cfg.critic_hidden, cfg.activation, cfg.noise_std) == (
        (1024, 512),
        (1024, 512),
        "elu",
        0.3,
    )
    assert not cfg.learn_std and cfg.normalize_obs
    net = ActorCritic(5, 7, 3, SMALL)
    # plain Sequential of Linear and activation only: 5 -> 32 -> ELU -> 16 -> ELU -> 3
    assert [type(m) for m in net.actor] == [nn.Linear, nn.ELU, nn.Linear, nn.ELU, nn.Linear]
    assert [(m.in_features, m.out_features) for m in net.actor if isinstance(m, nn.Linear)] == [
        (5, 32),
        (32, 16),
        (16, 3),
    ]
    assert [(m.in_features, m.out_features) for m in net.critic if isinstance(m, nn.Linear)] == [(7, 24), (24, 1)]
    assert isinstance(net.actor_normalizer, EmpiricalNormalizer) and isinstance(
        net.critic_normalizer, EmpiricalNormalizer
    )
    # fixed covariance: log_std is a saved buffer, not a parameter
    assert "log_std" in dict(net.named_buffers()) and "log_std" not in dict(net.named_parameters())
    learned = ActorCritic(5, 7, 3, PolicyConfig(actor_hidden=(8,), critic_hidden=(8,), learn_std=True))
    assert "log_std" in dict(learned.named_parameters())
    relu = ActorCritic(2, 2, 1, PolicyConfig(actor_hidden=(4,), critic_hidden=(4,), activation="relu"))
    assert isinstance(relu.actor[1], nn.ReLU)


def test_shapes_and_initial_actions_near_zero() -> None:
    torch.manual_seed(0)
    net = ActorCritic(5, 7, 3, SMALL)
    obs, critic_obs = torch.randn(64, 5), torch.randn(64, 7)
    actions, log_prob, mean = net.act(obs)
    assert actions.shape == (64, 3) and log_prob.shape == (64,) and mean.shape == (64, 3)
    lp, ent, value, mean2 = net.evaluate(obs, critic_obs, actions)
    assert lp.shape == ent.shape == value.shape == (64,) and mean2.shape == (64, 3)
    torch.testing.assert_close(lp, log_prob)
    assert net.value(critic_obs).shape == (64,)
    # output layer gain 0.01: initial means are tiny next to the noise std 0.3
    assert mean.abs().max().item() < 0.05


def test_log_prob_and_entropy_hand_value_and_against_torch_distributions() -> None:
    net = ActorCritic(2, 2, 2, SMALL)
    mean = torch.tensor([[0.0, 1.0]])
    actions = mean + 0.3  # z = 1 in both dims
    # per dim: -1/2 - log 0.3 - log(2 pi)/2 = -0.5 + 1.2039728 - 0.9189385 = -0.2149657; two dims
    assert net.log_prob(actions, mean).item() == pytest.approx(2 * -0.2149657, abs=1e-6)
    # entropy per dim 1/2 + log(2 pi)/2 + log 0.3 = 0.2149657
    assert net.entropy(1).item() == pytest.approx(2 * 0.2149657, abs=1e-6)
    g = torch.Generator().manual_seed(3)
    m, a = torch.randn(10, 2, generator=g), torch.randn(10, 2, generator=g)
    normal = torch.distributions.Normal(m, torch.full((2,), 0.3))
    torch.testing.assert_close(net.log_prob(a, m), normal.log_prob(a).sum(-1))


def test_sampling_noise_has_the_configured_std() -> None:
    torch.manual_seed(0)
    net = ActorCritic(1, 1, 2, PolicyConfig(actor_hidden=(8,), critic_hidden=(8,), noise_std=0.5))
    obs = torch.zeros(20_000, 1)
    actions, _, mean = net.act(obs)
    noise = actions - mean
    # 20k samples: the std estimate is within ~1.5 % (3 standard errors 3/sqrt(2·20000) ≈ 1.5 %)
    assert noise.std(dim=0).tolist() == pytest.approx([0.5, 0.5], rel=0.02)
    assert noise.mean(dim=0).abs().max().item() < 0.02


def test_inference_policy_folds_the_normalizer_and_is_a_detached_copy() -> None:
    torch.manual_seed(0)
    net = ActorCritic(4, 4, 3, SMALL)
    data = torch.randn(500, 4) * torch.tensor([0.1, 1.0, 5.0, 20.0]) + torch.tensor([3.0, -1.0, 0.0, 50.0])
    net.update_normalizers(data, data)
    with torch.no_grad():  # a non-trivial last layer, so the comparison is not of near-zero outputs
        net.actor[-1].weight.mul_(100.0)
    policy = net.inference_policy()
    assert all(isinstance(m, (nn.Linear, nn.ELU)) for m in policy) and not policy.training
    assert not any(p.requires_grad for p in policy.parameters())
    raw = torch.randn(64, 4) * 10.0 + 20.0
    expected = net.actor(net.actor_normalizer(raw)).detach()
    assert expected.abs().max().item() > 0.1
    torch.testing.assert_close(policy(raw), expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(net.act_inference(raw), expected)
    with torch.no_grad():
        net.actor[0].weight.zero_()  # the copy does not share weights with the training net
    assert policy(raw).abs().max().item() > 0.1
    # without normalisation the inference policy is the actor itself (a copy)
    plain = ActorCritic(4, 4, 3, PolicyConfig(actor_hidden=(8,), critic_hidden=(8,), normalize_obs=False))
    assert isinstance(plain.actor_normalizer, nn.Identity)
    torch.testing.assert_close(plain.inference_policy()(raw), plain.actor(raw).detach())


def test_normalizers_update_only_through_update_normalizers() -> None:
    net = ActorCritic(2, 3, 1, SMALL)
    obs, critic_obs = torch.randn(16, 2), torch.randn(16, 3)
    net.act(obs)
    net.evaluate(obs, critic_obs, torch.zeros(16, 1))
    assert net.actor_normalizer.count.item() == 0 and net.critic_normalizer.count.item() == 0
    net.update_normalizers(obs, critic_obs)
    assert net.actor_normalizer.count.item() == 16 and net.critic_normalizer.count.item() == 16
    net.eval()
    net.update_normalizers(obs, critic_obs)
    assert net.actor_normalizer.count.item() == 16


def test_config_validation() -> None:
    assert PolicyConfig(actor_hidden=[64, 64]).actor_hidden == (64, 64)  # type: ignore[arg-type]
    for kwargs, field in [
        ({"activation": "gelu"}, "activation"),
        ({"noise_std": 0.0}, "noise_std"),
        ({"noise_std": math.inf}, "noise_std"),
        ({"actor_hidden": (64, 0)}, "actor_hidden"),
        ({"critic_hidden": 64}, "critic_hidden"),
        ({"learn_std": 1}, "learn_std"),
    ]:
        with pytest.raises(SpecError) as err:
            PolicyConfig(**kwargs)  # type: ignore[arg-type]
        assert err.value.field == field
    with pytest.raises(ValueError, match="obs_dim"):
        ActorCritic(0, 2, 1, SMALL)
