"""Fixtures for both test trees (tests/ and sim_tests/)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import ClassVar

import pytest

ROOT = Path(__file__).resolve().parent
MOCAP_DIRS = (
    os.environ.get("G1STACK_CMU_DIR", ""),
    str(ROOT.parent / "shared" / "data" / "mocap" / "cmu"),  # ../shared beside the checkout
    "/work/shared/data/mocap/cmu",  # the workplace's shared folder, for a clone made elsewhere
)
"""Where the CMU BVH clips (131_01_walk.bvh, 131_03_hop.bvh) are looked for, first hit wins; $G1STACK_CMU_DIR first."""


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    """The folder of the CMU clips; the test is skipped (saying where it looked) when none holds them."""
    for folder in MOCAP_DIRS:
        if folder and (Path(folder) / "131_01_walk.bvh").is_file():
            return Path(folder)
    pytest.skip(f"the CMU clips are not here: looked in {[f for f in MOCAP_DIRS if f]}; set $G1STACK_CMU_DIR")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked ``dds`` are skipped where cyclonedds is not installed, with the install's reason (the one line
    `make install` wrote, or how to build it): the rest of the suite runs."""
    from g1stack.hw_drivers.registry import unavailable_reason

    reason = unavailable_reason("unitree_dds")
    if reason is None:
        return
    skip = pytest.mark.skip(reason=reason)
    for item in items:
        if item.get_closest_marker("dds") is not None:
            item.add_marker(skip)


class HolosomaReference:
    """An independent holosoma-style locomotion observation builder and action rule, written from holosoma_inference
    (policies/base.py, locomotion.py; config_values loco_g1_29dof): the terms sorted by name, each × its scale and
    cast to float32, the gait phase advanced then held at π while standing, q* = default + 0.25 · clip(a, ±100).
    The importer tests run it beside g1stack's runtime and demand bit-identical observations and actions."""

    SCALES: ClassVar[dict[str, float]] = {
        "actions": 1.0,
        "base_ang_vel": 0.25,
        "command_ang_vel": 1.0,
        "command_lin_vel": 1.0,
        "cos_phase": 1.0,
        "dof_pos": 1.0,
        "dof_vel": 0.05,
        "projected_gravity": 1.0,
        "sin_phase": 1.0,
    }
    """holosoma's loco_g1_29dof obs_scales."""

    def __init__(self, onnx_path: Path, default_pos) -> None:
        import numpy as np
        import onnxruntime as ort

        self.np = np
        self.session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
        self.phase = np.array([0.0, np.pi])
        self.standing = False
        self.last = np.zeros(29, dtype=np.float32)
        self.default = np.array(default_pos, dtype=np.float64)

    def _gravity(self, q):
        np = self.np
        v = np.array([0.0, 0.0, -1.0])
        w, qv = q[0], q[1:]
        return v * (2.0 * w * w - 1.0) - np.cross(qv, v) * w * 2.0 + qv * np.dot(qv, v) * 2.0

    def step(self, q, dq, quat, gyro, cmd):
        """One tick: ``(obs (100,) float32, raw action (29,), joint targets (29,) rad)``."""
        np = self.np
        self.phase = np.fmod(self.phase + 2 * np.pi / (50 * 1.0) + np.pi, 2 * np.pi) - np.pi
        if np.linalg.norm(cmd[:2]) < 0.01 and np.linalg.norm(cmd[2:]) < 0.01:
            self.phase[:] = np.pi
            self.standing = True
        elif self.standing:
            self.phase = np.array([0.0, np.pi])
            self.standing = False
        terms = {
            "actions": self.last, "base_ang_vel": gyro, "command_ang_vel": cmd[2:3], "command_lin_vel": cmd[:2],
            "cos_phase": np.cos(self.phase), "dof_pos": q - self.default, "dof_vel": dq,
            "projected_gravity": self._gravity(quat), "sin_phase": np.sin(self.phase),
        }  # fmt: skip
        scaled = [(np.asarray(terms[n]) * self.SCALES[n]).astype(np.float32).ravel() for n in sorted(terms)]
        obs = np.concatenate(scaled)
        (action,) = self.session.run(None, {self.session.get_inputs()[0].name: obs[None]})
        action = np.clip(action[0], -100, 100)
        self.last = action.copy()
        return obs, action, self.default + 0.25 * action.astype(np.float64)


@pytest.fixture
def holosoma_reference() -> type[HolosomaReference]:
    """The HolosomaReference class (build it with the ONNX path and the default pose)."""
    return HolosomaReference
