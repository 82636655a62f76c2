"""unitree_rl_lab's policies: ``exported/policy.onnx`` and the ``params/deploy.yaml`` its C++ deploy reads.

unitree_rl_lab (Isaac Lab) writes every convention its deploy needs into deploy.yaml
(``unitree_rl_lab/utils/export_deploy_cfg.py``), and its deploy (``deploy/include/isaaclab/``: ``envs/mdp``,
``manager/``, ``unitree_articulation.h``, ``FSM/State_RLBase.h``) applies them as Isaac Lab's managers do. What each
key means, as those files compute it:

- ``joint_ids_map[i]``: the SDK motor of the policy's joint i (the policy's order is Isaac Lab's, breadth first:
  ``resolve_matching_names(asset joint names, joint_sdk_names, preserve_order=True)``). The deploy reads
  ``q[i] = motor_state[joint_ids_map[i]].q`` and writes joint i's target back to that motor.
- ``stiffness``, ``damping``: one per SDK motor, in **SDK order** (the exporter scatters them through
  joint_ids_map; the deploy sets motor m's kp to ``stiffness[m]``). ``default_joint_pos``: in the policy's order.
- ``step_dt``: ``sim.dt · decimation``, the policy period, s. The simulator step itself is not written.
- ``actions.JointPositionAction``: ``target = raw · scale + offset`` per joint (offset: the default pose when
  trained with ``use_default_offset``), then clamped to ``clip[i] = [lo, hi]`` — after scaling, unlike g1stack's
  action clip. ``last_action`` observes the raw output. rsl_rl's ``clip_actions`` (``params/agent.yaml``) is not in
  deploy.yaml and unitree's deploy ignores it; a run whose agent.yaml beside deploy.yaml sets it is refused.
- ``observations``: the terms in the order the file lists them (the exporter dumps the manager's order unsorted,
  yaml-cpp and PyYAML keep it). Per term: clip to ``[lo, hi]``, then × ``scale`` (one per element), then a
  history of ``history_length`` frames oldest → newest, filled with the current frame on reset, each term's whole
  history before the next term's (Isaac Lab's per-term CircularBuffer, flattened): g1stack's ``term_major``.
  Two group keys are hand-written, never exported: ``use_gym_history: true`` interleaves whole frames instead
  (``frame_major``), ``scale_first: true`` scales before clipping (refused here: a per-element scale before a
  clip is not a term clip then scale).
- the ONNX (Isaac Lab's ``export_policy_as_onnx``): one input ``obs`` (1, D), one output ``actions`` (1, A).

Left to the user's declared contract (``EVIDENCE``): the simulator step, the robot variant and the effort and joint
limits. unitree_rl_lab's C++ computes in float32 and g1stack in float64, so their observations and targets agree to
float32 rounding, not bit for bit (docs/deploy/import.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from g1stack.contract.dataclass_io import FINITE, Range, check_number
from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER, g1_robot_spec
from g1stack.contract.obs_terms import get_term
from g1stack.deploy.errors import PolicyImportError
from g1stack.deploy.importers.onnx_file import SourcePolicy

STACK = "unitree_rl_lab"

TERMS: dict[str, str] = {
    "base_ang_vel": "base_ang_vel",  # root_ang_vel_b: the pelvis IMU's gyroscope on the robot
    "base_lin_vel": "base_lin_vel",  # root_lin_vel_b (unitree's own deploy does not register it)
    "projected_gravity": "projected_gravity",  # R(q_imu)ᵀ (0, 0, −1)
    "velocity_commands": "velocity_command",  # generated_commands("base_velocity"): (vx, vy, wz)
    "keyboard_velocity_commands": "velocity_command",  # the deploy's keyboard version of the same command
    "joint_pos_rel": "joint_pos_rel",  # q − default_joint_pos
    "joint_vel_rel": "joint_vel",  # dq − default joint velocity (0)
    "last_action": "last_action",  # the previous raw network output
}
"""unitree_rl_lab observation term (the deploy.yaml key, which its C++ looks up by name) → g1stack's term."""

UNSUPPORTED: dict[str, str] = {
    "gait_phase": "sin and cos of one clock advanced by step_dt/period; g1stack's gait clock is per foot "
    "(gait_phase_sin/cos) and its phase term follows a reference motion",
    "joint_pos": "absolute joint positions; g1stack observes them relative to the default pose (joint_pos_rel)",
}
"""Terms unitree_rl_lab's deploy knows that no g1stack term computes (refused, with the reason)."""

