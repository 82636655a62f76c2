"""Rollout storage: preallocated (T, N, ...) tensors filled step by step, then GAE, then shuffled minibatches.

Observations are stored RAW (un-normalised): the PPO update re-normalises them with the statistics of the moment,
and the stored log-probabilities are those of the behaviour policy that actually acted (normaliser included), so the
importance ratio stays correct while the statistics move.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch

from g1stack.train.ppo.gae import compute_gae


@dataclass
class Minibatch:
    """One shuffled minibatch of flattened (T·N) samples. ``B`` = minibatch size, ``A`` = num_actions."""

    obs: torch.Tensor
    """Raw actor observations. Shape: (B, obs_dim)."""
    critic_obs: torch.Tensor
    """Raw critic observations. Shape: (B, critic_obs_dim)."""
    actions: torch.Tensor
    """Actions taken. Shape: (B, A)."""
    old_log_probs: torch.Tensor
    """Log-probabilities of ``actions`` under the behaviour policy. Shape: (B,)."""
    old_means: torch.Tensor
    """Behaviour policy means (for the KL estimate). Shape: (B, A)."""
    old_values: torch.Tensor
    """Values predicted during collection (for value clipping). Shape: (B,)."""
    advantages: torch.Tensor
    """GAE advantages, normalised over the whole rollout when requested. Shape: (B,)."""
    returns: torch.Tensor
    """TD(lambda) targets of the critic. Shape: (B,)."""
    teacher_actions: torch.Tensor | None = None
    """Distillation: the teachers' actions (means) for ``obs``. Shape: (B, A). None without teachers."""
    student_mask: torch.Tensor | None = None
    """Distillation: True where the student's action was the one stepped. Shape: (B,) bool. None without teachers."""


