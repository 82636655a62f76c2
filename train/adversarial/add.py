"""ADD (Zhang et al. 2025, as the notes define it): a discriminator on the tracking-error vector Δ is the reward.

Per step the hook computes Δ_t = φ(ŝ_t) ⊖ φ(s_t) for every env (:func:`~g1stack.train.adversarial.features.add_delta`),
returns r = scale · −log(max(1 − D(Δ_t), 1e-4)) and keeps Δ_t. Per iteration, after the PPO update (the
discriminator trains alongside policy and value from the first iteration, no pre-training):

1. the iteration's Δ are merged into the normaliser (running mean of |Δ| per feature, :mod:`diff_normalizer`);
2. ⌈epochs · new Δ / K⌉ steps, each on the zero vector (the only positive, D(0) → 1) against K negatives, half
   drawn from this iteration's Δ and half from the FIFO replay of older ones (all from this iteration's while the
   replay is empty), as MimicKit::

       L = ½ · [−log D(0) − E log(1 − D(Δ))] + λ_GP · GP + logit_reg · Σ w_out²
       GP = ½ · (‖∇ logit(0)‖² + E‖∇ logit(Δ)‖²)   ("both", the default)   or   E‖∇ logit(Δ)‖²   ("policy")

3. the iteration's Δ join the replay buffer.

Why "both" by default: algorithms.md §0 reads MimicKit's G1 setup as penalising the zero vector and the negatives;
the MimicKit versions in the public index and the notes' L^GP = E_{p(s|π)}‖∇D(Δ)‖² take the negatives only, which
``grad_penalty_on: policy`` reproduces. The penalty on the zero vector keeps D flat around perfect tracking, so
small errors are not punished as hard as large ones right from the start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from g1stack.train.adversarial.config import ADDConfig
from g1stack.train.adversarial.diff_normalizer import DiffNormalizer
from g1stack.train.adversarial.discriminator import add_reward, gradient_penalty, logistic_loss
from g1stack.train.adversarial.features import add_delta, add_delta_dim
from g1stack.train.adversarial.hook import DiscriminatorHook
from g1stack.train.adversarial.protocol import tracked_body_index
from g1stack.train.ppo.vec_env import StepResult

DeltaFn = Callable[[Any], np.ndarray]
"""Δ of every env now: env → (N, delta_dim)."""


class ADDReward(DiscriminatorHook):
    """The ADD reward hook (implements :class:`~g1stack.train.adversarial.protocol.AdversarialReward`).

    Args:
        cfg: the ADD settings.
        delta: Δ of the env's current (reference, robot) pairs (see :func:`tracking_env_delta`).
        delta_dim: length of Δ.
        device: torch device of the discriminator and the buffers.
        seed: seeds the minibatch generator.
    """

    name = "add"

    def __init__(
        self,
        cfg: ADDConfig,
        delta: DeltaFn,
        delta_dim: int,
        *,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        self.normalizer = DiffNormalizer(delta_dim, cfg.min_diff)
        super().__init__(cfg.discriminator, cfg.replay_size, delta_dim, self.normalizer, device=device, seed=seed)
        self.cfg = cfg
        self.delta = delta
        self.delta_dim = delta_dim
        self._captured: np.ndarray | None = None  # Δ before the env's auto-reset. Shape: (N, delta_dim)
        self._rollout: list[torch.Tensor] = []  # this iteration's Δ, one (≤ N, delta_dim) tensor per step

    # -- per step -------------------------------------------------------------------------------------------------

    def reset(self, env: Any) -> None:
        self._captured = None

    def observe(self, env: Any) -> None:
        self._captured = self.delta(env)

    @torch.no_grad()
    def reward(self, env: Any, result: StepResult) -> np.ndarray:
        """scale · −log(max(1 − D(Δ_t), 1e-4)) of the step just taken. Shape: (N,) float32."""
        delta, valid = self._captured, None
        if delta is None:  # no pre-reset capture: finished envs now compare their reset state
            delta = self.delta(env)
            valid = ~(result.terminated | result.truncated)
        x = torch.from_numpy(delta.astype(np.float32)).to(self.device)
        r = add_reward(self.discriminator(x)).cpu().numpy().astype(np.float64)
        if valid is not None:
            r[~valid] = r[valid].mean() if valid.any() else 0.0
            x = x[torch.from_numpy(valid).to(self.device)]
        self._rollout.append(x)
        self._count_reward(r)
        self._captured = None
        return (self.cfg.reward_scale * r).astype(np.float32)

    # -- per iteration --------------------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        """Normaliser update, then discriminator steps: zero vector vs the policy's Δ. Returns the step means."""
        cfg, dcfg = self.cfg, self.cfg.discriminator
        stats = self._reward_stats()
        new = torch.cat(self._rollout, dim=0) if self._rollout else torch.zeros((0, self.delta_dim))
        self._rollout = []
        if new.shape[0] == 0:
            return stats
        disc = self.discriminator
        disc.train()
        self.normalizer.update(new)
        k = dcfg.batch_size
        fresh = math.ceil(k / 2) if len(self.replay) > 0 else k
        steps = max(1, math.ceil(dcfg.epochs * new.shape[0] / k))
        zero = torch.zeros((1, self.delta_dim), device=self.device)
        both = cfg.grad_penalty_on == "both"
        sums = {"loss": 0.0, "d_data": 0.0, "d_policy": 0.0, "grad_penalty": 0.0, "accuracy": 0.0}
        for _ in range(steps):
            negatives = new[torch.randint(new.shape[0], (fresh,), generator=self.generator).to(new.device)]
            if fresh < k:
                negatives = torch.cat([negatives, self.replay.sample(k - fresh, self.generator)], dim=0)
            z = self.normalizer(negatives)
            if cfg.grad_penalty_weight > 0.0:
                gp_neg, logit_neg = gradient_penalty(disc.score, z)
                if both:
                    gp_zero, logit_zero = gradient_penalty(disc.score, zero)
                    gp = 0.5 * (gp_zero + gp_neg)
                else:
                    logit_zero, gp = disc.score(zero), gp_neg
            else:
                logit_neg, logit_zero = disc.score(z), disc.score(zero)
                gp = torch.zeros((), device=self.device)
            loss = self._step(logistic_loss(logit_zero, logit_neg) + cfg.grad_penalty_weight * gp, cfg.logit_reg)
            sums["loss"] += loss.item()
            sums["d_data"] += torch.sigmoid(logit_zero).mean().item()
            sums["d_policy"] += torch.sigmoid(logit_neg).mean().item()
            sums["grad_penalty"] += gp.item()
            sums["accuracy"] += 0.5 * ((logit_zero > 0).float().mean() + (logit_neg < 0).float().mean()).item()
        self.updates += steps
        self.replay.add(new)
        stats.update({key: value / steps for key, value in sums.items()})
        return stats


# ---------------------------------------------------------------------------------------------------------------------
# On the G1 tracking env
# ---------------------------------------------------------------------------------------------------------------------


def tracking_env_delta(cfg: ADDConfig, env: Any) -> DeltaFn:
    """Δ of a TrackingEnv: its ``reference_now`` against its ``robot_state_now``."""
    root = tracked_body_index(env, cfg.root_body)

    def delta(e: Any) -> np.ndarray:
        return add_delta(e.reference_now, e.robot_state_now, root)

    return delta


def build_add(cfg: ADDConfig, env: Any, *, device: str | torch.device = "cpu", seed: int = 0) -> ADDReward:
    """The ADD hook of a TrackingEnv."""
    dim = add_delta_dim(env.robot.num_joints, len(env.bodies.names))
    return ADDReward(cfg, tracking_env_delta(cfg, env), dim, device=device, seed=seed)
