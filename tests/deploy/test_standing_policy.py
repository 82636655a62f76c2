"""The standing policy: a real ONNX model through the contract, holding the default pose, stable in closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from g1stack.contract import ObsBuilder, ObsInputs, RobotSpec, g1_robot_spec, policy_spec_from_metadata
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.deploy.safety import SafetyConfig, SafetyLayer
from g1stack.deploy.standing_policy import (
    DEFAULT_STANDING_GAIN,
    OPSET,
    STANDING_OBS_TERMS,
    build_standing_policy,
    standing_policy_spec,
)
from g1stack.hw_drivers.plant import JointSpacePlant
from g1stack.hw_drivers.types import JointLimits, RobotState

IMU_BACKEND = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})


@pytest.fixture(scope="module")
def g1() -> RobotSpec:
    return g1_robot_spec("g1_29dof")


def _inputs(robot: RobotSpec, q: np.ndarray, last_action: np.ndarray | None = None) -> ObsInputs:
    n = robot.num_joints
    return ObsInputs(
        joint_pos=q[None, :],
        joint_vel=np.zeros((1, n)),
        base_quat_wxyz=np.array([[1.0, 0.0, 0.0, 0.0]]),
        base_ang_vel=np.zeros((1, 3)),
        last_action=np.zeros((1, n), dtype=np.float32) if last_action is None else last_action,
    )


def test_the_model_is_a_plain_onnx_graph_carrying_its_spec(g1: RobotSpec, tmp_path: Path) -> None:
    path = tmp_path / "standing.onnx"
    spec = build_standing_policy(g1, path)
    model = onnx.load(path)
    onnx.checker.check_model(model)
    assert model.opset_import[0].version == OPSET >= 17
    assert {node.op_type for node in model.graph.node} <= {"Constant", "MatMul", "Mul", "Identity"}
    (inp,), (out,) = model.graph.input, model.graph.output
    assert inp.name == "obs" and out.name == "actions"
    assert inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    assert [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim] == ["batch", spec.obs.dim]
    assert [d.dim_param or d.dim_value for d in out.type.tensor_type.shape.dim] == ["batch", 29]
    props = {p.key: p.value for p in model.metadata_props}
    assert policy_spec_from_metadata(props) == spec
    assert spec.obs.term_names == STANDING_OBS_TERMS
    assert spec.obs.dim == 3 + 3 + 29 + 29 + 29
    assert spec.extra == {"policy": "standing", "gain": DEFAULT_STANDING_GAIN}
    assert not list(tmp_path.glob("*.tmp"))  # written then renamed


def test_actions_are_zero_at_the_default_pose_and_correct_an_error(g1: RobotSpec, tmp_path: Path) -> None:
    path = tmp_path / "standing.onnx"
    spec = build_standing_policy(g1, path, gain=0.25)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    builder = ObsBuilder.from_policy(spec, 1)

    (a,) = session.run(None, {"obs": builder.compute(_inputs(g1, g1.default_pos.copy()))})
    assert np.array_equal(a, np.zeros((1, 29), dtype=np.float32))

    # Left knee (index 3) 0.1 rad beyond its default 0.669: a = −0.25·0.1 / scale, so the target is
    # 0.669 − 0.25·0.1 = 0.644 rad (stiffer hold: kp·(q* − q) = −1.25·kp·0.1).
    q = g1.default_pos.copy()
    q[3] += 0.1
    (a,) = session.run(None, {"obs": builder.compute(_inputs(g1, q))})
    target = spec.action.decode(a)[0]
    assert target[3] == pytest.approx(0.669 - 0.025, abs=1e-6)
    others = np.delete(np.arange(29), 3)
    assert np.allclose(target[others], g1.default_pos[others], atol=1e-7)


def test_gain_zero_is_the_pure_default_pose_hold(g1: RobotSpec, tmp_path: Path) -> None:
    path = tmp_path / "standing.onnx"
    spec = build_standing_policy(g1, path, gain=0.0)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    q = g1.default_pos + 0.3
    (a,) = session.run(None, {"obs": ObsBuilder.from_policy(spec, 1).compute(_inputs(g1, q))})
    assert not np.any(a)


def test_a_legs_only_standing_policy_drives_only_the_legs(g1: RobotSpec, tmp_path: Path) -> None:
    legs = g1.joint_names[:12]
    spec = build_standing_policy(g1, tmp_path / "legs.onnx", action_joint_names=legs)
    assert spec.action.joint_names == legs
    assert spec.obs.term("last_action").size == 12
    assert spec.robot.joint_names == g1.joint_names  # the observation still reads every joint


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gain": 0.5}, "gain must be in"),
        ({"gain": float("nan")}, "gain must be in"),
        ({"gain": -0.1}, "gain must be in"),
        ({"obs_terms": ("joint_vel", "last_action")}, "needs the joint_pos_rel"),
    ],
)
def test_unstable_or_blind_configurations_are_refused(g1: RobotSpec, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        standing_policy_spec(g1, **kwargs)


@pytest.mark.parametrize("inertia_factor", [1.0, 10.0, 100.0])
def test_closed_loop_on_simulated_joints_returns_to_the_default_pose(
    g1: RobotSpec, tmp_path: Path, inertia_factor: float
) -> None:
    # Every joint an independent shaft: armature × factor (the bare rotor up to a heavy link), hardware kp/kd,
    # effort limits, 50 Hz policy over 4 physics steps of 5 ms, through the runtime and the safety filter.
    path = tmp_path / "standing.onnx"
    build_standing_policy(g1, path)
    runtime = PolicyRuntime.load(
        path, backend_joint_names=g1.joint_names, backend_provides=IMU_BACKEND, robot=g1, control_dt=0.02
    )
    safety = SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(g1), g1)
    q0 = np.clip(g1.default_pos + 0.15, g1.soft_lower, g1.soft_upper)
    plant = JointSpacePlant(
        g1.joint_names, inertia=g1.armature * inertia_factor, effort=g1.effort, friction=0.01, dt=0.005, q0=q0
    )
    idx = plant.joint_index(g1.joint_names)
    state = RobotState.allocate(g1.joint_names, has_imu=True)
    errors = []
    for tick in range(150):  # 3 s
        state.q[:], state.dq[:], _ = plant.read_joints(idx)
        state.seq, state.timestamp, state.healthy = tick + 1, float(tick), True
        cmd = runtime.step(state)
        verdict = safety.check(state, runtime.obs, runtime.raw_action, now=float(tick))
        assert verdict.ok, verdict
        out = safety.filter(cmd, state)
        plant.set_motor_command(idx, out.q, out.dq, out.kp, out.kd, out.tau)
        plant.step(4)
        errors.append(float(np.max(np.abs(state.q - g1.default_pos))))
    assert errors[0] == pytest.approx(0.15, abs=1e-9)
    assert errors[-1] < 1e-3
    # Decays without growing oscillation: each later second's peak error is below the one before.
    peaks = [max(errors[i : i + 50]) for i in (0, 50, 100)]
    assert peaks[0] > peaks[1] > peaks[2]
