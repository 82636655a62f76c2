"""mjlab- and BeyondMimic-format tracking exports (torso anchor, the clip behind a time_step input; BeyondMimic's in
Isaac Lab's joint order), imported with ``--from mjlab`` / ``--from beyondmimic`` and run by g1stack's deploy
runtime, act bit for bit as an independent mjlab-style observation builder says they must.

The builder is written here from mjlab 1.6's tracking task (tracking_env_cfg.py actor terms; mdp/observations.py
motion_anchor_ori_b: the first two columns of R(q_robot_anchor⁻¹ ⊗ q_ref_anchor), row by row, with
subtract_frame_transforms and matrix_from_quat; observation_manager.py: clip, then scale, history per term oldest
first) and motion_tracking_controller's time step rule. It takes the torso orientation from MuJoCo's own forward
kinematics and its quaternion products from MuJoCo's ``mju_*`` functions, so nothing of g1stack's observation code
is shared. The round trip through ``policy declare`` and ``--from yaml``, and ``g1stack eval --sim2sim`` on such a
policy, are checked here too."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime as ort
import pytest
import yaml

from g1stack.contract import g1_robot_spec
from g1stack.contract.declared_contract import declare_from_policy_spec, declared_contract_to_mapping
from g1stack.deploy.importers.pipeline import import_policy
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.hw_drivers.types import RobotState
from g1stack.presets import resolve_preset
from g1stack.sim.g1_model import build_g1_model

ROBOT = g1_robot_spec("g1_29dof")
NAMES = ROBOT.joint_names
INF = float("inf")
TERMS = [  # mjlab's Wo-State-Estimation actor, with a history, a scale and a clip to exercise the metadata
    ("command", 58, 1.0, (-INF, INF), 0),
    ("motion_anchor_ori_b", 6, 1.0, (-INF, INF), 0),
    ("base_ang_vel", 3, 0.25, (-1.0, 1.0), 0),
    ("joint_pos", 29, 1.0, (-INF, INF), 3),
    ("joint_vel", 29, 0.05, (-INF, INF), 0),
    ("actions", 29, 1.0, (-INF, INF), 0),
]
BEYONDMIMIC_TERMS = [(name, width, 1.0, (-INF, INF), 0) for name, width, *_ in TERMS]  # its task sets none
ISAAC_LAB_ORDER = tuple(NAMES[i] for i in np.random.default_rng(2).permutation(29))  # not the SDK's
FRAMES = 40


def _yaw(q: np.ndarray) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class MjlabTrackingReference:
    """mjlab's tracking actor observation and action rule for one robot, as its deploy side computes them."""

    def __init__(
        self,
        onnx_path: Path,
        clip: dict[str, np.ndarray],
        default: np.ndarray,
        scale: np.ndarray,
        order: tuple[str, ...],
        processing: list[tuple[float, float, int]],
    ) -> None:
        self.session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
        self.model = build_g1_model(ROBOT)
        self.data = mujoco.MjData(self.model)
        self.torso = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
        self.clip, self.default, self.scale = clip, default, scale
        self.index = np.array([NAMES.index(n) for n in order])  # policy column i reads SDK joint index[i]
        self.processing = processing  # (scale, clip bound or inf, history) for base_ang_vel, joint_pos, joint_vel
        self.last = np.zeros(29, dtype=np.float32)
        self.history: list[np.ndarray] = []
        self.k = 0

    def _torso_quat(self, s: RobotState) -> np.ndarray:
        self.data.qpos[3:7] = s.imu_quat
        self.data.qpos[7:] = s.q  # the model's joints are in SDK order, the state's too
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.xquat[self.torso].copy()

    def reset(self, s: RobotState) -> None:
        # Heading: turn the reference about world z so its first anchor yaw is the robot's torso yaw.
        delta = _yaw(self._torso_quat(s)) - _yaw(self.clip["body_quat_w"][0, 7].astype(np.float64))
        self.align = np.array([math.cos(delta / 2), 0.0, 0.0, math.sin(delta / 2)])
        self.history, self.k = [], 0
        self.last[:] = 0.0

    def step(self, s: RobotState) -> tuple[np.ndarray, np.ndarray]:
        row = min(self.k, FRAMES - 1)
        ref_quat = np.zeros(4)
        mujoco.mju_mulQuat(ref_quat, self.align, self.clip["body_quat_w"][row, 7].astype(np.float64))
        # subtract_frame_transforms: quat_inv(q_robot) ⊗ q_ref, quat_inv = conjugate / |q|²; then matrix_from_quat
        # with its 2/|q|² (neither quaternion is exactly unit: float32 clip, float32-like IMU).
        conj, rel = np.zeros(4), np.zeros(4)
        robot = self._torso_quat(s)
        mujoco.mju_negQuat(conj, robot)
        mujoco.mju_mulQuat(rel, conj / np.dot(robot, robot), ref_quat)
        r, i, j, k = rel
        two_s = 2.0 / np.dot(rel, rel)
        mat = np.array([
            [1 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r)],
            [two_s * (i * j + k * r), 1 - two_s * (i * i + k * k), two_s * (j * k - i * r)],
            [two_s * (i * k - j * r), two_s * (j * k + i * r), 1 - two_s * (i * i + j * j)],
        ])  # fmt: skip
        (gyro_scale, gyro_clip, _), (_, _, frames), (vel_scale, _, _) = self.processing
        joint_pos = s.q[self.index] - self.default
        if not self.history:
            self.history = [joint_pos] * frames  # the circular buffer starts full of the first frame
        self.history = [*self.history[1:], joint_pos]
        parts = [
            self.clip["joint_pos"][row].astype(np.float64),
            self.clip["joint_vel"][row].astype(np.float64),
            mat[:, :2].reshape(6),
            np.clip(s.imu_gyro, -gyro_clip, gyro_clip) * gyro_scale,
            *self.history,
            s.dq[self.index] * vel_scale,
            self.last.astype(np.float64),
        ]
        obs = np.concatenate(parts).astype(np.float32)[None]
        time_step = np.full((1, 1), self.k + 1, dtype=np.float32)  # one step ahead of the observation's reference
        action = self.session.run(["actions"], {"obs": obs, "time_step": time_step})[0][0]
        self.last = action.copy()
        self.k += 1
        return obs[0], action


def _states(rng: np.random.Generator, ticks: int) -> list[RobotState]:
    out, q = [], np.asarray(ROBOT.default_pos) + rng.uniform(-0.2, 0.2, 29)
    yaw = 1.3  # rad: the robot faces away from the clip's start heading
    for _ in range(ticks):
        q = q + rng.normal(0.0, 0.02, 29)
        yaw += rng.normal(0.0, 0.02)
        roll, pitch = rng.normal(0.0, 0.05, 2)
        s = RobotState.allocate(NAMES, has_imu=True)
        s.healthy, s.seq, s.timestamp = True, 1, 0.0
        s.q[:], s.dq[:] = q, rng.normal(0.0, 1.0, 29)
        cy, sy, cr, sr, cp, sp = (f(a / 2) for a in (yaw, roll, pitch) for f in (math.cos, math.sin))
        # yaw ⊗ roll ⊗ pitch, (w, x, y, z)
        s.imu_quat[:] = (
            cy * cr * cp - sy * sr * sp, cy * sr * cp - sy * cr * sp, cy * cr * sp + sy * sr * cp,
            sy * cr * cp + cy * sr * sp,
        )  # fmt: skip
        s.imu_gyro[:] = rng.normal(0.0, 1.0, 3)  # beyond the ±1 clip now and then
        out.append(s)
    return out


