"""Reference-action warm start: behaviour-clone the PD-to-reference controller before PPO begins.

A freshly initialised actor outputs ≈ 0, i.e. PD targets at the default pose. On a clip that raises the arms, the
hands then drop out of the end-effector termination band within ~0.3 s of every reference-state start, and PPO
spends its first millions of samples learning the linear map "reference joint angles → action" that any tracker
needs. The warm start fits that map first, by regression:

    a_ref(k) = (q̂(k + 1) − offset) / scale        (the action whose PD target is the next reference row)

on observations the env produces while it is driven by a_ref plus Gaussian noise (so the data covers the states
the policy will see, falls included). Only the actor and the actor normaliser change; the critic starts as usual.
The resulting policy still falls after a second or two (PD tracking alone does not balance the G1); PPO learns the
balance. It is off by default — the notes' DeepMimic starts from scratch — and on in the shipped recipe, which
states it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class WarmStartConfig:
    """Settings of the reference-action warm start."""

    enabled: bool = False
    """Run the warm start before PPO (a resumed run never re-runs it)."""
    steps_per_env: int = 200
    """Policy steps collected per env, count (N × this samples)."""
    action_noise: float = 0.3
    """Std of the Gaussian noise added to a_ref while collecting, action units (widens the state coverage)."""
    epochs: int = 30
    """Passes over the collected samples."""
    minibatch: int = 1024
    """Samples per gradient step."""
    learning_rate: float = 1e-3
    """Adam learning rate."""

    def __post_init__(self) -> None:
        for label in ("steps_per_env", "epochs", "minibatch"):
            if getattr(self, label) < 1:
                raise ValueError(f"warm_start.{label} must be >= 1, got {getattr(self, label)}")
        if not (self.action_noise >= 0.0 and self.learning_rate > 0.0):
            raise ValueError("warm_start.action_noise must be >= 0 and warm_start.learning_rate > 0")


def reference_actions(env) -> np.ndarray:
    """The raw action whose PD target is each env's next reference row. Shape: (N, num_actions)."""
    nxt = env.reference.state(env.clip_ids, env.ticks + 1).joint_pos  # canonical order = action order
    spec = env.action_spec
    return (nxt - np.asarray(spec.offset)) / np.asarray(spec.scale)


def warm_start(policy, env, cfg: WarmStartConfig, *, seed: int = 0, progress: bool = True) -> dict[str, float]:
    """Fit ``policy``'s actor (and its normaliser statistics) to ``reference_actions`` on env rollouts.

    Returns figures for the log: samples, initial and final MSE (action units²).
    """
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    obs, critic = env.reset(seed=seed)
    xs, cs, ys = [], [], []
    for _ in tqdm(range(cfg.steps_per_env), desc="warm start: collect", disable=not progress, leave=False):
        target = reference_actions(env)
        xs.append(obs.copy())
        cs.append(critic.copy())
        ys.append(target.astype(np.float32))
        noisy = target + rng.normal(0.0, cfg.action_noise, target.shape)
        result = env.step(noisy.astype(np.float32))
        obs, critic = result.obs, result.critic_obs
    x = torch.from_numpy(np.concatenate(xs))
    y = torch.from_numpy(np.concatenate(ys))
    policy.update_normalizers(x, torch.from_numpy(np.concatenate(cs)))

    params = list(policy.actor.parameters())
    optimizer = torch.optim.Adam(params, lr=cfg.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        first = float(torch.mean((policy.action_mean(x) - y) ** 2))
    n = x.shape[0]
    for _ in tqdm(range(cfg.epochs), desc="warm start: fit", disable=not progress, leave=False):
        order = torch.randperm(n, generator=generator)
        for start in range(0, n, cfg.minibatch):
            idx = order[start : start + cfg.minibatch]
            loss = torch.mean((policy.action_mean(x[idx]) - y[idx]) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    with torch.no_grad():
        last = float(torch.mean((policy.action_mean(x) - y) ** 2))
    return {"warm_start/samples": float(n), "warm_start/mse_before": first, "warm_start/mse_after": last}
