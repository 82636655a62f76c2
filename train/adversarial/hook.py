"""What AMP's and ADD's reward hooks share: the discriminator with its optimiser, replay buffer and generator, the
reward running mean logged per iteration, and one optimiser step on a discriminator loss.

The algorithms themselves (what is scored, what the discriminator trains on) stay in :mod:`amp` and :mod:`add`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from g1stack.train.adversarial.config import DiscriminatorConfig
from g1stack.train.adversarial.discriminator import Discriminator, build_optimizer
from g1stack.train.adversarial.protocol import DiscriminatorCheckpoint
from g1stack.train.adversarial.replay import ReplayBuffer


class DiscriminatorHook(DiscriminatorCheckpoint):
    """The state of a discriminator-based reward hook and the steps AMP and ADD take alike.

    Args:
        dcfg: the discriminator settings.
        replay_size: capacity of the FIFO replay buffer, in samples.
        dim: length of one discriminator input (and of one replayed sample).
        normalizer: the input normaliser inside the discriminator (None: none).
        device: torch device of the discriminator and the buffers.
        seed: seeds the minibatch generator.
    """

    def __init__(
        self,
        dcfg: DiscriminatorConfig,
        replay_size: int,
        dim: int,
        normalizer: nn.Module | None,
        *,
        device: str | torch.device,
        seed: int,
    ) -> None:
        self.device = torch.device(device)
        self.discriminator = Discriminator(dim, dcfg, normalizer).to(self.device)
        self.optimizer = build_optimizer(self.discriminator, dcfg)
        self.replay = ReplayBuffer(replay_size, dim, self.device)
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0
        """Discriminator steps taken over the whole run."""
        self._reward_sum = 0.0
        self._reward_count = 0

    def _count_reward(self, r: np.ndarray) -> None:
        """Add one step's unweighted rewards to the iteration's mean. Shape: (N,)"""
        self._reward_sum += float(r.sum())
        self._reward_count += r.size

    def _reward_stats(self) -> dict[str, float]:
        """The iteration's mean unweighted reward, ``{"reward": mean}`` (0 without steps); restarts the mean."""
        stats = {"reward": self._reward_sum / max(self._reward_count, 1)}
        self._reward_sum, self._reward_count = 0.0, 0
        return stats

    def _step(self, loss: torch.Tensor, logit_reg: float) -> torch.Tensor:
        """One optimiser step on ``loss`` plus ``logit_reg · Σ w_out²`` (when > 0); returns the loss stepped on."""
        if logit_reg > 0.0:
            loss = loss + logit_reg * self.discriminator.logit_weight_penalty()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss
