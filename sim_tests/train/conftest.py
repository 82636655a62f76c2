"""Fixtures of the training simulation tests: one G1 kinematics object and the generated clips, per session, and
deploy's loading of an exported policy on the G1."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import pytest

from g1stack.contract.motion import MotionClip
from g1stack.contract.robot_spec import RobotSpec
from g1stack.train.motion.fk import MotionKinematics
from g1stack.train.motion.generate import GENERATORS, generate, generate_all

if TYPE_CHECKING:
    from g1stack.deploy.policy_runtime import PolicyRuntime


@pytest.fixture(scope="session")
def kin(g1_model: mujoco.MjModel, robot: RobotSpec) -> MotionKinematics:
    """FK on the shared 29-DoF G1 model (it owns its own MjData; do not modify the model)."""
    return MotionKinematics(g1_model, robot)


@pytest.fixture(scope="session")
def generated(kin: MotionKinematics) -> dict[str, MotionClip]:
    """Every bundled motion, generated once."""
    return {name: generate(name, kin) for name in GENERATORS}


@pytest.fixture(scope="session")
def motion_cache(tmp_path_factory: pytest.TempPathFactory, kin: MotionKinematics) -> Path:
    """A folder holding the generated bundled motions (``<name>.npz``), standing in for ``cache_dir()/motions``."""
    folder = tmp_path_factory.mktemp("motions")
    generate_all(folder, kin)
    return folder


def _load_on_g1(path: Path, *, control_dt: float = 0.02, **options: Any) -> PolicyRuntime:
    """The policy at ``path`` loaded as deploy loads it on the 29-DoF G1 (joint state and the pelvis IMU);
    ``options``: PolicyRuntime.load's others (e.g. ``warmup``)."""
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.deploy.policy_runtime import PolicyRuntime

    robot = g1_robot_spec()
    provides = {"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"}
    return PolicyRuntime.load(
        path, backend_joint_names=robot.joint_names, backend_provides=provides, robot=robot, control_dt=control_dt,
        **options,
    )  # fmt: skip


@pytest.fixture
def load_on_g1() -> Callable[..., PolicyRuntime]:
    """:func:`_load_on_g1`: ``load_on_g1(path, control_dt=0.02, **options)`` → the PolicyRuntime deploy would run."""
    return _load_on_g1