class RolloutStorage:
    """Holds one rollout of ``num_steps`` × ``num_envs`` transitions, preallocated on ``device``."""

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        obs_dim: int,
        critic_obs_dim: int,
        num_actions: int,
        device: torch.device | str = "cpu",
        *,
        distill: bool = False,
    ) -> None:
        """``distill``: also hold the teachers' actions and which action was stepped (``teacher_actions``,
        ``student_mask``), for teacher → student distillation."""
        if num_steps <= 0 or num_envs <= 0:
            raise ValueError(f"RolloutStorage needs num_steps > 0 and num_envs > 0, got {num_steps}, {num_envs}")
        self.num_steps = num_steps
        self.num_envs = num_envs
        self.device = torch.device(device)
        t, n = num_steps, num_envs

        def zeros(*shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(shape, dtype=dtype, device=self.device)

        self.obs = zeros(t, n, obs_dim)
        """Raw actor observations s_t. Shape: (T, N, obs_dim)."""
        self.critic_obs = zeros(t, n, critic_obs_dim)
        """Raw critic observations. Shape: (T, N, critic_obs_dim)."""
        self.actions = zeros(t, n, num_actions)
        """Actions a_t. Shape: (T, N, A)."""
        self.means = zeros(t, n, num_actions)
        """Behaviour policy means. Shape: (T, N, A)."""
        self.log_probs = zeros(t, n)
        """log pi_old(a_t | s_t). Shape: (T, N)."""
        self.values = zeros(t, n)
        """V(s_t) at collection. Shape: (T, N)."""
        self.rewards = zeros(t, n)
        """r_t. Shape: (T, N)."""
        self.dones = zeros(t, n, dtype=torch.bool)
        """Episode ended at step t (terminated | truncated). Shape: (T, N)."""
        self.bootstrap = zeros(t, n)
        """V(final state) where the step was a time-out (truncated, not terminated), else 0. Shape: (T, N)."""
        self.advantages = zeros(t, n)
        """GAE advantages (after compute_returns). Shape: (T, N)."""
        self.returns = zeros(t, n)
        """TD(lambda) returns (after compute_returns). Shape: (T, N)."""
        self.teacher_actions = zeros(t, n, num_actions) if distill else None
        """Distillation: the teachers' actions a_T. Shape: (T, N, A)."""
        self.student_mask = zeros(t, n, dtype=torch.bool) if distill else None
        """Distillation: the student's action was stepped (else the teachers'). Shape: (T, N)."""
        self.step = 0
        """Number of steps stored so far in this rollout."""

    def add(
        self,
        obs: torch.Tensor,
        critic_obs: torch.Tensor,
        actions: torch.Tensor,
        log_probs: torch.Tensor,
        means: torch.Tensor,
        values: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
        bootstrap: torch.Tensor,
        *,
        teacher_actions: torch.Tensor | None = None,
        student_mask: torch.Tensor | None = None,
    ) -> None:
        """Store one step for all envs (copied into the preallocated buffers). Shapes as the attributes, minus T.

        ``teacher_actions`` and ``student_mask`` are given exactly when the storage was built with ``distill``."""
        if self.step >= self.num_steps:
            raise RuntimeError(f"RolloutStorage is full ({self.num_steps} steps); call clear() before adding more")
        t = self.step
        self.obs[t].copy_(obs)
        self.critic_obs[t].copy_(critic_obs)
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs)
        self.means[t].copy_(means)
        self.values[t].copy_(values)
        self.rewards[t].copy_(rewards)
        self.dones[t].copy_(dones)
        self.bootstrap[t].copy_(bootstrap)
        if (teacher_actions is None) != (self.teacher_actions is None) or (student_mask is None) != (
            self.student_mask is None
        ):
            raise ValueError("teacher_actions and student_mask are given exactly when the storage holds them (distill)")
        if self.teacher_actions is not None and self.student_mask is not None:
            self.teacher_actions[t].copy_(teacher_actions)
            self.student_mask[t].copy_(student_mask)
        self.step += 1

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float, normalize_advantage: bool) -> None:
        """Fill ``advantages`` and ``returns`` from the full rollout. ``last_values``: V(s_T). Shape: (N,).

        Returns use the raw advantages; ``normalize_advantage`` then standardises the advantages over all T·N
        samples (mean 0, std 1, +1e-8 against a constant batch).
        """
        if self.step != self.num_steps:
            raise RuntimeError(f"RolloutStorage holds {self.step} of {self.num_steps} steps; fill it before GAE")
        adv, ret = compute_gae(self.rewards, self.values, self.dones, self.bootstrap, last_values, gamma, lam)
        self.returns.copy_(ret)
        if normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        self.advantages.copy_(adv)

    def minibatches(
        self, num_mini_batches: int, num_epochs: int, generator: torch.Generator | None = None
    ) -> Iterator[Minibatch]:
        """Yield ``num_epochs`` passes over all T·N samples, each reshuffled and cut into ``num_mini_batches``
        near-equal minibatches (every sample exactly once per epoch; sizes differ by at most one).

        ``generator``: a CPU torch.Generator for the permutation (None: the global RNG).
        """
        batch_size = self.num_steps * self.num_envs
        if not 1 <= num_mini_batches <= batch_size:
            raise ValueError(f"num_mini_batches must be in 1..{batch_size} (the rollout size), got {num_mini_batches}")
        flat = {
            "obs": self.obs.flatten(0, 1),
            "critic_obs": self.critic_obs.flatten(0, 1),
            "actions": self.actions.flatten(0, 1),
            "old_log_probs": self.log_probs.flatten(),
            "old_means": self.means.flatten(0, 1),
            "old_values": self.values.flatten(),
            "advantages": self.advantages.flatten(),
            "returns": self.returns.flatten(),
        }
        if self.teacher_actions is not None and self.student_mask is not None:
            flat["teacher_actions"] = self.teacher_actions.flatten(0, 1)
            flat["student_mask"] = self.student_mask.flatten()
        for _ in range(num_epochs):
            perm = torch.randperm(batch_size, generator=generator).to(self.device)
            for idx in perm.tensor_split(num_mini_batches):
                yield Minibatch(**{name: value[idx] for name, value in flat.items()})
