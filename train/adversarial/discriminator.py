"""The discriminator network, its losses and the rewards read from it, as small pure functions on tensors.

AMP (the notes; xbpeng/DeepMimic ``learning/amp_agent.py``, algorithms.md §0) is a least-squares GAN whose D is the
raw network output ("score"), trained towards +1 on data and −1 on policy samples::

    L_AMP = ½ · [ E_data ½(D − 1)² + E_π ½(D + 1)² ]  +  w_gp · ½ · E_data ‖∇_z D(z)‖²  +  logit_reg · Σ w_out²
    r_S   = max(0, 1 − 0.25 · (D − 1)²)

This is xbpeng's code term for term (its per-sample 0.5·(D∓1)², the ½ averaging the two halves, the gradient
penalty ``0.5 · mean‖∇‖²`` on expert samples only). Against the notes' written objective E(D−1)² + E(D+1)² +
(w_gp/2)·E‖∇‖² the gradient-penalty term is identical and the least-squares terms are ¼ as large.

ADD (the notes; MimicKit ``learning/add_agent.py``) is a logistic discriminator, D = σ(logit), with the zero
vector as its only positive sample::

    L_ADD = ½ · [ −log D(0) − E_π log(1 − D(Δ)) ]  +  λ_GP · GP  +  logit_reg · Σ w_out²
    r     = −log(max(1 − D(Δ), 1e-4))  =  min(softplus(logit), −log 1e-4)

Gradients for the penalties are taken with respect to the NORMALISED input z (the network's input), of the score
(AMP) or the logit (ADD), as both reference implementations do.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from g1stack.train.adversarial.config import DiscriminatorConfig
from g1stack.train.ppo.networks import mlp

ADD_REWARD_MIN_PROB = 1e-4
"""MimicKit's floor on 1 − D in the ADD reward: r ≤ −log(1e-4) ≈ 9.21."""


class Discriminator(nn.Module):
    """MLP score D(z) on normalised inputs z = normalizer(x).

    Args:
        input_dim: length of one raw input x.
        cfg: layer widths and activation.
        normalizer: a module mapping raw to normalised inputs (its buffers are saved with the discriminator);
            None = identity.
    """

    def __init__(self, input_dim: int, cfg: DiscriminatorConfig, normalizer: nn.Module | None = None) -> None:
        super().__init__()
        if isinstance(input_dim, bool) or not isinstance(input_dim, int) or input_dim < 1:
            raise ValueError(f"Discriminator input_dim must be a positive integer, got {input_dim!r}")
        self.input_dim = input_dim
        self.normalizer = normalizer if normalizer is not None else nn.Identity()
        self.net = mlp(input_dim, cfg.hidden, 1, cfg.activation, out_gain=1.0)

    @property
    def output_layer(self) -> nn.Linear:
        layer = self.net[-1]
        assert isinstance(layer, nn.Linear)
        return layer

    def score(self, z: torch.Tensor) -> torch.Tensor:
        """D on NORMALISED inputs (AMP: the least-squares score; ADD: the logit). Shape: (B, input_dim) → (B,)."""
        return self.net(z).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """D on RAW inputs. Shape: (B, input_dim) → (B,)."""
        return self.score(self.normalizer(x))

    def logit_weight_penalty(self) -> torch.Tensor:
        """Σ w² over the output layer's weights (bias excluded): the logit regulariser. Scalar."""
        return self.output_layer.weight.square().sum()


def build_optimizer(discriminator: Discriminator, cfg: DiscriminatorConfig) -> torch.optim.Optimizer:
    """Adam over the discriminator's parameters (the normaliser has buffers only)."""
    return torch.optim.Adam(discriminator.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)


# ---------------------------------------------------------------------------------------------------------------------
# Losses
# ---------------------------------------------------------------------------------------------------------------------


def lsgan_loss(d_data: torch.Tensor, d_policy: torch.Tensor) -> torch.Tensor:
    """AMP's least-squares loss ½ · [mean ½(D_data − 1)² + mean ½(D_π + 1)²]. Shapes: (B,), (B',) → scalar."""
    return 0.5 * (0.5 * (d_data - 1.0).square().mean() + 0.5 * (d_policy + 1.0).square().mean())


def logistic_loss(logit_positive: torch.Tensor, logit_negative: torch.Tensor) -> torch.Tensor:
    """ADD's cross-entropy ½ · [mean −log σ(l₊) + mean −log(1 − σ(l₋))], computed as softplus. Scalar."""
    return 0.5 * (F.softplus(-logit_positive).mean() + F.softplus(logit_negative).mean())


def gradient_penalty(
    score: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """E ‖∂score/∂z‖² over the batch, differentiable (create_graph), and the scores themselves.

    For a linear score w·z + b the gradient is w at every z, so the penalty is ‖w‖². Shapes: (B, D) → scalar, (B,).
    """
    z = z.detach().requires_grad_(True)
    out = score(z)
    (grad,) = torch.autograd.grad(out.sum(), z, create_graph=True)
    return grad.square().sum(dim=-1).mean(), out


# ---------------------------------------------------------------------------------------------------------------------
# Rewards
# ---------------------------------------------------------------------------------------------------------------------


def amp_style_reward(d: torch.Tensor) -> torch.Tensor:
    """r_S = max(0, 1 − 0.25 · (D − 1)²): 1 at D = 1 (data-like), 0 at D ≤ −1 or D ≥ 3. Shape: any → same."""
    return (1.0 - 0.25 * (d - 1.0).square()).clamp_min(0.0)


def add_reward(logit: torch.Tensor) -> torch.Tensor:
    """r = −log(max(1 − σ(logit), 1e-4)) = min(softplus(logit), −log 1e-4): log 2 at D = ½. Shape: any → same."""
    return F.softplus(logit).clamp_max(-math.log(ADD_REWARD_MIN_PROB))
