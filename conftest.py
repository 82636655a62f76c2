"""Fixtures for both test trees (tests/ and sim_tests/)."""

from __future__ import annotations

import os
import warnings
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


MJLAB_BODIES = (
    "pelvis", "left_hip_roll_link", "left_knee_link", "left_ankle_roll_link", "right_hip_roll_link",
    "right_knee_link", "right_ankle_roll_link", "torso_link", "left_shoulder_roll_link", "left_elbow_link",
    "left_wrist_yaw_link", "right_shoulder_roll_link", "right_elbow_link", "right_wrist_yaw_link",
)  # fmt: skip
"""The 14 tracked bodies of mjlab's and BeyondMimic's G1 tracking task, in their order (anchor: torso_link)."""


def _mjlab_csv(values, decimals: int = 3) -> str:
    """A list as mjlab's exporter writes it: numbers with ``decimals`` decimals, sub-lists joined by ``;``."""

    def one(v) -> str:
        return f"{v:.{decimals}f}" if isinstance(v, int | float) else str(v)

    return ",".join(";".join(map(one, v)) if isinstance(v, list | tuple) else one(v) for v in values)


def make_mjlab_export(
    path: Path,
    *,
    obs_terms: list[tuple[str, int, object, object, int]],
    joint_names: tuple[str, ...],
    default_pos,
    kp,
    kd,
    action_scale,
    command: str = "motion",
    stack: str = "mjlab",
    frames: int = 40,
    seed: int = 0,
):
    """A tiny torch actor exported the way mjlab/BeyondMimic export theirs: ``obs`` (+ ``time_step`` for a motion
    command) → ``actions`` (+ the clip's joint_pos, joint_vel, body_pos_w, body_quat_w, body_lin_vel_w,
    body_ang_vel_w at the clamped step), opset 18, with their CSV metadata. ``obs_terms``: (name, width, scale,
    (min, max) clip, history_length) per actor term, in order (mjlab's metadata; BeyondMimic's omits all but the
    names). Returns ``(path, clip)``: clip holds the baked arrays (joint order = ``joint_names``)."""
    import numpy as np
    import onnx
    import torch

    rng = np.random.default_rng(seed)
    j, b = len(joint_names), len(MJLAB_BODIES)
    obs_dim = sum(width * max(1, hist) for _, width, _, _, hist in obs_terms)
    t = np.arange(frames)[:, None] * 0.02
    clip = {
        "joint_pos": np.asarray(default_pos)[None] + 0.3 * np.sin(2.0 * t + rng.uniform(0, 6, j)),
        "joint_vel": 0.6 * np.cos(2.0 * t + rng.uniform(0, 6, j)),
        "body_pos_w": rng.standard_normal((frames, b, 3)) * 0.1 + np.array([0.2, -0.1, 0.8]),
        "body_lin_vel_w": rng.standard_normal((frames, b, 3)),
        "body_ang_vel_w": rng.standard_normal((frames, b, 3)),
    }
    yaw = 0.7 + 0.5 * t[:, :, None] + rng.uniform(-0.2, 0.2, (1, b, 1))  # rad, turning left
    tilt = 0.1 * np.sin(3.0 * t)[:, :, None]
    quat = np.concatenate(
        [
            np.cos(yaw / 2) * np.cos(tilt / 2),
            np.cos(yaw / 2) * np.sin(tilt / 2),
            np.sin(yaw / 2) * np.sin(tilt / 2),
            np.sin(yaw / 2) * np.cos(tilt / 2),
        ],
        axis=2,
    )  # fmt: skip  (w, x, y, z): yaw about z, then a small roll
    clip["body_quat_w"] = quat / np.linalg.norm(quat, axis=2, keepdims=True)
    clip = {k: v.astype(np.float32) for k, v in clip.items()}
    torch.manual_seed(seed)
    actor = torch.nn.Sequential(torch.nn.Linear(obs_dim, 64), torch.nn.ELU(), torch.nn.Linear(64, j))
    tracking = command == "motion"
    reference_keys = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")

    class Motion(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor = actor
            for k, v in clip.items():
                self.register_buffer(k, torch.from_numpy(v))

        def forward(self, obs, time_step):
            step = torch.clamp(time_step.long().squeeze(-1), max=frames - 1)
            return (self.actor(obs), *(getattr(self, k)[step] for k in reference_keys))

    outputs = ["actions", *reference_keys]
    # The exporters' own path (torch.onnx's TorchScript exporter, dynamo=False) warns that it is deprecated.
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        if tracking:
            example = (torch.zeros(1, obs_dim), torch.zeros(1, 1))
            torch.onnx.export(
                Motion().eval(), example, str(path), opset_version=18, input_names=["obs", "time_step"],
                output_names=outputs, dynamo=False,
            )  # fmt: skip
        else:
            torch.onnx.export(
                actor.eval(), (torch.zeros(1, obs_dim),), str(path), opset_version=18, input_names=["obs"],
                output_names=["actions"], dynamo=False,
            )  # fmt: skip
    model = onnx.load(str(path))
    meta = {
        "run_path": "local",
        "joint_names": _mjlab_csv(joint_names),
        "joint_stiffness": _mjlab_csv(kp),
        "joint_damping": _mjlab_csv(kd),
        "default_joint_pos": _mjlab_csv(default_pos),
        "command_names": command,
        "observation_names": _mjlab_csv([name for name, *_ in obs_terms]),
        "action_scale": _mjlab_csv(action_scale) if isinstance(action_scale, list | tuple) else str(action_scale),
    }
    if stack == "mjlab":
        meta["observation_terms_scale"] = _mjlab_csv([scale for _, _, scale, _, _ in obs_terms])
        meta["observation_terms_clip"] = _mjlab_csv([list(c) for *_, c, _ in obs_terms])
        meta["observation_terms_history_length"] = _mjlab_csv([h for *_, h in obs_terms])
        meta["observation_terms_flatten_history_dim"] = _mjlab_csv(["True"] * len(obs_terms))
    if tracking:
        meta["anchor_body_name"] = "torso_link"
        meta["body_names"] = _mjlab_csv(MJLAB_BODIES)
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))
    return path, clip


@pytest.fixture
def mjlab_export():
    """:func:`make_mjlab_export`: build an mjlab/BeyondMimic-format ONNX export."""
    return make_mjlab_export
