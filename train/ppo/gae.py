"""Generalised advantage estimation and TD(lambda) returns over a rollout (Schulman et al. 2016).

With d_t = 1 when the episode ended at step t (terminated OR truncated) and b_t the time-out bootstrap value
(V(final state) at truncated steps, 0 elsewhere)::

    delta_t = r_t + gamma * b_t + gamma * (1 - d_t) * V(s_{t+1}) - V(s_t)
    A_t     = delta_t + gamma * lambda * (1 - d_t) * A_{t+1}
    R_t     = A_t + V(s_t)                                  (the TD(lambda) target of the critic)

with V(s_T) = ``last_values`` and A_T = 0. Adding gamma * b_t is rsl_rl's time-out bootstrap (it adds
gamma * V(final obs) to the reward of time-out steps); keeping it apart leaves the logged rewards untouched.
"""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    bootstrap: torch.Tensor | None,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and TD(lambda) returns.

    Args:
        rewards: r_t. Shape: (T, N).
        values: V(s_t) of the stored states. Shape: (T, N).
        dones: episode ended at step t (terminated | truncated), bool or 0/1. Shape: (T, N).
        bootstrap: V(final state) where the step was truncated (not terminated), 0 elsewhere; None for all zeros.
            Shape: (T, N).
        last_values: V(s_T) of the state after the last stored step. Shape: (N,).
        gamma: discount per step.
        lam: GAE lambda.

    Returns:
        (advantages, returns), both (T, N), dtype of ``values``.
    """
    if rewards.ndim != 2 or values.shape != rewards.shape or dones.shape != rewards.shape:
        raise ValueError(
            f"compute_gae needs rewards, values, dones of one shape (T, N); got {tuple(rewards.shape)}, "
            f"{tuple(values.shape)}, {tuple(dones.shape)}"
        )
    if last_values.shape != rewards.shape[1:]:
        raise ValueError(f"compute_gae last_values must have shape (N,) = {tuple(rewards.shape[1:])}")
    if bootstrap is not None and bootstrap.shape != rewards.shape:
        raise ValueError(f"compute_gae bootstrap must have shape (T, N) = {tuple(rewards.shape)}")
    num_steps = rewards.shape[0]
    not_done = 1.0 - dones.to(values.dtype)
    target = rewards.to(values.dtype)
    if bootstrap is not None:
        target = target + gamma * bootstrap.to(values.dtype)
    advantages = torch.empty_like(values)
    next_values = last_values.to(values.dtype)
    next_adv = torch.zeros_like(next_values)
    for t in reversed(range(num_steps)):  # over time only; batched over envs
        delta = target[t] + gamma * not_done[t] * next_values - values[t]
        next_adv = delta + gamma * lam * not_done[t] * next_adv
        advantages[t] = next_adv
        next_values = values[t]
    return advantages, advantages + values
