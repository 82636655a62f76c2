"""AMP task rewards against hand-computed numbers, and their command sampling."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from g1stack.train.adversarial.config import AMPConfig, HeadingVelocityConfig, TargetLocationConfig
from g1stack.train.adversarial.tasks import HeadingVelocityTask, TargetLocationTask, build_task
from g1stack.train.env.rewards import TrackingState

S45 = math.sqrt(0.5)


def _env(n: int, root_xy: np.ndarray, vel_xy: np.ndarray, yaw90: bool = False) -> SimpleNamespace:
    quat = np.tile([S45, 0.0, 0.0, S45] if yaw90 else [1.0, 0.0, 0.0, 0.0], (n, 1, 1))
    body_pos = np.zeros((n, 1, 3))
    body_pos[:, 0, :2] = root_xy
    body_vel = np.zeros((n, 1, 3))
    body_vel[:, 0, :2] = vel_xy
    state = TrackingState(
        joint_pos=np.zeros((n, 1)),
        joint_vel=np.zeros((n, 1)),
        root_pos=body_pos[:, 0],
        root_quat=quat[:, 0],
        root_ang_vel=np.zeros((n, 3)),
        body_pos=body_pos,
        body_quat=quat,
        body_lin_vel=body_vel,
        body_ang_vel=np.zeros((n, 1, 3)),
        com_pos=body_pos[:, 0],
    )
    return SimpleNamespace(
        num_envs=n,
        robot_state_now=state,
        episode_steps=np.full(n, 10),
        cfg=SimpleNamespace(control_dt=0.02),
        bodies=SimpleNamespace(names=("pelvis",)),
    )


def test_heading_velocity_reward_hand_computed() -> None:
    task = HeadingVelocityTask(HeadingVelocityConfig(), 0, np.random.default_rng(0))
    task.direction = np.array([[1.0, 0.0]] * 3)
    task.speed = np.array([1.0, 1.0, 1.0])
    # exp(−0.25 (v* − d*·v)²): v = (0.5, 0) → exp(−0.0625) = 0.939413; (1, 0) → 1; (0, 1) → exp(−0.25) = 0.778801.
    r = task.reward(np.array([[0.5, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    assert r.tolist() == pytest.approx([math.exp(-0.0625), 1.0, math.exp(-0.25)])


def test_target_location_reward_hand_computed() -> None:
    task = TargetLocationTask(TargetLocationConfig(), 0, np.random.default_rng(0))
    task.target = np.array([[1.0, 0.0], [0.3, 0.0]])
    r = task.reward(np.zeros((2, 2)), np.array([[0.5, 0.0], [0.0, 0.0]]))
    # Env 0: 1 m away, 0.5 m/s towards it: 0.7·exp(−0.5·1) + 0.3·exp(−(1 − 0.5)²) = 0.424571 + 0.233640.
    # Env 1: 0.3 m away, inside the 0.5 m arrival radius: 0.7·exp(−0.5·0.09) + 0.3·1 = 0.669198 + 0.3.
    assert r.tolist() == pytest.approx([0.7 * math.exp(-0.5) + 0.3 * math.exp(-0.25), 0.7 * math.exp(-0.045) + 0.3])


def test_commands_are_drawn_at_reset_and_kept_between() -> None:
    cfg = HeadingVelocityConfig(speed=(0.5, 1.5), heading=(0.0, 1.0), resample_s=(2.0, 5.0))
    task = HeadingVelocityTask(cfg, 0, np.random.default_rng(3))
    env = _env(2, np.zeros((2, 2)), np.zeros((2, 2)))
    task(env)  # the first call draws every env's command
    assert np.all((task.speed >= 0.5) & (task.speed <= 1.5))
    yaw = np.arctan2(task.direction[:, 1], task.direction[:, 0])
    assert np.all((yaw >= 0.0) & (yaw <= 1.0))
    before = (task.speed.copy(), task.direction.copy())
    env.episode_steps = np.array([11, 1])  # env 1 just started a new episode, env 0 is 0.02 s further on
    task(env)
    assert task.speed[0] == before[0][0] and np.array_equal(task.direction[0], before[1][0])
    assert task.speed[1] != before[0][1]


def test_velocity_commands_are_in_the_robot_heading_frame() -> None:
    env = _env(1, np.array([[1.0, 1.0]]), np.zeros((1, 2)), yaw90=True)  # facing world +y
    heading = HeadingVelocityTask(HeadingVelocityConfig(), 0, np.random.default_rng(0))
    np.testing.assert_array_equal(heading.velocity_command(env), [[0.0, 0.0, 0.0]])  # nothing drawn yet: stand
    heading.direction, heading.speed = np.array([[0.0, 1.0]]), np.array([0.8])
    np.testing.assert_allclose(heading.velocity_command(env), [[0.8, 0.0, 0.0]], atol=1e-12)  # 0.8 m/s ahead
    heading.direction = np.array([[1.0, 0.0]])  # world +x = the robot's right
    np.testing.assert_allclose(heading.velocity_command(env), [[0.0, -0.8, 0.0]], atol=1e-12)
    location = TargetLocationTask(TargetLocationConfig(speed=1.0, arrive_radius=0.5), 0, np.random.default_rng(0))
    location.target = np.array([[4.0, 5.0]])  # offset (3, 4) from the root at (1, 1): 5 m, world direction (0.6, 0.8)
    # heading frame of a robot facing +y: (x, y)_h = (y_w, −x_w) → speed 1 along (0.8, −0.6)
    np.testing.assert_allclose(location.velocity_command(env), [[0.8, -0.6, 0.0]], atol=1e-12)
    location.target = np.array([[1.3, 1.0]])  # 0.3 m away, inside the 0.5 m arrive radius: stop
    np.testing.assert_allclose(location.velocity_command(env), [[0.0, 0.0, 0.0]], atol=1e-12)


def test_build_task_by_name() -> None:
    env = _env(1, np.zeros((1, 2)), np.zeros((1, 2)))
    assert build_task(AMPConfig(), env, 0) is None
    assert isinstance(build_task(AMPConfig(task="heading_velocity"), env, 0), HeadingVelocityTask)
    target = build_task(AMPConfig(task="target_location"), env, 0)
    assert isinstance(target, TargetLocationTask)
    target(env)
    assert 1.0 <= float(np.linalg.norm(target.target[0])) <= 5.0  # drawn 1–5 m from the root
