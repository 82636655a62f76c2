"""AMP task rewards r_G with their own command sampling: target heading velocity, target location (AMP paper).

Each task is a TrackingEnv ``task_reward``-style callable (env → (N,)), batched, with one command per env drawn at
every reset (the env's first step of an episode, ``episode_steps == 1``) and again after a random interval. The
root's position and velocity are the root BODY's (the tracked body ``root_body``, pelvis on the G1), world frame.

The policy sees its command through the contract's ``velocity_command`` term (``env.command_input: true``): each
task's :meth:`velocity_command` says, in the robot's heading frame, the ground velocity it asks for (vx, vy, m/s;
yaw rate 0), which is exactly what deploy's ``set-command velocity VX VY WZ`` and the remote's sticks give a
running policy. The env reads it at every observation; a command drawn at an episode's first step reaches the
observation after that step (one policy step, 20 ms, late). Without ``command_input`` the policy learns the best
response to the command distribution.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from g1stack.train.adversarial.config import AMPConfig, HeadingVelocityConfig, TargetLocationConfig
from g1stack.train.adversarial.features import heading_frame, to_heading


class _CommandSchedule:
    """When each env draws a new command: at its episode's first step and every U(resample_s) seconds."""

    def __init__(self, resample_s: tuple[float, float], rng: np.random.Generator) -> None:
        self.resample_s = resample_s
        self.rng = rng
        self.time_left: np.ndarray | None = None  # s until the next draw, per env

    def due(self, env: Any) -> np.ndarray:
        """Envs that draw a command this step (all of them on the first call). Shape: (N,) bool."""
        dt = float(env.cfg.control_dt)
        if self.time_left is None or self.time_left.shape[0] != env.num_envs:
            self.time_left = np.zeros(env.num_envs)
            due = np.ones(env.num_envs, dtype=bool)
        else:
            self.time_left -= dt
            due = (self.time_left <= 0.0) | (np.asarray(env.episode_steps) == 1)
        k = int(due.sum())
        if k:
            self.time_left[due] = self.rng.uniform(*self.resample_s, size=k)
        return due


