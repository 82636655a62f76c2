"""Importing another stack's policy (deploy/importers): a holosoma-format export built here, imported with the
shipped declared contract, runs bit for bit as an independent holosoma-style observation builder says it must; a
missing, contradicted or misordered convention is refused by name; our own policies round-trip through the YAML."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
import yaml
from onnx import TensorProto, helper, numpy_helper

from g1stack.cli import main
from g1stack.contract import g1_robot_spec
from g1stack.contract.declared_contract import declare_from_policy_spec, declared_contract_to_mapping
from g1stack.contract.metadata import policy_spec_from_metadata
from g1stack.deploy.errors import PolicyImportError
from g1stack.deploy.importers.pipeline import FROM_CHOICES, import_policy
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.deploy.standing_policy import build_standing_policy
from g1stack.hw_drivers.types import RobotState
from g1stack.presets import resolve_preset

ROBOT = g1_robot_spec("g1_29dof")
PROVIDES = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})
HOLOSOMA_KP = [40.179238471, 99.098427777, 40.179238471, 99.098427777, 28.501246196, 28.501246196] * 2
HOLOSOMA_KP += [40.179238471, 28.501246196, 28.501246196] + [14.250623098] * 5 + [16.778327481] * 2
HOLOSOMA_KP += [14.250623098] * 5 + [16.778327481] * 2


def _holosoma_export(path: Path, *, seed: int = 0, action_scale: bool = False) -> Path:
    """A holosoma-format locomotion export: actor_obs (1, 100) → a tanh MLP → action (1, 29), with the metadata
    keys holosoma writes (JSON dof_names, kp, kd, command_ranges)."""
    rng = np.random.default_rng(seed)
    w1 = (rng.standard_normal((100, 64)) * 0.3).astype(np.float32)
    w2 = (rng.standard_normal((64, 29)) * 0.3).astype(np.float32)
    nodes = [
        helper.make_node("MatMul", ["actor_obs", "w1"], ["h"]),
        helper.make_node("Tanh", ["h"], ["t"]),
        helper.make_node("MatMul", ["t", "w2"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes,
        "holosoma_like_actor",
        [helper.make_tensor_value_info("actor_obs", TensorProto.FLOAT, [1, 100])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, 29])],
        initializer=[numpy_helper.from_array(w1, "w1"), numpy_helper.from_array(w2, "w2")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    meta = {
        "dof_names": json.dumps(list(ROBOT.joint_names)),
        "kp": json.dumps(HOLOSOMA_KP),
        "kd": json.dumps([float(v) for v in ROBOT.kd]),
        "command_ranges": json.dumps({"lin_vel_x": [-1.0, 1.0], "lin_vel_y": [-1.0, 1.0], "ang_vel_yaw": [-1, 1]}),
    }
    if action_scale:
        meta["action_scale"] = json.dumps(0.5)
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, path)
    return path


def _contract() -> dict:
    return yaml.safe_load(resolve_preset("contracts", "holosoma_g1_29dof_loco").read_text())


def test_the_file_alone_is_refused_naming_each_missing_convention(tmp_path: Path) -> None:
    source = _holosoma_export(tmp_path / "loco.onnx")
    with pytest.raises(PolicyImportError) as info:
        import_policy(source, stack="holosoma", contract=None, out=None)
    text = str(info.value)
    for key in ("control_dt", "robot.default_pos", "action.scale", "action.clip", "observation", "gait_clock"):
        assert f"  {key} (" in text, key
    assert "policy_action_scale 0.25" in text  # the evidence for the scale
    assert "robot.kp" not in text and "robot.joint_names" not in text  # the file gives those


def test_the_shipped_contract_imports_it_with_the_graph_unchanged(tmp_path: Path) -> None:
    source = _holosoma_export(tmp_path / "loco.onnx")
    result = import_policy(source, stack="holosoma", contract=_contract(), out=tmp_path / "imported.onnx")
    spec = result.spec
    assert spec.obs.dim == 100 and spec.action.num_actions == 29 and spec.control_dt == 0.02
    assert [t.name for t in spec.obs.terms] == ["last_action", "base_ang_vel", "yaw_rate_command", "lin_vel_command",
                                                "gait_phase_cos", "joint_pos_rel", "joint_vel", "projected_gravity",
                                                "gait_phase_sin"]  # fmt: skip
    assert spec.action.scale == (0.25,) * 29 and spec.action.clip == 100.0
    assert spec.action.offset == spec.robot.default_pos and spec.robot.kp == tuple(HOLOSOMA_KP)
    assert spec.gait_clock is not None and spec.gait_clock.period_s == 1.0
    assert spec.onnx_input_name == "actor_obs" and spec.onnx_output_name == "action"
    written = onnx.load(tmp_path / "imported.onnx")
    assert written.graph.SerializeToString() == onnx.load(source).graph.SerializeToString()
    meta = {m.key: m.value for m in written.metadata_props}
    assert "dof_names" not in meta  # one contract in the file: ours
    read_back = policy_spec_from_metadata(meta)
    assert read_back == spec
    provenance = {"stack": "holosoma", "file": "loco.onnx", "sha256": result.source.sha256}
    assert read_back.extra["imported_from"] == provenance


def assert_steps_as_reference(runtime: PolicyRuntime, reference: Any, state: RobotState, cmd: np.ndarray) -> None:
    """One tick of ``runtime`` and of the stack's own reference code (``reference.step``, e.g. ``holosoma_reference``)
    on ``state`` and velocity command ``cmd``: the same observation, raw action and position target, bit for bit."""
    command = runtime.step(state, velocity_command=cmd)
    obs, action, target = reference.step(state.q, state.dq, state.imu_quat, state.imu_gyro, cmd)
    np.testing.assert_array_equal(runtime.obs[0], obs)
    np.testing.assert_array_equal(runtime.raw_action[0], action)
    np.testing.assert_array_equal(command.q, target)


def test_the_imported_policy_acts_bit_for_bit_as_holosoma_would(tmp_path: Path, holosoma_reference) -> None:
    source = _holosoma_export(tmp_path / "loco.onnx", seed=4)
    import_policy(source, stack="holosoma", contract=_contract(), out=tmp_path / "imported.onnx")
    runtime = PolicyRuntime.load(
        tmp_path / "imported.onnx", backend_joint_names=ROBOT.joint_names, backend_provides=PROVIDES, robot=ROBOT,
        control_dt=0.02,
    )  # fmt: skip
    reference = holosoma_reference(source, _contract()["robot"]["default_pos"])
    state = RobotState.allocate(ROBOT.joint_names, has_imu=True)
    rng = np.random.default_rng(5)
    commands = [np.zeros(3)] * 3 + [np.array([0.5, 0.1, -0.3])] * 4 + [np.zeros(3)] * 2 + [np.array([0.0, 0, 0.4])]
    for cmd in commands:
        state.q[:] = ROBOT.default_pos + rng.normal(0.0, 0.2, 29)
        state.dq[:] = rng.normal(0.0, 2.0, 29)
        quat = rng.normal(size=4)
        state.imu_quat[:] = quat / np.linalg.norm(quat)
        state.imu_gyro[:] = rng.normal(0.0, 1.0, 3)
        assert_steps_as_reference(runtime, reference, state, cmd)


def test_a_contract_that_contradicts_the_file_is_refused(tmp_path: Path) -> None:
    source = _holosoma_export(tmp_path / "loco.onnx")
    contract = _contract()
    contract["robot"]["kp"] = [float(v) for v in ROBOT.kp]  # ours differ from the file's in the 10th digit
    contract["robot"]["kp"][1] = 50.0
    with pytest.raises(PolicyImportError, match=r"contradicts the source file: robot\.kp: the file says"):
        import_policy(source, stack="holosoma", contract=contract, out=None)
    scaled = _holosoma_export(tmp_path / "scaled.onnx", action_scale=True)  # an export that states 0.5
    with pytest.raises(PolicyImportError, match=r"action\.scale: the file says 0\.5, the contract 0\.25"):
        import_policy(scaled, stack="holosoma", contract=_contract(), out=None)


def test_holosoma_order_and_widths_are_checked(tmp_path: Path) -> None:
    source = _holosoma_export(tmp_path / "loco.onnx")
    contract = _contract()
    terms = contract["observation"]["terms"]
    terms[0], terms[1] = terms[1], terms[0]
    with pytest.raises(PolicyImportError, match="holosoma concatenates terms sorted by name"):
        import_policy(source, stack="holosoma", contract=contract, out=None)
    contract = _contract()
    del contract["observation"]["terms"][1]  # base_ang_vel left out: 97 values
    with pytest.raises(PolicyImportError, match=r"observation: the declared contract gives 97 values, .* \[1, 100\]"):
        import_policy(source, stack="holosoma", contract=contract, out=None)
    contract = _contract()
    contract["observation"]["terms"][0]["name"] = "previous_action"
    with pytest.raises(PolicyImportError, match="previous_action"):
        import_policy(source, stack="holosoma", contract=contract, out=None)
    contract = _contract()
    del contract["gait_clock"]["stand_below"]
    with pytest.raises(PolicyImportError, match=r"gait_clock\.stand_below"):
        import_policy(source, stack="holosoma", contract=contract, out=None)


def assert_same_targets(first: Path, second: Path, *, seed: int, ticks: int) -> None:
    """The two policy files, loaded for the G1, give the same position targets, bit for bit, on ``ticks`` random
    states (q about the default pose, dq, drawn from ``seed``)."""
    kwargs = {"backend_joint_names": ROBOT.joint_names, "backend_provides": PROVIDES, "robot": ROBOT}
    runtimes = [PolicyRuntime.load(p, control_dt=0.02, **kwargs) for p in (first, second)]
    state = RobotState.allocate(ROBOT.joint_names, has_imu=True)
    rng = np.random.default_rng(seed)
    for _ in range(ticks):
        state.q[:] = ROBOT.default_pos + rng.normal(0.0, 0.1, 29)
        state.dq[:] = rng.normal(0.0, 1.0, 29)
        a, b = (r.step(state).q.copy() for r in runtimes)
        np.testing.assert_array_equal(a, b)


def test_our_own_policy_round_trips_through_the_yaml(tmp_path: Path) -> None:
    ours = tmp_path / "standing.onnx"
    spec = build_standing_policy(ROBOT, ours)
    declared = declared_contract_to_mapping(declare_from_policy_spec(spec, source="g1stack"))
    text = yaml.safe_dump(declared, sort_keys=False)
    result = import_policy(ours, stack="yaml", contract=yaml.safe_load(text), out=tmp_path / "again.onnx")
    again = result.spec
    for field in ("robot", "obs", "action", "control_dt", "physics_dt", "onnx_input_name", "onnx_output_name"):
        assert getattr(again, field) == getattr(spec, field), field
    assert_same_targets(ours, tmp_path / "again.onnx", seed=6, ticks=5)


def test_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = _holosoma_export(tmp_path / "loco.onnx")
    assert main(["policy", "import", str(source), "--from", "holosoma"]) == 2
    assert "-o OUT.onnx" in capsys.readouterr().err
    assert main(["policy", "import", str(source), "--from", "holosoma", "-o", str(tmp_path / "x.onnx")]) == 2
    assert "conventions are neither in the file nor declared" in capsys.readouterr().err
    assert not (tmp_path / "x.onnx").exists()  # nothing written on a refusal
    out = tmp_path / "walk.onnx"
    args = ["policy", "import", str(source), "--from", "holosoma", "--contract", "holosoma_g1_29dof_loco", "-o"]
    assert main([*args, str(out)]) == 0
    assert "100 observations (9 terms), 29 actions at 50 Hz" in capsys.readouterr().out
    assert main(["policy", "declare", str(out)]) == 0
    declared = yaml.safe_load(capsys.readouterr().out)
    assert declared["format"] == "g1stack.declared_contract/1" and declared["gait_clock"]["period_s"] == 1.0
    assert main(["policy", "import", str(source), "--from", "tensorflow", "-o", str(out)]) == 2
    assert f"known sources are {', '.join(FROM_CHOICES)}" in capsys.readouterr().err
    assert main(["policy", "fetch", "--list"]) == 0
    assert "holosoma_g1_29dof_loco_ppo" in capsys.readouterr().out
    assert main(["policy", "fetch", "no_such_policy"]) == 2
    assert "known: holosoma_g1_29dof_loco_ppo" in capsys.readouterr().err


def test_loading_a_policy_on_the_obsbuilder_path_compiles_every_kernel_before_any_tick(tmp_path: Path) -> None:
    """The safety screen, blackbox row and LowCmd encode are compiled kernels the tick runs whatever the policy's
    observation is. A policy whose terms the compiled observation does not know, with an action clip, once skipped
    the warm-up: its first STAND tick spent 0.9 s loading kernels and the writer's watchdog damped the robot."""
    import subprocess
    import sys

    source = _holosoma_export(tmp_path / "loco.onnx")
    import_policy(source, stack="holosoma", contract=_contract(), out=tmp_path / "imported.onnx")
    code = (
        "import sys, numba\n"
        "from g1stack.contract import g1_robot_spec\n"
        "from g1stack.deploy import kernels\n"
        "from g1stack.deploy.policy_runtime import PolicyRuntime\n"
        "r = g1_robot_spec()\n"
        "rt = PolicyRuntime.load(sys.argv[1], backend_joint_names=r.joint_names, backend_provides={'joint_pos',\n"
        "    'joint_vel', 'base_quat_wxyz', 'base_ang_vel'}, robot=r, control_dt=0.02)\n"
        "assert rt._fast_obs is None and not rt._fast_decode  # the path this test is about\n"
        "tick = ('observation', 'decode', 'safety_screen', 'safety_screen_filter', 'safety_filter', 'blackbox_row',\n"
        "        'lowcmd_encode')  # what a tick calls from Python (the others are callees compiled into these)\n"
        "print(sorted(n for n in tick if not getattr(kernels, n).signatures), len(tick))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "imported.onnx")], capture_output=True,
                          text=True, check=False, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    uncompiled, count = proc.stdout.strip().rsplit(" ", 1)
    assert int(count) == 7 and uncompiled == "[]", proc.stdout


@pytest.mark.parametrize(
    ("tail", "evidence"),
    [
        (["Tanh"], r"the graph ends in Tanh, so raw actions lie in \(-1, 1\)"),
        (
            ["Tanh", "Mul"],
            r"ends in Tanh, so raw actions lie in \(-1, 1\), then multiplies it by 0\.25 \(a scale baked",
        ),
        (["Clip"], r"the graph clips its output to \[-3\.0, 3\.0\]"),
        ([], None),
    ],
)
def test_a_missing_action_scale_is_refused_with_the_graphs_own_evidence(tmp_path: Path, tail, evidence) -> None:
    path = _holosoma_export(tmp_path / "policy.onnx")
    model = onnx.load(str(path))
    graph = model.graph
    last = "action"
    graph.node[-1].output[0] = "pre"
    name = "pre"
    for k, op in enumerate(tail):
        out = last if k == len(tail) - 1 else f"t{k}"
        if op == "Mul":
            graph.initializer.append(numpy_helper.from_array(np.array(0.25, dtype=np.float32), "gain"))
            graph.node.append(helper.make_node("Mul", [name, "gain"], [out]))
        elif op == "Clip":
            for bound, value in (("lo", -3.0), ("hi", 3.0)):
                graph.initializer.append(numpy_helper.from_array(np.array(value, dtype=np.float32), bound))
            graph.node.append(helper.make_node("Clip", [name, "lo", "hi"], [out]))
        else:
            graph.node.append(helper.make_node(op, [name], [out]))
        name = out
    if not tail:
        graph.node.append(helper.make_node("Identity", ["pre"], [last]))
    onnx.save(model, str(path))
    with pytest.raises(PolicyImportError) as info:
        import_policy(path, stack="holosoma", contract=None, out=None)
    line = next(x for x in str(info.value).splitlines() if x.strip().startswith("action.scale"))
    assert "this export has no action_scale" in line
    if evidence is None:
        assert "the graph" not in line
    else:
        assert re.search(evidence, line), line


SQUAT = Path(__file__).resolve().parents[2] / "policies" / "g1_squat_deepmimic" / "policy.onnx"


@pytest.mark.skipif(not SQUAT.is_file(), reason="the shipped squat policy is not in this checkout")
def test_our_tracking_policy_round_trips_with_its_motion_file(tmp_path: Path) -> None:
    from g1stack.deploy.policy_runtime import read_policy_spec

    spec = read_policy_spec(SQUAT)
    assert spec.motion is not None
    declared = declared_contract_to_mapping(declare_from_policy_spec(spec, source="g1stack"))
    assert declared["motion"]["sha256"] == spec.motion.sha256 and declared["reference"] is None
    result = import_policy(
        SQUAT, stack="yaml", contract=yaml.safe_load(yaml.safe_dump(declared)), out=tmp_path / "p.onnx"
    )
    assert result.spec.motion == spec.motion and result.spec.action == spec.action
    # The same terms; training's observation noise is not part of a declared contract (deploy adds none).
    assert result.spec.obs.terms == tuple(dataclasses.replace(t, noise=0.0) for t in spec.obs.terms)
    assert result.notes == (
        f"motion: copied {spec.motion.id}.npz (sha256 {spec.motion.sha256[:12]}…) beside the policy",
    )
    assert_same_targets(SQUAT, result.path, seed=8, ticks=30)
    # A declared clip whose bytes are nowhere to be found: the import says where it must go.
    declared["motion"]["sha256"] = "0" * 64
    other = import_policy(SQUAT, stack="yaml", contract=declared, out=tmp_path / "elsewhere" / "p.onnx")
    assert other.notes[-1].startswith(f"motion: no {spec.motion.id}.npz with sha256 000000000000… found; put it in")