EVIDENCE: dict[str, str] = {
    "physics_dt": "deploy.yaml has only step_dt = sim.dt · decimation; unitree_rl_lab's G1 velocity task trains at "
    "sim.dt 0.005 s (decimation 4)",
    "robot.variant": "deploy.yaml names no robot; joint_ids_map indexes the G1's SDK motors (29 joints: g1_29dof)",
    "robot.figures_from_variant": "deploy.yaml carries no effort or joint limits",
    "robot.control_figures": "unitree_rl_lab trains with Unitree's gains and default pose (kp 40-200, knees 0.3 rad), "
    "not g1stack's: declare policy",
    "robot.effort": "deploy.yaml carries no effort limits",
    "robot.lower": "deploy.yaml carries no joint limits",
    "robot.upper": "deploy.yaml carries no joint limits",
    "onnx": "Isaac Lab's export_policy_as_onnx names its one input obs and its one output actions",
}
"""What to tell the user for each key deploy.yaml cannot give."""

_TERM_KEYS = ("params", "clip", "scale", "history_length")
_GROUP_KEYS = ("scale_first", "use_gym_history")
_ACTION_KEYS = ("scale", "offset", "clip", "joint_ids")


class _DeployYaml:
    """Reading one deploy.yaml: every refusal names the file and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str) -> PolicyImportError:
        return PolicyImportError(f"{self.path.name}: {key}: {message}")

    def require(self, mapping: Mapping[str, Any], key: str, where: str = "") -> Any:
        if key not in mapping:
            path = f"{where}.{key}" if where else key
            raise self.fail(path, "missing (unitree_rl_lab's export_deploy_cfg writes it; is this its deploy.yaml?)")
        return mapping[key]

    def mapping(self, value: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"expected a mapping, got {value!r}")
        return value

    def numbers(self, value: Any, key: str, count: int, what: str) -> list[float]:
        if isinstance(value, bool) or not isinstance(value, list | tuple):
            raise self.fail(key, f"expected a list of {count} numbers ({what}), got {value!r}")
        if len(value) != count:
            raise self.fail(key, f"expected {count} values ({what}), got {len(value)}")
        return [check_number(v, FINITE, f"{key}[{i}]", self.fail) for i, v in enumerate(value)]

    def positive(self, value: Any, key: str) -> float:
        return check_number(value, Range(gt=0.0, unit="s"), key, self.fail)


def _load(sidecar: Path) -> Any:
    from g1stack.yaml_io import read_yaml

    return read_yaml(sidecar, error=PolicyImportError, what="unitree_rl_lab deploy config (--stack-config)")


def _check_agent_clip(sidecar: Path) -> None:
    """rsl_rl's ``clip_actions`` (train.py's params/agent.yaml, beside deploy.yaml) clamps the actions the env applies
    *and* observes as last_action; deploy.yaml does not record it. Refuse a run that used it."""
    import yaml

    class Loader(yaml.SafeLoader):  # type: ignore[misc]  # PyYAML ships no annotations: its classes are Any
        """Isaac Lab's dump_yaml writes tuples as ``!!python/tuple``: read any python tag as its plain value."""

    def plain(loader: yaml.SafeLoader, suffix: str, node: yaml.Node) -> Any:
        if isinstance(node, yaml.MappingNode):
            return loader.construct_mapping(node)
        if isinstance(node, yaml.SequenceNode):
            return loader.construct_sequence(node)
        return loader.construct_scalar(node)

    Loader.add_multi_constructor("tag:yaml.org,2002:python/", plain)
    agent = sidecar.parent / "agent.yaml"
    try:
        data = yaml.load(agent.read_text(encoding="utf-8"), Loader=Loader)  # a SafeLoader
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return  # none beside it, or not one this check can read: deploy.yaml is the contract
    clip = data.get("clip_actions") if isinstance(data, Mapping) else None
    if clip is not None:
        raise PolicyImportError(
            f"{agent}: clip_actions {clip!r}: rsl_rl trained this policy on actions clamped to ±{clip!r}, and its "
            "last_action observed the clamped ones; deploy.yaml does not record it and g1stack's last_action observes "
            "the network's unclamped output, so the policy cannot run as it was trained"
        )