@pytest.mark.parametrize("stack", ["mjlab", "beyondmimic"])
def test_a_tracking_export_acts_bit_for_bit_as_its_stack_says(mjlab_export, tmp_path: Path, stack: str) -> None:
    # mjlab: the SDK joint order, per-term scale, clip and history in the metadata; BeyondMimic: Isaac Lab's joint
    # order, the terms' processing declared by the shipped contract (none).
    order, terms = (NAMES, TERMS) if stack == "mjlab" else (ISAAC_LAB_ORDER, BEYONDMIMIC_TERMS)
    index = [NAMES.index(n) for n in order]

    def figure(values) -> list[float]:
        return [round(float(values[i]), 3) for i in index]

    source, clip = mjlab_export(
        tmp_path / "policy.onnx", obs_terms=terms, joint_names=order, default_pos=figure(ROBOT.default_pos),
        kp=figure(ROBOT.kp), kd=figure(ROBOT.kd), action_scale=figure(ROBOT.action_scale), frames=FRAMES,
        stack=stack,
    )  # fmt: skip
    name = "mjlab_g1_tracking" if stack == "mjlab" else "beyondmimic_g1_tracking"
    contract = yaml.safe_load(resolve_preset("contracts", name).read_text())
    result = import_policy(source, stack=stack, contract=contract, out=tmp_path / "imported.onnx")
    provides = {"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"}
    runtime = PolicyRuntime.load(
        result.path, backend_joint_names=NAMES, backend_provides=provides, robot=ROBOT, control_dt=0.02
    )
    # Training's action scale is 0.25·effort/kp at full precision; the export's 3 decimals are restored to it.
    scale = (0.25 * np.asarray(ROBOT.effort) / np.asarray(ROBOT.kp))[index]
    default = np.asarray(figure(ROBOT.default_pos))
    processing = [(t[2], t[3][1], max(1, t[4])) for t in terms if t[0] in ("base_ang_vel", "joint_pos", "joint_vel")]
    reference = MjlabTrackingReference(source, clip, default, scale, order, processing)
    states = _states(np.random.default_rng(11), FRAMES + 15)  # past the clip's end: the last frame holds
    runtime.reset(states[0])
    reference.reset(states[0])
    for k, s in enumerate(states):
        cmd = runtime.step(s)
        obs, action = reference.step(s)
        assert np.array_equal(runtime.obs[0], obs), (
            f"tick {k}: observations differ at {np.flatnonzero(runtime.obs[0] != obs)}"
        )
        assert np.array_equal(runtime.raw_action[0], action), f"tick {k}"
        np.testing.assert_allclose(cmd.q[index], default + scale * action.astype(np.float64), rtol=0, atol=1e-12)
    assert runtime.motion_finished

    # Round trip: the imported policy's own declaration, imported back through the YAML path, is the same policy.
    declared = declared_contract_to_mapping(declare_from_policy_spec(result.spec, source=stack))
    again = import_policy(source, stack="yaml", contract=declared, out=tmp_path / "again.onnx")
    assert again.spec.onnx_reference == result.spec.onnx_reference and again.spec.obs == result.spec.obs
    assert again.spec.action == result.spec.action and again.spec.robot == result.spec.robot
    twin = PolicyRuntime.load(
        again.path, backend_joint_names=NAMES, backend_provides=provides, robot=ROBOT, control_dt=0.02
    )
    runtime.reset(states[0])
    twin.reset(states[0])
    for s in states[:10]:
        runtime.step(s)
        twin.step(s)
        assert np.array_equal(runtime.raw_action, twin.raw_action)


def test_g1stack_eval_runs_a_graph_reference_policy_through_the_daemon(mjlab_export, tmp_path: Path, capsys) -> None:
    import json

    from g1stack.cli import main

    source, _ = mjlab_export(
        tmp_path / "policy.onnx", obs_terms=BEYONDMIMIC_TERMS, joint_names=NAMES,
        default_pos=[round(v, 3) for v in ROBOT.default_pos], kp=[round(v, 3) for v in ROBOT.kp],
        kd=[round(v, 3) for v in ROBOT.kd], action_scale=[round(v, 3) for v in ROBOT.action_scale], frames=FRAMES,
    )  # fmt: skip
    contract = yaml.safe_load(resolve_preset("contracts", "mjlab_g1_tracking").read_text())
    policy = import_policy(source, stack="mjlab", contract=contract, out=tmp_path / "imported.onnx").path
    assert main(["eval", "--policy", str(policy), "--out", str(tmp_path / "eval")]) == 2
    assert "evaluate it through the deploy daemon with --sim2sim" in capsys.readouterr().err
    # An untrained network: it falls (exit 1), and the report still says how far it got against the graph's clip.
    status = main(["eval", "--policy", str(policy), "--sim2sim", "--duration", "2", "--out", str(tmp_path / "eval")])
    report = json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert status == (0 if report["sim2sim"]["ok"] else 1)
    assert report["sim2sim"]["motion_rms_error_rad"] > 0.0 and report["sim2sim"]["max_tilt_deg"] >= 0.0
    assert "joint error to the reference rms" in capsys.readouterr().out
