"""A toy batched env for the adversarial tests: a 1-D point mass steered by its velocity, with no reward of its own.

x_{t+1} = x_t + DT · clip(a_t, −1, 1), x_0 ~ U(−2, 2), truncated after EPISODE_STEPS steps. Like TrackingEnv it
calls ``task_reward(env)`` after moving and before resetting finished envs (the slot EnvObserver takes), and its
reward is that slot's value (0 without one). ``features(env)`` is AMP's Φ(s) = (x,) of every env.

The "motion data" of the tests is standing still near the origin: transitions (x, x) with x ~ U(−0.25, 0.25).
A policy that drives x to 0 and stays there is indistinguishable from it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from g1stack.train.ppo.vec_env import StepResult

DT = 0.5
EPISODE_STEPS = 16


class PointMassEnv:
    obs_dim = 1
    critic_obs_dim = 2
    num_actions = 1

    def __init__(self, num_envs: int = 32) -> None:
        self.num_envs = num_envs
        self.rng = np.random.default_rng(0)
        self.x = np.zeros(num_envs)
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.task_reward: Callable[[Any], np.ndarray] | None = None

    def _obs(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x[:, None].astype(np.float32), np.stack([self.x, self.t / EPISODE_STEPS], 1).astype(np.float32)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.x = self.rng.uniform(-2.0, 2.0, self.num_envs)
        self.t[:] = 0
        return self._obs()

    def step(self, actions: np.ndarray) -> StepResult:
        self.x = self.x + DT * np.clip(actions[:, 0].astype(np.float64), -1.0, 1.0)
        self.t += 1
        reward = np.zeros(self.num_envs) if self.task_reward is None else self.task_reward(self)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = self.t >= EPISODE_STEPS
        _, final_critic = self._obs()
        self.x[truncated] = self.rng.uniform(-2.0, 2.0, int(truncated.sum()))
        self.t[truncated] = 0
        obs, critic = self._obs()
        return StepResult(obs, critic, reward.astype(np.float32), terminated, truncated, final_critic)


def features(env: PointMassEnv) -> np.ndarray:
    """Φ(s) = (x,). Shape: (N, 1)."""
    return env.x[:, None].copy()


def standing_data(m: int = 512, seed: int = 0) -> np.ndarray:
    """Data transitions (x, x), x ~ U(−0.25, 0.25). Shape: (m, 2)."""
    x = np.random.default_rng(seed).uniform(-0.25, 0.25, m)
    return np.stack([x, x], axis=1)
