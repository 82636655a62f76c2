"""The two distillation schedules as pure functions of the iteration (and, for InterMimic, the actor step).

``t`` is the number of iterations completed before this one (0 for the first), so the first rollout is the
teachers' alone under both schedules. Hand-worked values: tests/train/distill/test_schedule.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from g1stack.train.distill.config import DistillConfig


@dataclass(frozen=True)
class LossWeights:
    """Factors of one actor-critic gradient step: ``ppo``·(L_clip − c_H·H) + ``value``·c_V·L_V + ``imitation``·J."""

    ppo: float
    """Weight w of the PPO actor loss (clipped surrogate and entropy bonus)."""
    imitation: float
    """Weight of J (the schedule's (1 − w) times ``imitation_coef``)."""
    value: float
    """Factor on the critic's TD(λ) regression loss (1 throughout in the notes; InterMimic warms it up)."""

    def as_tuple(self) -> tuple[float, float, float]:
        return self.ppo, self.imitation, self.value


def student_probability(cfg: DistillConfig, t: int) -> float:
    """Probability that a step of iteration ``t`` is taken with the student's action.

    notes: min(t/β, 1) (the student steps when u ≤ t/β, u ~ U(0, 1)).
    intermimic: 1 − p_teacher with p_teacher = 1 until teacher_hold, then falling linearly to 0 at teacher_release.
    """
    if cfg.schedule == "notes":
        return min(t / cfg.beta, 1.0)
    span = cfg.teacher_release - cfg.teacher_hold
    p_teacher = min(max(1.0 - (t - cfg.teacher_hold) / span, 0.0), 1.0)
    return 1.0 - p_teacher


def ppo_start_iteration(cfg: DistillConfig) -> int:
    """First iteration whose update includes the PPO actor loss under the InterMimic schedule."""
    return math.ceil(cfg.ppo_start)


def loss_weights(cfg: DistillConfig, t: int, actor_step: int = 0) -> LossWeights:
    """The loss factors of the update after iteration ``t``'s rollout.

    notes: w = min(t/β, 1): LossWeights(w, (1 − w)·c_J, 1).
    intermimic (``actor_step`` = PPO actor gradient steps taken before this one, counted from ppo_start):
    t < critic_start: (0, c_J, 0), J alone; critic_start ≤ t < ppo_start: (0, c_J, min((t − critic_start) /
    critic_ramp, 1)); then with n = actor_step: (min(n / beta_steps, 1), c_J·max(1 − n / beta_steps, floor), 1).
    """
    c = cfg.imitation_coef
    if cfg.schedule == "notes":
        w = min(t / cfg.beta, 1.0)
        return LossWeights(ppo=w, imitation=(1.0 - w) * c, value=1.0)
    if t < cfg.critic_start:
        return LossWeights(ppo=0.0, imitation=c, value=0.0)
    if t < ppo_start_iteration(cfg):
        return LossWeights(ppo=0.0, imitation=c, value=min((t - cfg.critic_start) / cfg.critic_ramp, 1.0))
    n = actor_step / cfg.beta_steps
    return LossWeights(ppo=min(n, 1.0), imitation=c * max(1.0 - n, cfg.imitation_floor), value=1.0)


def actor_steps_before(cfg: DistillConfig, t: int, steps_per_update: int) -> int:
    """PPO actor gradient steps taken before the update of iteration ``t`` (InterMimic's ``actor_update_num``):
    ``steps_per_update`` (epochs × minibatches) per update from ppo_start on. Derived from t, so a resumed run
    continues the count without saving it."""
    return max(0, t - ppo_start_iteration(cfg)) * steps_per_update