def _joint_ids(y: _DeployYaml, value: Any) -> list[int]:
    slots = len(G1_JOINT_NAMES_SDK_ORDER)
    if not isinstance(value, list) or not value:
        raise y.fail("joint_ids_map", f"expected a list of SDK motor indices, got {value!r}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < slots:
            raise y.fail(f"joint_ids_map[{i}]", f"expected a G1 SDK motor index 0…{slots - 1}, got {v!r}")
    twice = sorted({v for v in value if value.count(v) > 1})
    if twice:
        raise y.fail("joint_ids_map", f"motors {twice} appear more than once")
    return list(value)


def _action(y: _DeployYaml, data: Mapping[str, Any], num_joints: int) -> dict[str, Any]:
    actions = y.mapping(y.require(data, "actions"), "actions")
    if list(actions) != ["JointPositionAction"]:
        raise y.fail(
            "actions",
            f"g1stack runs one joint-position action over every joint (JointPositionAction); this file has "
            f"{list(actions)}",
        )
    where = "actions.JointPositionAction"
    term = y.mapping(actions["JointPositionAction"], where)
    for key in _ACTION_KEYS:
        y.require(term, key, where)
    ids = term["joint_ids"]
    if ids is not None and ids != list(range(num_joints)):
        raise y.fail(
            f"{where}.joint_ids",
            f"the action drives joints {ids} of the {num_joints}; unitree_rl_lab's deploy writes action i to motor "
            "joint_ids_map[i] for every joint, so only a whole-body action (null) deploys",
        )
    if term["clip"] is not None:
        raise y.fail(
            f"{where}.clip",
            "Isaac Lab clamps each joint's target to [lo, hi] after scale and offset; g1stack's action clip bounds "
            "the raw output, one bound for all joints, so this clip cannot be stated in its contract",
        )
    per_joint = f"one per joint, {num_joints} in joint_ids_map"
    return {
        "scale": y.numbers(term["scale"], f"{where}.scale", num_joints, per_joint),
        "offset": y.numbers(term["offset"], f"{where}.offset", num_joints, per_joint),
        "clip": None,  # the deploy applies none to the raw output
    }


def _term_params(y: _DeployYaml, name: str, params: Any, num_joints: int) -> None:
    where = f"observations.{name}.params"
    if params is None:
        return
    params = y.mapping(params, where)
    for key, value in params.items():
        if key == "command_name" and value == "base_velocity":
            continue  # the one command deploy.yaml records
        if key == "action_name" and value in (None, "JointPositionAction"):
            continue  # the one action
        if key == "asset_cfg" and isinstance(value, Mapping):
            ids = value.get("joint_ids")
            if ids is None or ids == list(range(num_joints)):
                continue
            raise y.fail(f"{where}.asset_cfg.joint_ids", f"g1stack's term reads every policy joint, not {ids}")
        raise y.fail(f"{where}.{key}", f"{value!r} changes what the term computes; g1stack's term takes no parameters")


def _clip(y: _DeployYaml, value: Any, key: str) -> float | None:
    if value is None:
        return None
    lo, hi = y.numbers(value, key, 2, "[lo, hi]")
    if lo != -hi or hi <= 0:
        raise y.fail(key, f"[{lo!r}, {hi!r}] is not symmetric about 0; g1stack clips each term to ±c")
    return hi


def _observation(y: _DeployYaml, data: Mapping[str, Any], num_joints: int) -> dict[str, Any]:
    group = y.mapping(y.require(data, "observations"), "observations")
    flags = {key: group[key] for key in _GROUP_KEYS if key in group}
    for key, value in flags.items():
        if not isinstance(value, bool):
            raise y.fail(f"observations.{key}", f"expected true or false, got {value!r}")
    if flags.get("scale_first"):
        raise y.fail(
            "observations.scale_first",
            "this deploy scales each term before clipping it; g1stack (and Isaac Lab) clip, then scale",
        )
    names = [k for k in group if k not in _GROUP_KEYS]
    if not names:
        raise y.fail("observations", "holds no terms")
    first = group[names[0]]
    if isinstance(first, Mapping) and "params" not in first and any(isinstance(v, Mapping) for v in first.values()):
        # The deploy's own test: terms directly under observations have params; groups of terms do not.
        raise y.fail(
            "observations",
            f"several observation groups ({names}), one ONNX input each; g1stack feeds the network one observation",
        )
    terms = []
    for name in names:
        where = f"observations.{name}"
        if name not in TERMS:
            why = f" ({UNSUPPORTED[name]})" if name in UNSUPPORTED else ""
            raise y.fail(
                where,
                f"no g1stack observation term computes unitree_rl_lab's {name!r}{why}; the terms it maps: "
                f"{', '.join(TERMS)}",
            )
        term = y.mapping(group[name], where)
        for key in _TERM_KEYS:
            y.require(term, key, where)
        _term_params(y, name, term["params"], num_joints)
        ours = TERMS[name]
        size = get_term(ours).size_for(num_joints, num_joints)
        scale: float | list[float] = 1.0
        if term["scale"] is not None:  # null: the deploy multiplies by nothing
            scale = y.numbers(term["scale"], f"{where}.scale", size, f"one per element of {name}")
        history = term["history_length"]
        if isinstance(history, bool) or not isinstance(history, int) or history < 1:
            raise y.fail(f"{where}.history_length", f"expected a whole number of frames >= 1, got {history!r}")
        clip = _clip(y, term["clip"], f"{where}.clip")
        terms.append({"name": ours, "source_name": name, "scale": scale, "clip": clip, "history_length": history})
    layout = "term_major"
    if flags.get("use_gym_history"):
        layout = "frame_major"
        lengths = {t["source_name"]: t["history_length"] for t in terms}
        if len(set(lengths.values())) > 1:
            raise y.fail(
                "observations.use_gym_history",
                f"interleaved frames need one history length for every term, got {lengths}",
            )
    return {"history_layout": layout, "terms": terms}


def infer(source: SourcePolicy, sidecar: Path | None = None) -> dict[str, Any]:
    """The part of a declared contract that deploy.yaml (``sidecar``) and the graph state (a nested mapping)."""
    if sidecar is None:
        beside = source.path.resolve().parent.parent / "params" / "deploy.yaml"
        hint = f" (there is one at {beside})" if beside.is_file() else ""
        raise PolicyImportError(
            f"{source.path.name}: unitree_rl_lab keeps its conventions in params/deploy.yaml beside "
            f"exported/policy.onnx; give it with --stack-config PATH{hint}"
        )
    recurrent = sorted({"h_in", "c_in"} & set(source.inputs))
    if recurrent:
        raise PolicyImportError(
            f"{source.path.name}: a recurrent policy (inputs {sorted(source.inputs)}); g1stack feeds one observation "
            "input and keeps no hidden state"
        )
    data = _load(sidecar)
    _check_agent_clip(sidecar)
    y = _DeployYaml(sidecar)
    if not isinstance(data, Mapping):
        raise PolicyImportError(f"{sidecar.name}: expected a mapping of unitree_rl_lab's deploy keys, got {data!r}")
    ids = _joint_ids(y, y.require(data, "joint_ids_map"))
    j = len(ids)
    slots = len(G1_JOINT_NAMES_SDK_ORDER)
    control_dt = y.positive(y.require(data, "step_dt"), "step_dt")
    sdk = f"one per G1 SDK motor, in SDK order ({slots})"
    stiffness = y.numbers(y.require(data, "stiffness"), "stiffness", slots, sdk)
    damping = y.numbers(y.require(data, "damping"), "damping", slots, sdk)
    default = y.numbers(y.require(data, "default_joint_pos"), "default_joint_pos", j, f"policy order, {j} joints")
    commands = y.mapping(y.require(data, "commands"), "commands")
    action = _action(y, data, j)
    observation = _observation(y, data, j)
    names = [G1_JOINT_NAMES_SDK_ORDER[m] for m in ids]
    inferred: dict[str, Any] = {
        "source": STACK,
        "control_dt": control_dt,
        "robot": {
            "joint_names": names,
            "default_pos": default,
            "kp": [stiffness[m] for m in ids],
            "kd": [damping[m] for m in ids],
        },
        "action": {"joint_names": names, **action},
        "observation": observation,
        "gait_clock": None,  # no term it maps reads the per-foot clock
        "commands": dict(commands),
        "reference": None,  # one input: no reference clip baked into the graph
        "motion": None,  # unitree_rl_lab's policies read no g1stack motion file
    }
    if len(source.inputs) == 1 and len(source.outputs) == 1:
        inferred["onnx"] = {"input": next(iter(source.inputs)), "output": next(iter(source.outputs))}
    return inferred


def check(declared: Any, source: SourcePolicy) -> None:
    """unitree_rl_lab's deploy commands exactly the joint_ids_map motors: refuse a variant with joints it leaves out
    (their LowCmd slots would get no target from the policy)."""
    try:
        robot = g1_robot_spec(declared.robot.variant)
    except (KeyError, ValueError):
        return  # import_policy refuses an unknown variant, naming robot.variant
    left_out = [n for n in robot.joint_names if n not in declared.robot.joint_names]
    if left_out:
        raise PolicyImportError(
            f"robot.variant: {declared.robot.variant!r} has joints {left_out} that joint_ids_map does not drive"
        )
