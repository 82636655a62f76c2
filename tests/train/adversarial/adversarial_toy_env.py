"""A toy batched env for the adversarial tests: the PPO tests' 1-D point mass, with no reward of its own.

x_{t+1} = x_t + DT · clip(a_t, −1, 1), x_0 ~ U(−2, 2), truncated after EPISODE_STEPS steps, never terminated
(``ppo_toy_env.PointMassEnv`` with those settings). Like TrackingEnv it calls ``task_reward(env)`` after moving and
before resetting finished envs (the slot EnvObserver takes), and its reward is that slot's value (0 without one).
``features(env)`` is AMP's Φ(s) = (x,) of every env.

The "motion data" of the tests is standing still near the origin: transitions (x, x) with x ~ U(−0.25, 0.25).
A policy that drives x to 0 and stays there is indistinguishable from it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from ppo_toy_env import PointMassEnv as _PPOPointMassEnv

EPISODE_STEPS = 16


class PointMassEnv(_PPOPointMassEnv):
    def __init__(self, num_envs: int = 32) -> None:
        super().__init__(num_envs, episode_steps=EPISODE_STEPS, x_limit=float("inf"))
        self.task_reward: Callable[[Any], np.ndarray] | None = None

    def reward(self) -> np.ndarray:
        """The task slot's value (0 without one), as TrackingEnv's reward with imitation off. Shape: (N,)."""
        return np.zeros(self.num_envs) if self.task_reward is None else self.task_reward(self)


def features(env: PointMassEnv) -> np.ndarray:
    """Φ(s) = (x,). Shape: (N, 1)."""
    return env.x[:, None].copy()


def standing_data(m: int = 512, seed: int = 0) -> np.ndarray:
    """Data transitions (x, x), x ~ U(−0.25, 0.25). Shape: (m, 2)."""
    x = np.random.default_rng(seed).uniform(-0.25, 0.25, m)
    return np.stack([x, x], axis=1)
