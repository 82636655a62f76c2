"""AMP (Peng et al. 2021, as the notes define it): a least-squares discriminator supplies a style reward.

Per step the discriminator scores each env's transition (Φ(s_t), Φ(s_{t+1})); the hook returns w_S · r_S and
stores the transition in the FIFO replay buffer B. Per iteration, after the PPO update, it takes
⌈epochs · new transitions / K⌉ steps, each on K data transitions (:mod:`dataset`) and K transitions from B::

    L = ½ · [E_data ½(D − 1)² + E_B ½(D + 1)²] + w_gp · ½ · E_data ‖∇_z D‖² + logit_reg · Σ w_out²

(:mod:`discriminator` relates this to the notes' form). Inputs are standardised by running statistics of data and
policy samples, updated once per iteration from that iteration's new policy transitions and as many data ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from g1stack.train.adversarial.config import AMPConfig
from g1stack.train.adversarial.dataset import MotionTransitions, TransitionSource
from g1stack.train.adversarial.discriminator import amp_style_reward, gradient_penalty, lsgan_loss
from g1stack.train.adversarial.features import amp_features
from g1stack.train.adversarial.hook import DiscriminatorHook
from g1stack.train.adversarial.protocol import tracked_body_index
from g1stack.train.ppo.normalizer import EmpiricalNormalizer
from g1stack.train.ppo.vec_env import StepResult

FeatureFn = Callable[[Any], np.ndarray]
"""Φ of every env's current robot state: env → (N, feature_dim)."""


class AMPReward(DiscriminatorHook):
    """The AMP style-reward hook (implements :class:`~g1stack.train.adversarial.protocol.AdversarialReward`).

    Args:
        cfg: the AMP settings.
        features: Φ(s) of the env's current states (see :func:`tracking_env_features`).
        data: the motion data's transitions.
        device: torch device of the discriminator and the replay buffer.
        seed: seeds the sampling generator (data and replay minibatches).
    """

    name = "amp"

    def __init__(
        self,
        cfg: AMPConfig,
        features: FeatureFn,
        data: TransitionSource,
        *,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        dim = 2 * data.feature_dim
        normalizer = EmpiricalNormalizer(dim) if cfg.normalize else None
        super().__init__(cfg.discriminator, cfg.replay_size, dim, normalizer, device=device, seed=seed)
        self.cfg = cfg
        self.features = features
        self.data = data
        self._prev: np.ndarray | None = None  # Φ(s_t) of every env. Shape: (N, D)
        self._next: np.ndarray | None = None  # Φ(s_{t+1}) captured before the env's auto-reset. Shape: (N, D)
        self._new = 0  # transitions stored since the last update

    # -- per step -------------------------------------------------------------------------------------------------

    def reset(self, env: Any) -> None:
        self._prev = self.features(env)
        self._next = None

    def observe(self, env: Any) -> None:
        self._next = self.features(env)

    @torch.no_grad()
    def reward(self, env: Any, result: StepResult) -> np.ndarray:
        """w_S · r_S of the step just taken. Shape: (N,) float32."""
        if self._prev is None:
            raise RuntimeError("AMPReward.reward before reset: the runner calls reset(env) after env.reset()")
        valid: np.ndarray | None = None
        nxt = self._next
        if nxt is None:  # no pre-reset capture: finished envs' "next" state is already their reset state
            nxt = self.features(env)
            valid = ~(result.terminated | result.truncated)
        x = torch.from_numpy(np.concatenate([self._prev, nxt], axis=1).astype(np.float32)).to(self.device)
        r = amp_style_reward(self.discriminator(x)).cpu().numpy().astype(np.float64)
        if valid is not None:
            # The reset-crossing "transitions" are not the policy's: keep them out of B and give them the mean
            # style reward of the others, a neutral value.
            r[~valid] = r[valid].mean() if valid.any() else 0.0
            x = x[torch.from_numpy(valid).to(self.device)]
        self.replay.add(x)
        self._new += x.shape[0]
        self._count_reward(r)
        self._prev = self.features(env)  # s_t of the next step: after resets and pushes
        self._next = None
        return (self.cfg.style_weight * r).astype(np.float32)

    # -- per iteration --------------------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        """Discriminator steps on data vs replayed policy transitions. Returns the means over the steps."""
        cfg, dcfg = self.cfg, self.cfg.discriminator
        new, self._new = self._new, 0
        stats = self._reward_stats()
        if new == 0 or len(self.replay) == 0:
            return stats
        disc = self.discriminator
        disc.train()
        norm = disc.normalizer
        if isinstance(norm, EmpiricalNormalizer):
            norm.update(self.replay.latest(new))
            norm.update(self.data.sample(new, self.generator).to(self.device))
        k = dcfg.batch_size
        steps = max(1, math.ceil(dcfg.epochs * new / k))
        sums = {"loss": 0.0, "d_data": 0.0, "d_policy": 0.0, "grad_penalty": 0.0, "accuracy": 0.0}
        for _ in range(steps):
            z_data = norm(self.data.sample(k, self.generator).to(self.device))
            z_policy = norm(self.replay.sample(k, self.generator))
            if cfg.grad_penalty_weight > 0.0:
                gp, d_data = gradient_penalty(disc.score, z_data)
            else:
                d_data = disc.score(z_data)
                gp = torch.zeros((), device=self.device)
            d_policy = disc.score(z_policy)
            loss = self._step(lsgan_loss(d_data, d_policy) + cfg.grad_penalty_weight * 0.5 * gp, cfg.logit_reg)
            sums["loss"] += loss.item()
            sums["d_data"] += d_data.mean().item()
            sums["d_policy"] += d_policy.mean().item()
            sums["grad_penalty"] += gp.item()
            # Accuracy: the share of samples on the right side of 0, halfway between the targets ±1.
            sums["accuracy"] += 0.5 * ((d_data > 0).float().mean() + (d_policy < 0).float().mean()).item()
        self.updates += steps
        stats.update({key: value / steps for key, value in sums.items()})
        return stats


# ---------------------------------------------------------------------------------------------------------------------
# On the G1 tracking env
# ---------------------------------------------------------------------------------------------------------------------


def tracking_env_features(cfg: AMPConfig, env: Any) -> FeatureFn:
    """Φ(s) of a TrackingEnv's robot states (its ``robot_state_now``, tracked bodies and end-effectors)."""
    root = tracked_body_index(env, cfg.root_body)
    ee = env.bodies.end_effector_index

    def features(e: Any) -> np.ndarray:
        return amp_features(e.robot_state_now, root, ee, velocities=cfg.velocity_features)

    return features


def build_amp(cfg: AMPConfig, env: Any, *, device: str | torch.device = "cpu", seed: int = 0) -> AMPReward:
    """The AMP hook of a TrackingEnv: Φ of its robot, transitions of its reference clips (with their weights)."""
    root = tracked_body_index(env, cfg.root_body)
    data = MotionTransitions(env.reference, root, env.bodies.end_effector_index, velocities=cfg.velocity_features)
    return AMPReward(cfg, tracking_env_features(cfg, env), data, device=device, seed=seed)
