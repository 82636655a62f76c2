"""Fixtures for the contract tests: the G1 robot, a BeyondMimic-shaped tracking policy, random batched inputs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from g1stack.contract import (
    ActionSpec,
    MotionRef,
    ObsInputs,
    ObsSpec,
    PolicySpec,
    RobotContract,
    RobotSpec,
    g1_robot_spec,
    term_spec,
)

# BeyondMimic / mjlab actor terms (shared/reference/algorithms.md §1a), noise half-widths in raw units.
BM_ACTOR_TERMS: tuple[tuple[str, float], ...] = (
    ("motion_joint_pos", 0.0),
    ("motion_joint_vel", 0.0),
    ("motion_anchor_pos_b", 0.25),
    ("motion_anchor_ori_b", 0.05),
    ("base_lin_vel", 0.5),
    ("base_ang_vel", 0.2),
    ("joint_pos_rel", 0.01),
    ("joint_vel", 0.5),
    ("last_action", 0.0),
)

MOTION = MotionRef(id="cmu_walk", sha256="0123456789abcdef" * 4, fps=50.0, num_frames=500, anchor_body="torso_link")


@pytest.fixture
def g1() -> RobotSpec:
    return g1_robot_spec("g1_29dof")


def make_policy(robot: RobotSpec, **overrides: object) -> PolicySpec:
    """A BeyondMimic-shaped 29-DoF tracking policy (160-D actor observation)."""
    n = robot.num_joints
    obs = ObsSpec(tuple(term_spec(name, num_joints=n, num_actions=n, noise=noise) for name, noise in BM_ACTOR_TERMS))
    fields: dict[str, object] = {
        "robot": RobotContract.from_robot_spec(robot),
        "obs": obs,
        "action": ActionSpec.from_robot_spec(robot),
        "control_dt": 0.02,
        "physics_dt": 0.005,
        "g1stack_version": "0.1.0",
        "motion": MOTION,
        "extra": {"command_names": ["motion"], "run": {"iteration": 30000, "lr": 1e-3}},
    }
    fields.update(overrides)
    return PolicySpec(**fields)  # type: ignore[arg-type]


@pytest.fixture
def bm_policy(g1: RobotSpec) -> PolicySpec:
    return make_policy(g1)


def _unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_inputs(num_envs: int, num_joints: int, num_actions: int, seed: int = 0) -> ObsInputs:
    """Every ObsInputs field filled with random values of the right shape (float64)."""
    rng = np.random.default_rng(seed)
    return ObsInputs(
        joint_pos=rng.uniform(-1.0, 1.0, (num_envs, num_joints)),
        joint_vel=rng.normal(0.0, 2.0, (num_envs, num_joints)),
        base_quat_wxyz=_unit_quats(rng, num_envs),
        base_ang_vel=rng.normal(0.0, 1.0, (num_envs, 3)),
        base_lin_vel=rng.normal(0.0, 1.0, (num_envs, 3)),
        last_action=rng.normal(0.0, 1.0, (num_envs, num_actions)),
        velocity_command=rng.uniform(-1.0, 1.0, (num_envs, 3)),
        phase=rng.uniform(0.0, 1.0, num_envs),
        gait_phase=rng.uniform(-np.pi, np.pi, (num_envs, 2)),
        motion_joint_pos=rng.uniform(-1.0, 1.0, (num_envs, num_joints)),
        motion_joint_vel=rng.normal(0.0, 2.0, (num_envs, num_joints)),
        motion_anchor_pos_w=rng.normal(0.0, 1.0, (num_envs, 3)),
        motion_anchor_quat_w=_unit_quats(rng, num_envs),
        robot_anchor_pos_w=rng.normal(0.0, 1.0, (num_envs, 3)),
        robot_anchor_quat_w=_unit_quats(rng, num_envs),
    )


@pytest.fixture
def inputs_factory() -> Callable[..., ObsInputs]:
    return random_inputs


@pytest.fixture
def policy_factory() -> Callable[..., PolicySpec]:
    return make_policy
