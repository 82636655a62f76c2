"""Fixtures of the motion-library simulation tests: one G1 kinematics object and the generated clips, per session."""

from __future__ import annotations

from pathlib import Path

import mujoco
import pytest

from g1stack.contract.motion import MotionClip
from g1stack.contract.robot_spec import RobotSpec
from g1stack.train.motion.fk import MotionKinematics
from g1stack.train.motion.generate import GENERATORS, generate, generate_all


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
