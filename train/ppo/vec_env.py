"""The batched environment interface PPO trains on: numpy in, numpy out, auto-reset inside the env.

One ``step`` advances all ``num_envs`` environments by one control step. Environments that finish (terminated or
truncated) reset themselves inside the same call, so the returned ``obs`` rows of finished envs are already the first
observation of their next episode; the critic observation of the state they reached before the reset comes back in
``final_critic_obs`` so PPO can bootstrap the value of a time-out (rsl_rl / gymnasium "final observation").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class StepResult:
    """What one batched step returns. ``N`` = ``num_envs``. Shapes and dtypes are checked on construction."""

    obs: np.ndarray
    """Actor observations, float32. Shape: (N, obs_dim). For envs that finished this step: the first obs after the
    auto-reset."""
    critic_obs: np.ndarray
    """Critic (privileged) observations, float32, same convention as ``obs``. Shape: (N, critic_obs_dim)."""
    reward: np.ndarray
    """Reward of the transition just taken, float32. Shape: (N,)."""
    terminated: np.ndarray
    """Failure / early termination, bool: the value of the next state is 0 (no bootstrap). Shape: (N,)."""
    truncated: np.ndarray
    """Time-out or end of clip, bool: the episode was cut, not failed; PPO bootstraps with V(final_critic_obs).
    An env that is both terminated and truncated counts as terminated. Shape: (N,)."""
    final_critic_obs: np.ndarray
    """Critic obs of the state reached BEFORE the reset, float32; rows meaningful where ``terminated | truncated``
    (others may hold anything finite, e.g. a copy of ``critic_obs``). Shape: (N, critic_obs_dim)."""
    info: dict[str, float] = field(default_factory=dict)
    """Scalar means to log (episode return/length of finished envs, reward terms, ...)."""

    def __post_init__(self) -> None:
        # Cheap checks only (shape and dtype attributes, no data pass): this runs every step.
        n = self.reward.shape[0] if self.reward.ndim == 1 else -1
        if n < 0:
            raise ValueError(f"StepResult.reward must have shape (N,), got {self.reward.shape}")
        for name in ("obs", "critic_obs", "final_critic_obs"):
            value = getattr(self, name)
            if value.ndim != 2 or value.shape[0] != n:
                raise ValueError(f"StepResult.{name} must have shape ({n}, dim), got {value.shape}")
        if self.final_critic_obs.shape != self.critic_obs.shape:
            raise ValueError(
                f"StepResult.final_critic_obs shape {self.final_critic_obs.shape} must equal critic_obs shape "
                f"{self.critic_obs.shape}"
            )
        for name in ("terminated", "truncated"):
            value = getattr(self, name)
            if value.shape != (n,) or value.dtype != np.bool_:
                raise ValueError(
                    f"StepResult.{name} must be a bool array of shape ({n},), got {value.dtype} {value.shape}"
                )


@runtime_checkable
class VecEnv(Protocol):
    """A batch of ``num_envs`` environments stepped together (the imitation env implements this)."""

    num_envs: int
    """Number of parallel environments N."""
    obs_dim: int
    """Length of one actor observation."""
    critic_obs_dim: int
    """Length of one critic observation (equal to obs_dim for a symmetric actor-critic)."""
    num_actions: int
    """Length of one action."""

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Reset every env (seeding its random streams when ``seed`` is given).

        Returns (obs, critic_obs), float32. Shapes: (N, obs_dim), (N, critic_obs_dim).
        """
        ...

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every env by one control step; finished envs auto-reset.

        ``actions``: the raw policy output (unclipped, unscaled), float32. Shape: (N, num_actions).
        """
        ...
