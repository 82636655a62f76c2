"""The STAND target pose and the builtin standing policy the daemon runs when the config names no ONNX file."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy.config import StandConfig

if TYPE_CHECKING:
    from g1stack.deploy.policy_runtime import PolicyRuntime

DEFAULT_CONTROL_DT = 0.02
"""Policy period without a policy (and for the builtin standing policy), s."""


def stand_pose(robot: RobotSpec, names: Sequence[str], runtime: PolicyRuntime | None) -> np.ndarray:
    """The STAND target, rad, in ``names`` (backend) order: the robot's default pose, except that a policy owning its
    control figures (RobotContract.control_figures ``policy``, e.g. an imported unitree_rl_lab policy) is stood at
    its own default pose, the one its observation measures from and its training started in."""
    pose = np.array([robot.joint(n).default_pos for n in names])
    contract = runtime.spec.robot if runtime is not None else None
    if contract is not None and contract.control_figures == "policy":
        own = dict(zip(contract.joint_names, contract.default_pos, strict=True))
        pose = np.array([own.get(n, p) for n, p in zip(names, pose, strict=True)])
    return pose


def write_standing_policy(
    robot: RobotSpec,
    path: Path,
    *,
    gains: str = "hardware",
    stand: StandConfig | None = None,
    gain: float = 0.25,
    control_dt: float = DEFAULT_CONTROL_DT,
) -> Path:
    """Write the PD-to-default standing policy (``g1stack.deploy.standing_policy``) through the contract.

    ``gains="hardware"``: the RobotSpec gains (``build_standing_policy`` as it is). ``gains="stand"``: the same
    policy exported with the STAND gains as its action kp/kd (RobotSpec gains × ``stand.gain_scale``): the policy's
    contract (robot section, observation, action scale/offset) is unchanged, only the gains it commands differ.
    """
    from g1stack.deploy.standing_policy import (
        build_standing_policy,
        standing_policy_spec,
        standing_policy_weight,
        write_linear_policy,
    )

    if gains == "hardware":
        build_standing_policy(robot, path, control_dt=control_dt, gain=gain)
        return path
    spec = standing_policy_spec(robot, control_dt=control_dt, gain=gain)
    kp, kd = (stand or StandConfig()).gains(robot, spec.action.joint_names)
    action = dataclasses.replace(spec.action, kp=tuple(float(v) for v in kp), kd=tuple(float(v) for v in kd))
    spec = dataclasses.replace(spec, action=action, extra={**spec.extra, "gains": "stand"})
    weight = standing_policy_weight(spec, gain)
    select = (weight != 0.0).astype(np.float64)
    write_linear_policy(spec, path, select, gain=weight.sum(axis=0), name="g1stack_standing_policy_stand_gains")
    return path
