"""A tiny batched VecEnv for the PPO tests: a 1-D point mass steered by its velocity.

x_{t+1} = x_t + DT · clip(a_t, -1, 1), reward r_t = -x_{t+1}² (the state reached), x_0 ~ U(-2, 2).
Episodes are truncated after EPISODE_STEPS steps and terminated early when |x| > X_LIMIT. The actor sees x; the
critic also sees the elapsed fraction of the episode t / EPISODE_STEPS (a time-aware critic for the time-out).
Optimal behaviour: move to 0 at full speed and stay there (reward 0); a zero-mean random policy scores about
-E[x²] ≈ -1.4 per step.
"""

from __future__ import annotations

import numpy as np

from g1stack.train.ppo.vec_env import StepResult

DT = 0.5
"""Position change per unit action per step, m."""
EPISODE_STEPS = 20
"""Time-out length, steps."""
X_LIMIT = 3.0
"""Early termination when |x| exceeds this, m."""


class PointMassEnv:
    """N independent point masses; all state in (N,) arrays, no per-env loops.

    ``episode_steps`` and ``x_limit`` (inf: never terminate) default to the module's figures; a subclass changes
    the reward by overriding :meth:`reward` (the adversarial tests' toy env does)."""

    obs_dim = 1
    critic_obs_dim = 2
    num_actions = 1

    def __init__(self, num_envs: int = 64, *, episode_steps: int = EPISODE_STEPS, x_limit: float = X_LIMIT) -> None:
        self.num_envs = num_envs
        self.episode_steps = episode_steps
        self.x_limit = x_limit
        self.rng = np.random.default_rng(0)
        self.x = np.zeros(num_envs)
        self.t = np.zeros(num_envs, dtype=np.int64)

    def _obs(self) -> tuple[np.ndarray, np.ndarray]:
        obs = self.x[:, None].astype(np.float32)
        critic = np.stack([self.x, self.t / self.episode_steps], axis=1).astype(np.float32)
        return obs, critic

    def reward(self) -> np.ndarray:
        """r_t = −x_{t+1}², after the move. Shape: (N,)."""
        return -np.square(self.x)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.x = self.rng.uniform(-2.0, 2.0, self.num_envs)
        self.t[:] = 0
        return self._obs()

    def step(self, actions: np.ndarray) -> StepResult:
        assert actions.shape == (self.num_envs, 1) and actions.dtype == np.float32
        self.x = self.x + DT * np.clip(actions[:, 0].astype(np.float64), -1.0, 1.0)
        self.t += 1
        reward = self.reward()
        terminated = np.abs(self.x) > self.x_limit
        truncated = (self.t >= self.episode_steps) & ~terminated
        _, final_critic = self._obs()
        done = terminated | truncated
        self.x[done] = self.rng.uniform(-2.0, 2.0, int(done.sum()))
        self.t[done] = 0
        obs, critic = self._obs()
        return StepResult(
            obs=obs,
            critic_obs=critic,
            reward=reward.astype(np.float32),
            terminated=terminated,
            truncated=truncated,
            final_critic_obs=final_critic,
            info={"abs_x": float(np.abs(self.x).mean())},
        )
