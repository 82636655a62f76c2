"""Policies built without training, through the same contract and ONNX path a trained policy takes.

``build_standing_policy`` writes a real ONNX model that holds the robot's default pose: the daemon's tests and the demo
run it until trained policies exist. Its action is a proportional correction towards the default pose,

    a_j = −gain · joint_pos_rel_j / action_scale_j      →      q*_j = default_j + action_scale_j · a_j
                                                                  = default_j − gain · (q_j − default_j)

so a zero error gives a zero action (q* = default pose), and with the joint PD loop (τ = kp·(q* − q) − kd·dq)
the static stiffness about the default pose becomes kp·(1 + gain): gravity sag shrinks by 1/(1 + gain).

Why the default gain 0.25 is stable: the correction is a proportional term delayed by up to one policy period (a
zero-order hold at 50 Hz). If the joint's step response reaches s(T) of a target step after T = 20 ms, the error
per period is multiplied by about 1 − s(T)·(1 + gain); stability needs s(T)·(1 + gain) < 2. The G1's PD loops are
tuned over-damped (ζ = 2, s(T) ≤ 1), and even a lightly damped joint with a heavy link (overshoot up to 50 %,
s(T) ≤ 1.5) stays stable for gain < 1/3. ``tests/deploy/test_standing_policy.py`` closes the loop on simulated
joints from the bare armature up to 100× heavier and checks the error decays.

``write_linear_policy`` and ``write_mlp_policy`` write other models for a given PolicySpec (tracking policies for
the runtime tests, a BeyondMimic-sized MLP for the benchmark, NaN- or huge-action policies for fault tests).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from g1stack.contract.metadata import policy_spec_to_metadata
from g1stack.contract.obs_terms import term_spec
from g1stack.contract.policy_spec import ActionSpec, ObsSpec, PolicySpec, RobotContract
from g1stack.contract.robot_spec import RobotSpec
from g1stack.version import __version__

OPSET = 17
"""ONNX opset of the models written here."""
IR_VERSION = 8
"""ONNX IR version: readable by every onnxruntime g1stack supports (>= 1.18)."""

STANDING_OBS_TERMS: tuple[str, ...] = ("base_ang_vel", "projected_gravity", "joint_pos_rel", "joint_vel", "last_action")
"""Observation of the standing policy: the usual proprioceptive actor terms (only joint_pos_rel has a weight)."""

DEFAULT_STANDING_GAIN = 0.25
"""Proportional correction gain of the standing policy, dimensionless (see the module docstring)."""


def standing_policy_spec(
    robot: RobotSpec,
    *,
    control_dt: float = 0.02,
    physics_dt: float = 0.005,
    gain: float = DEFAULT_STANDING_GAIN,
    obs_terms: Sequence[str] = STANDING_OBS_TERMS,
    action_joint_names: Sequence[str] | None = None,
) -> PolicySpec:
    """The PolicySpec of the standing policy for ``robot`` (actions about the default pose, robot gains).

    ``action_joint_names``: the joints the policy drives (default: all, canonical order); the others are held at the
    default pose by the runtime. ``obs_terms`` must include ``joint_pos_rel``.
    """
    if "joint_pos_rel" not in obs_terms:
        raise ValueError(f"the standing policy needs the joint_pos_rel observation term, got {list(obs_terms)}")
    if not (np.isfinite(gain) and 0.0 <= gain < 1.0 / 3.0):
        raise ValueError(f"gain must be in [0, 1/3) for a stable hold (see the module docstring), got {gain!r}")
    n = robot.num_joints
    actions = tuple(robot.joint_names if action_joint_names is None else action_joint_names)
    obs = ObsSpec(tuple(term_spec(name, num_joints=n, num_actions=len(actions)) for name in obs_terms))
    return PolicySpec(
        robot=RobotContract.from_robot_spec(robot),
        obs=obs,
        action=ActionSpec.from_robot_spec(robot, actions),
        control_dt=control_dt,
        physics_dt=physics_dt,
        g1stack_version=__version__,
        extra={"policy": "standing", "gain": float(gain)},
    )


def standing_policy_weight(spec: PolicySpec, gain: float) -> np.ndarray:
    """The linear map obs → action of the standing policy. Shape: ``(obs.dim, num_actions)``, float64.

    Column j reads the (newest) joint_pos_rel entry of action joint j, undoes the term's scale, and multiplies by
    ``−gain / action_scale_j``.
    """
    term = spec.obs.term("joint_pos_rel")
    newest = next(s for s in spec.obs.layout() if s.term == "joint_pos_rel" and s.age == 0)
    term_scale = term.scale_array()
    weight = np.zeros((spec.obs.dim, spec.action.num_actions))
    for j, name in enumerate(spec.action.joint_names):
        k = spec.robot.joint_names.index(name)
        weight[newest.start + k, j] = -gain / (term_scale[k] * spec.action.scale[j])
    return weight


def build_standing_policy(
    robot: RobotSpec,
    path: str | Path,
    *,
    control_dt: float = 0.02,
    physics_dt: float = 0.005,
    gain: float = DEFAULT_STANDING_GAIN,
    obs_terms: Sequence[str] = STANDING_OBS_TERMS,
    action_joint_names: Sequence[str] | None = None,
) -> PolicySpec:
    """Write the standing policy for ``robot`` to ``path`` (ONNX with its PolicySpec) and return the spec.

    Graph: ``obs (batch, D) float32 → MatMul(selection) → Mul(−gain / action_scale) → actions (batch, A)``.
    """
    spec = standing_policy_spec(
        robot,
        control_dt=control_dt,
        physics_dt=physics_dt,
        gain=gain,
        obs_terms=obs_terms,
        action_joint_names=action_joint_names,
    )
    weight = standing_policy_weight(spec, gain)
    # Split into a 0/1 selection (MatMul) and a per-action gain (Mul), so the graph reads as the formula above.
    select = (weight != 0.0).astype(np.float64)
    per_action = weight.sum(axis=0)
    write_linear_policy(spec, path, select, gain=per_action, name="g1stack_standing_policy")
    return spec


# -- generic writers -----------------------------------------------------------------------------------------------


def _const(name: str, value: np.ndarray) -> onnx.NodeProto:
    return helper.make_node("Constant", [], [name], name=name, value=numpy_helper.from_array(value, name))


def _finish(spec: PolicySpec, nodes: list[onnx.NodeProto], path: str | Path, name: str, doc: str) -> Path:
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(spec.onnx_input_name, TensorProto.FLOAT, ["batch", spec.obs.dim])],
        [helper.make_tensor_value_info(spec.onnx_output_name, TensorProto.FLOAT, ["batch", spec.action.num_actions])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="g1stack")
    model.ir_version = IR_VERSION
    model.producer_version = __version__
    model.doc_string = doc
    for key, value in policy_spec_to_metadata(spec).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    # Write then rename: a daemon watching the folder never sees a half-written model.
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_bytes(model.SerializeToString())
    os.replace(tmp, out)
    return out


def write_linear_policy(
    spec: PolicySpec,
    path: str | Path,
    weight: np.ndarray,
    *,
    gain: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    name: str = "g1stack_linear_policy",
) -> Path:
    """Write ``actions = ((obs @ weight) · gain) + bias`` with ``spec`` in the metadata; returns the path.

    Shapes: weight ``(obs.dim, num_actions)``; gain and bias ``(num_actions,)`` (each optional). Values are stored
    as float32 (NaN and infinities included, for fault tests).
    """
    d, a = spec.obs.dim, spec.action.num_actions
    weight = np.asarray(weight, dtype=np.float32)
    if weight.shape != (d, a):
        raise ValueError(f"weight has shape {weight.shape}, expected ({d}, {a})")
    nodes = [_const("weight", weight), helper.make_node("MatMul", [spec.onnx_input_name, "weight"], ["linear"])]
    last = "linear"
    for label, op, value in (("gain", "Mul", gain), ("bias", "Add", bias)):
        if value is None:
            continue
        value = np.asarray(value, dtype=np.float32)
        if value.shape != (a,):
            raise ValueError(f"{label} has shape {value.shape}, expected ({a},)")
        nodes += [_const(label, value), helper.make_node(op, [last, label], [f"{label}_out"])]
        last = f"{label}_out"
    nodes.append(helper.make_node("Identity", [last], [spec.onnx_output_name]))
    return _finish(spec, nodes, path, name, "linear policy written by g1stack.deploy.standing_policy")


def write_mlp_policy(
    spec: PolicySpec,
    path: str | Path,
    *,
    hidden: Sequence[int] = (512, 256, 128),
    seed: int = 0,
    output_std: float = 0.1,
) -> Path:
    """Write a random-weight MLP with ELU activations (the BeyondMimic actor's shape) for ``spec``; returns the path.

    For benchmarks and fault tests, not for driving a robot: the weights are random. Hidden layers use Gemm + Elu with
    1/√fan_in weights; the output layer's weights are scaled so actions have a standard deviation of about
    ``output_std`` (action units) for unit-variance observations.
    """
    rng = np.random.default_rng(seed)
    nodes: list[onnx.NodeProto] = []
    prev, width = spec.onnx_input_name, spec.obs.dim
    sizes = (*hidden, spec.action.num_actions)
    for i, size in enumerate(sizes):
        scale = (output_std if i == len(hidden) else 1.0) / np.sqrt(width)
        w = (rng.standard_normal((width, size)) * scale).astype(np.float32)
        b = np.zeros(size, dtype=np.float32)
        nodes += [_const(f"w{i}", w), _const(f"b{i}", b), helper.make_node("Gemm", [prev, f"w{i}", f"b{i}"], [f"z{i}"])]
        if i < len(hidden):
            nodes.append(helper.make_node("Elu", [f"z{i}"], [f"h{i}"]))
            prev = f"h{i}"
        width = size
    nodes.append(helper.make_node("Identity", [f"z{len(hidden)}"], [spec.onnx_output_name]))
    doc = "random-weight MLP written by g1stack.deploy.standing_policy"
    return _finish(spec, nodes, path, "g1stack_mlp_policy", doc)
