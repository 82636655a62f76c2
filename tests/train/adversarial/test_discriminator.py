"""Discriminator losses, the gradient penalty and both rewards against hand-computed numbers."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from g1stack.contract.errors import SpecError
from g1stack.train.adversarial.config import ADDConfig, AMPConfig, DiscriminatorConfig
from g1stack.train.adversarial.discriminator import (
    Discriminator,
    add_reward,
    amp_style_reward,
    gradient_penalty,
    logistic_loss,
    lsgan_loss,
)


def test_lsgan_loss_hand_computed() -> None:
    # data D = [1, 0]: ½(0)² = 0, ½(−1)² = 0.5 → mean 0.25; policy D = [−1, 1]: ½(0)² = 0, ½(2)² = 2 → mean 1.0;
    # L = ½ · (0.25 + 1.0) = 0.625.
    loss = lsgan_loss(torch.tensor([1.0, 0.0]), torch.tensor([-1.0, 1.0]))
    assert loss.item() == pytest.approx(0.625)
    # Perfect scores (data at +1, policy at −1) cost nothing.
    assert lsgan_loss(torch.ones(3), -torch.ones(5)).item() == 0.0


def test_logistic_loss_hand_computed() -> None:
    # l₊ = 0: −log σ(0) = log 2. l₋ = [0, log 3]: −log(1 − σ(0)) = log 2, −log(1 − 3/4) = log 4 → mean 1.5·log 2.
    # L = ½ · (log 2 + 1.5 log 2) = 1.25 log 2 = 0.866434.
    loss = logistic_loss(torch.tensor([0.0]), torch.tensor([0.0, math.log(3.0)]))
    assert loss.item() == pytest.approx(1.25 * math.log(2.0), rel=1e-6)


def test_gradient_penalty_of_a_linear_discriminator_is_the_squared_weight_norm() -> None:
    # D(z) = w·z + b has ∇D = w everywhere: E‖∇D‖² = ‖w‖² = 3² + 4² = 25 at any batch.
    linear = nn.Linear(2, 1)
    with torch.no_grad():
        linear.weight.copy_(torch.tensor([[3.0, 4.0]]))
        linear.bias.fill_(-1.0)
    z = torch.tensor([[0.0, 0.0], [1.0, -2.0], [10.0, 5.0]])
    gp, scores = gradient_penalty(lambda x: linear(x).squeeze(-1), z)
    assert gp.item() == pytest.approx(25.0)
    assert scores.detach().tolist() == pytest.approx([-1.0, 3.0 - 8.0 - 1.0, 30.0 + 20.0 - 1.0])
    # The penalty is differentiable in the weights (create_graph): ∂‖w‖²/∂w = 2w = (6, 8).
    gp.backward()
    assert linear.weight.grad is not None
    assert linear.weight.grad[0].tolist() == pytest.approx([6.0, 8.0])


def test_amp_style_reward_hand_computed() -> None:
    # max(0, 1 − 0.25 (D − 1)²): D = 1 → 1; 0 → 0.75; −1 → 0; 3 → 0; 2.5 → 1 − 0.25·2.25 = 0.4375; −2 → 0.
    d = torch.tensor([1.0, 0.0, -1.0, 3.0, 2.5, -2.0])
    assert amp_style_reward(d).tolist() == pytest.approx([1.0, 0.75, 0.0, 0.0, 0.4375, 0.0])


def test_add_reward_hand_computed_and_clipped_like_mimickit() -> None:
    # −log(1 − σ(l)): l = 0 → log 2 = 0.693147; l = log 3 (D = 0.75) → −log 0.25 = 1.386294;
    # l = 20: 1 − D ≈ 2e-9 < 1e-4 → −log 1e-4 = 9.210340 (MimicKit's clip); l = −20 → ≈ 2e-9.
    r = add_reward(torch.tensor([0.0, math.log(3.0), 20.0, -20.0]))
    assert r.tolist() == pytest.approx([math.log(2.0), math.log(4.0), -math.log(1e-4), 2.06e-9], rel=1e-3)


def test_discriminator_normalises_before_scoring_and_regularises_only_output_weights() -> None:
    cfg = DiscriminatorConfig(hidden=(4,), batch_size=8)

    class Halve(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return 0.5 * x

    disc = Discriminator(3, cfg, Halve())
    x = torch.tensor([[2.0, -4.0, 6.0]])
    assert disc(x).item() == pytest.approx(disc.score(0.5 * x).item())
    with torch.no_grad():
        disc.output_layer.weight.copy_(torch.tensor([[1.0, -2.0, 0.0, 2.0]]))
        disc.output_layer.bias.fill_(100.0)
    assert disc.logit_weight_penalty().item() == pytest.approx(9.0)  # 1 + 4 + 0 + 4; the bias is not penalised


def test_configs_validate_with_the_field_named() -> None:
    with pytest.raises(SpecError, match="hidden"):
        DiscriminatorConfig(hidden=(0,))
    with pytest.raises(SpecError, match="task"):
        AMPConfig(task="backflip")
    with pytest.raises(SpecError, match="grad_penalty_on"):
        ADDConfig(grad_penalty_on="data")
    with pytest.raises(SpecError, match="grad_penalty_weight"):
        AMPConfig(grad_penalty_weight=-1.0)
    # The notes' numbers are the defaults.
    amp = AMPConfig()
    assert (amp.style_weight, amp.task_weight, amp.grad_penalty_weight) == (0.5, 0.5, 10.0)
    assert amp.discriminator.hidden == (1024, 512) and amp.discriminator.activation == "relu"