class HeadingVelocityTask:
    """r_G = exp(−scale · (v* − d*·v_root)²): move at speed v* along the world direction d* (ground plane).

    Args:
        cfg: command ranges and reward sharpness.
        root_body: index of the root among the tracked bodies.
        rng: the command stream.
    """

    def __init__(self, cfg: HeadingVelocityConfig, root_body: int, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.root_body = root_body
        self.rng = rng
        self._schedule = _CommandSchedule(cfg.resample_s, rng)
        self.direction = np.zeros((0, 2))
        """Commanded world direction d*, unit. Shape: (N, 2)."""
        self.speed = np.zeros(0)
        """Commanded speed v*, m/s. Shape: (N,)."""

    def _draw(self, env: Any) -> None:
        n = env.num_envs
        if self.speed.shape[0] != n:
            self.direction, self.speed = np.tile([1.0, 0.0], (n, 1)), np.zeros(n)
        due = self._schedule.due(env)
        k = int(due.sum())
        if k:
            yaw = self.rng.uniform(*self.cfg.heading, size=k)
            self.direction[due] = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
            self.speed[due] = self.rng.uniform(*self.cfg.speed, size=k)

    def reward(self, velocity_xy: np.ndarray) -> np.ndarray:
        """r_G for root velocities (world, ground plane, m/s) under the current commands. Shape: (N, 2) → (N,)."""
        along = np.einsum("ni,ni->n", self.direction, velocity_xy)
        return np.exp(-self.cfg.scale * np.square(self.speed - along))

    def __call__(self, env: Any) -> np.ndarray:
        self._draw(env)
        return self.reward(env.robot_state_now.body_lin_vel[:, self.root_body, :2])

    def velocity_command(self, env: Any) -> np.ndarray:
        """v*·d* in the robot's heading frame (vx, vy, m/s) and a yaw rate of 0 (rad/s). Shape: (N, 3)."""
        out = np.zeros((env.num_envs, 3))
        if self.speed.shape[0] != env.num_envs:  # no command drawn yet (the env's first reset)
            return out
        cos, sin = heading_frame(env.robot_state_now.body_quat[:, self.root_body])
        out[:, :2] = self.direction * self.speed[:, None]
        return to_heading(cos, sin, out)


class TargetLocationTask:
    """r_G = w·exp(−c·‖x* − x_root‖²) + (1 − w)·exp(−max(0, v* − d*·v_root)²): walk to x* (ground plane).

    Args:
        cfg: target distances, speed and weights.
        root_body: index of the root among the tracked bodies.
        rng: the command stream.
    """

    def __init__(self, cfg: TargetLocationConfig, root_body: int, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.root_body = root_body
        self.rng = rng
        self._schedule = _CommandSchedule(cfg.resample_s, rng)
        self.target = np.zeros((0, 2))
        """Target location x*, m, world ground plane. Shape: (N, 2)."""

    def _draw(self, env: Any, root_xy: np.ndarray) -> None:
        n = env.num_envs
        if self.target.shape[0] != n:
            self.target = root_xy.copy()
        due = self._schedule.due(env)
        k = int(due.sum())
        if k:
            yaw = self.rng.uniform(-np.pi, np.pi, size=k)
            dist = self.rng.uniform(*self.cfg.distance, size=k)
            self.target[due] = root_xy[due] + dist[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)

    def reward(self, root_xy: np.ndarray, velocity_xy: np.ndarray) -> np.ndarray:
        """r_G for root positions (m) and velocities (m/s), world ground plane. Shapes: (N, 2), (N, 2) → (N,)."""
        cfg = self.cfg
        offset = self.target - root_xy
        dist = np.linalg.norm(offset, axis=1)
        direction = offset / np.maximum(dist, 1e-9)[:, None]
        shortfall = np.maximum(0.0, cfg.speed - np.einsum("ni,ni->n", direction, velocity_xy))
        r_vel = np.where(dist < cfg.arrive_radius, 1.0, np.exp(-np.square(shortfall)))
        r_pos = np.exp(-cfg.position_scale * np.square(dist))
        return cfg.position_weight * r_pos + (1.0 - cfg.position_weight) * r_vel

    def __call__(self, env: Any) -> np.ndarray:
        state = env.robot_state_now
        root_xy = state.body_pos[:, self.root_body, :2]
        self._draw(env, root_xy)
        return self.reward(root_xy, state.body_lin_vel[:, self.root_body, :2])

    def velocity_command(self, env: Any) -> np.ndarray:
        """The velocity the reward asks for, in the robot's heading frame: ``speed`` towards the target (vx, vy, m/s),
        zero within ``arrive_radius``, and a yaw rate of 0 (rad/s). Shape: (N, 3)."""
        out = np.zeros((env.num_envs, 3))
        if self.target.shape[0] != env.num_envs:  # no target drawn yet (the env's first reset)
            return out
        state = env.robot_state_now
        offset = self.target - state.body_pos[:, self.root_body, :2]
        dist = np.linalg.norm(offset, axis=1)
        speed = np.where(dist < self.cfg.arrive_radius, 0.0, self.cfg.speed)
        out[:, :2] = offset * (speed / np.maximum(dist, 1e-9))[:, None]
        cos, sin = heading_frame(state.body_quat[:, self.root_body])
        return to_heading(cos, sin, out)


def build_task(cfg: AMPConfig, env: Any, seed: int) -> HeadingVelocityTask | TargetLocationTask | None:
    """``cfg.task`` for a TrackingEnv (its root: ``cfg.root_body``), or None; its own command stream from ``seed``."""
    if cfg.task is None:
        return None
    names = tuple(env.bodies.names)
    if cfg.root_body not in names:
        raise ValueError(f"root_body {cfg.root_body!r} is not a tracked body; tracked: {', '.join(names)}")
    root = names.index(cfg.root_body)
    rng = np.random.default_rng(seed)
    if cfg.task == "heading_velocity":
        return HeadingVelocityTask(cfg.heading_velocity, root, rng)
    if cfg.task == "target_location":
        return TargetLocationTask(cfg.target_location, root, rng)
    raise ValueError(f"unknown AMP task {cfg.task!r}")
