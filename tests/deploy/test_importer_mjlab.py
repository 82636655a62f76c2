"""mjlab and BeyondMimic exports (deploy/importers/mjlab.py): their CSV metadata read into a declared contract, the
clip baked into a tracking graph read back through its time_step input, and every convention the file lacks or
contradicts refused by name. The bit-for-bit parity run against an independent mjlab-style observation builder is
sim_tests/deploy/test_graph_reference_parity.py (it needs MuJoCo for the torso)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from g1stack.cli import main
from g1stack.contract import ContractMismatch, g1_robot_spec
from g1stack.deploy.errors import PolicyImportError
from g1stack.deploy.importers.pipeline import import_policy
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.hw_drivers.types import RobotState
from g1stack.presets import resolve_preset

ROBOT = g1_robot_spec("g1_29dof")
NAMES = ROBOT.joint_names
PROVIDES = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})
INF = float("inf")
# The Wo-State-Estimation tracking actor, with a history and a few scales and clips to exercise the metadata.
TRACKING_TERMS = [
    ("command", 58, 1.0, (-INF, INF), 0),
    ("motion_anchor_ori_b", 6, 1.0, (-INF, INF), 0),
    ("base_ang_vel", 3, 0.25, (-5.0, 5.0), 0),
    ("joint_pos", 29, 1.0, (-INF, INF), 3),
    ("joint_vel", 29, 0.05, (-INF, INF), 0),
    ("actions", 29, 1.0, (-INF, INF), 0),
]
VELOCITY_TERMS = [
    ("base_ang_vel", 3, 1.0, (-INF, INF), 0),
    ("projected_gravity", 3, 1.0, (-INF, INF), 0),
    ("joint_pos", 29, 1.0, (-INF, INF), 0),
    ("joint_vel", 29, 1.0, (-INF, INF), 0),
    ("actions", 29, 1.0, (-INF, INF), 0),
    ("command", 3, 1.0, (-INF, INF), 0),
]
ACTION_SCALE = [round(0.25 * e / k, 3) for e, k in zip(ROBOT.effort, ROBOT.kp, strict=True)]


def export(mjlab_export, path: Path, terms=TRACKING_TERMS, **kw) -> tuple[Path, dict]:
    kw.setdefault("joint_names", NAMES)
    kw.setdefault("default_pos", [round(v, 3) for v in ROBOT.default_pos])
    kw.setdefault("kp", [round(v, 3) for v in ROBOT.kp])
    kw.setdefault("kd", [round(v, 3) for v in ROBOT.kd])
    kw.setdefault("action_scale", ACTION_SCALE)
    return mjlab_export(path, obs_terms=terms, **kw)


def contract(name: str) -> dict:
    return yaml.safe_load(resolve_preset("contracts", name).read_text())


def load(path: Path) -> PolicyRuntime:
    return PolicyRuntime.load(path, backend_joint_names=NAMES, backend_provides=PROVIDES, robot=ROBOT, control_dt=0.02)


def state(rng: np.random.Generator) -> RobotState:
    s = RobotState.allocate(NAMES, has_imu=True)
    s.healthy, s.seq, s.timestamp = True, 1, 0.0
    s.q[:] = np.asarray(ROBOT.default_pos) + rng.uniform(-0.2, 0.2, 29)
    s.dq[:] = rng.uniform(-1, 1, 29)
    s.imu_quat[:] = (np.cos(0.2), 0.0, 0.0, np.sin(0.2))
    s.imu_gyro[:] = rng.uniform(-0.5, 0.5, 3)
    return s


def test_a_tracking_export_imports_with_its_clip_terms_and_figures(mjlab_export, tmp_path: Path) -> None:
    source, clip = export(mjlab_export, tmp_path / "policy.onnx")
    result = import_policy(source, stack="mjlab", contract=contract("mjlab_g1_tracking"), out=tmp_path / "in.onnx")
    spec = result.spec
    ref = spec.onnx_reference
    assert ref is not None and spec.motion is None
    assert (ref.num_frames, ref.anchor_body, ref.anchor_index, ref.pairing) == (40, "torso_link", 7, "previous_call")
    assert [t.name for t in spec.obs.terms] == [
        "motion_joint_pos", "motion_joint_vel", "motion_anchor_ori_b", "base_ang_vel", "joint_pos_rel", "joint_vel",
        "last_action",
    ]  # fmt: skip
    assert spec.obs.dim == 58 + 6 + 3 + 3 * 29 + 29 + 29
    terms = {t.name: t for t in spec.obs.terms}
    assert (terms["base_ang_vel"].scale, terms["base_ang_vel"].clip) == (0.25, 5.0)
    assert terms["joint_pos_rel"].history_length == 3 and terms["joint_vel"].scale == 0.05
    assert terms["motion_joint_pos"].clip is None and terms["last_action"].history_length == 1
    # The exporter wrote the G1's figures with 3 decimals (the 4010 wrists' scale 0.0745… as 0.075): every one is
    # the G1's own figure rounded, so the import takes them at full precision, as training used them, and says so.
    assert ACTION_SCALE[-1] == 0.075 and ROBOT.action_scale[-1] == pytest.approx(0.0745, abs=5e-5)
    assert spec.robot.kp == tuple(ROBOT.kp.tolist()) and spec.robot.kd == tuple(ROBOT.kd.tolist())
    assert spec.action.scale == tuple(ROBOT.action_scale.tolist()) and spec.action.offset == spec.robot.default_pos
    assert [n.split(":")[0] for n in result.notes] == ["joint_stiffness", "joint_damping", "action_scale"]
    assert spec.extra["imported_from"]["notes"] == list(result.notes)
    assert spec.extra["imported_from"]["stack"] == "mjlab"

    runtime = load(result.path)
    motion = runtime.motion
    assert motion is not None and motion.num_ticks == 40
    assert np.array_equal(motion.joint_pos, clip["joint_pos"].astype(np.float64))
    assert np.array_equal(motion.anchor_quat_w, clip["body_quat_w"][:, 7].astype(np.float64))
    assert np.array_equal(motion.anchor_pos_w, clip["body_pos_w"][:, 7].astype(np.float64))


def test_gains_that_are_not_the_g1s_are_kept_as_written_and_deploy_judges_them(mjlab_export, tmp_path: Path) -> None:
    stiff = [round(v, 3) for v in ROBOT.kp]
    stiff[3] = 150.0  # left knee: a gain trained for another robot
    source, _ = export(mjlab_export, tmp_path / "policy.onnx", kp=stiff)
    result = import_policy(source, stack="mjlab", contract=contract("mjlab_g1_tracking"), out=tmp_path / "in.onnx")
    assert result.spec.robot.kp == tuple(stiff) and result.spec.robot.kd == tuple(ROBOT.kd.tolist())
    assert [n.split(":")[0] for n in result.notes] == ["joint_damping", "action_scale"]
    with pytest.raises(ContractMismatch, match=r"robot\.kp: joint 'left_hip_pitch_joint': policy 40\.179 N·m/rad"):
        load(result.path)


def test_each_call_feeds_the_next_step_and_returns_the_next_observations_reference(
    mjlab_export, tmp_path: Path
) -> None:
    source, clip = export(mjlab_export, tmp_path / "policy.onnx")
    out = import_policy(source, stack="mjlab", contract=contract("mjlab_g1_tracking"), out=tmp_path / "in.onnx").path
    runtime = load(out)
    rng = np.random.default_rng(3)
    runtime.reset(state(rng))
    # The priming call at reset: its outputs are the first tick's reference.
    assert np.array_equal(runtime.graph_outputs["joint_pos"][0], clip["joint_pos"][0])
    for k in range(45):
        runtime.step(state(rng))
        # Observation k read row k of the clip; call k fed step k + 1, whose outputs are row k + 1 (clamped).
        assert np.array_equal(runtime.inputs.motion_joint_pos[0], clip["joint_pos"][min(k, 39)].astype(np.float64))
        assert np.array_equal(runtime.graph_outputs["joint_pos"][0], clip["joint_pos"][min(k + 1, 39)])
        assert np.array_equal(runtime.graph_outputs["body_quat_w"][0], clip["body_quat_w"][min(k + 1, 39)])
        assert runtime.motion_finished == (k + 1 >= 40)


def test_same_call_pairing_feeds_the_observations_own_step(mjlab_export, tmp_path: Path) -> None:
    source, clip = export(mjlab_export, tmp_path / "policy.onnx")
    declared = contract("mjlab_g1_tracking")
    declared["reference"]["pairing"] = "same_call"
    declared["reference"]["start_step"] = 5
    out = import_policy(source, stack="mjlab", contract=declared, out=tmp_path / "in.onnx").path
    runtime = load(out)
    rng = np.random.default_rng(4)
    for k in range(3):
        runtime.step(state(rng))
        assert np.array_equal(runtime.graph_outputs["joint_vel"][0], clip["joint_vel"][5 + k])
        assert np.array_equal(runtime.inputs.motion_joint_vel[0], clip["joint_vel"][5 + k].astype(np.float64))
    assert runtime.motion is not None and runtime.motion.num_ticks == 35


def test_heading_none_keeps_the_clips_world_frame(mjlab_export, tmp_path: Path) -> None:
    source, clip = export(mjlab_export, tmp_path / "policy.onnx")
    declared = contract("mjlab_g1_tracking")
    runs = {}
    for heading in ("align_start_yaw", "none"):
        declared["reference"]["heading"] = heading
        out = import_policy(source, stack="mjlab", contract=declared, out=tmp_path / f"{heading}.onnx").path
        runtime = load(out)
        runtime.step(state(np.random.default_rng(5)))
        runs[heading] = runtime.inputs.motion_anchor_quat_w[0].copy()
    assert np.array_equal(runs["none"], clip["body_quat_w"][0, 7].astype(np.float64))
    # Aligned: the reference's first anchor yaw becomes the robot's torso yaw (0.4 rad of IMU yaw, waist at 0 ± 0.2).
    w, x, y, z = runs["align_start_yaw"]
    assert not np.allclose(runs["align_start_yaw"], runs["none"])
    assert abs(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) - 0.4) < 0.25


def test_a_velocity_export_reads_the_twist_as_the_velocity_command(mjlab_export, tmp_path: Path) -> None:
    source, _ = export(mjlab_export, tmp_path / "walk.onnx", terms=VELOCITY_TERMS, command="twist")
    result = import_policy(source, stack="mjlab", contract=contract("mjlab_g1_velocity"), out=tmp_path / "in.onnx")
    assert result.spec.onnx_reference is None
    assert result.spec.obs.term_names[-1] == "velocity_command" and result.spec.obs.dim == 96
    runtime = load(result.path)
    assert runtime.reads_velocity_command
    runtime.step(state(np.random.default_rng(6)), velocity_command=np.array([0.5, 0.0, 0.2]))
    assert runtime.obs[0, -3:].tolist() == pytest.approx([0.5, 0.0, 0.2])


def test_beyondmimic_exports_need_their_observation_declared(mjlab_export, tmp_path: Path) -> None:
    bm_terms = [(n, w, 1.0, (-INF, INF), 0) for n, w, *_ in TRACKING_TERMS]
    order = tuple(NAMES[i] for i in np.random.default_rng(0).permutation(29))  # Isaac Lab's order is not the SDK's
    index = [NAMES.index(n) for n in order]
    source, _ = export(
        mjlab_export, tmp_path / "bm.onnx", terms=bm_terms, stack="beyondmimic", joint_names=order,
        default_pos=[round(ROBOT.default_pos[i], 3) for i in index], kp=[round(ROBOT.kp[i], 3) for i in index],
        kd=[round(ROBOT.kd[i], 3) for i in index], action_scale=[ACTION_SCALE[i] for i in index],
    )  # fmt: skip
    bare = contract("beyondmimic_g1_tracking")
    del bare["observation"]
    with pytest.raises(PolicyImportError, match=r"observation \(BeyondMimic's exports name the actor terms"):
        import_policy(source, stack="beyondmimic", contract=bare, out=None)
    declared = contract("beyondmimic_g1_tracking")
    result = import_policy(source, stack="beyondmimic", contract=declared, out=tmp_path / "in.onnx")
    assert result.spec.robot.joint_names == order and result.spec.onnx_reference is not None
    assert load(result.path).spec.obs.dim == 154
    declared["observation"]["terms"][4]["history_length"] = 3  # 58 more values than the graph reads
    with pytest.raises(PolicyImportError, match=r"gives 212 values, the graph's observation is \[1, 154\] wide"):
        import_policy(source, stack="beyondmimic", contract=declared, out=None)
    swapped = contract("beyondmimic_g1_tracking")
    terms = swapped["observation"]["terms"]
    terms[3], terms[4] = terms[4], terms[3]
    with pytest.raises(PolicyImportError, match=r"the export concatenates \['command', 'motion_anchor_ori_b'"):
        import_policy(source, stack="beyondmimic", contract=swapped, out=None)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: t.append(("height_scan", 187, 1.0, (-INF, INF), 0)), r"observation 'height_scan': no g1stack term"),
        (lambda t: t.__setitem__(2, ("base_ang_vel", 3, 1.0, (-1.0, 2.0), 0)), r"clip \[-1.0, 2.0\] is not symmetric"),
        (lambda t: t.__setitem__(0, ("command", 58, 1.0, (-INF, INF), 2)), r"a history of 2 frames of the motion"),
    ],
)
def test_terms_without_a_g1stack_form_are_refused_by_name(mjlab_export, tmp_path: Path, change, message) -> None:
    terms = list(TRACKING_TERMS)
    change(terms)
    source, _ = export(mjlab_export, tmp_path / "policy.onnx", terms=terms)
    with pytest.raises(PolicyImportError, match=message):
        import_policy(source, stack="mjlab", contract=contract("mjlab_g1_tracking"), out=None)


def test_a_wrong_frame_count_and_missing_conventions_are_refused(mjlab_export, tmp_path: Path) -> None:
    source, _ = export(mjlab_export, tmp_path / "policy.onnx")
    declared = contract("mjlab_g1_tracking")
    declared["reference"]["num_frames"] = 30
    with pytest.raises(PolicyImportError, match=r"reference\.num_frames: the file says 40, the contract 30"):
        import_policy(source, stack="mjlab", contract=declared, out=None)
    # Declared by hand (--from yaml): the graph itself shows the clip is longer.
    argv = ["policy", "import", str(source), "--from", "mjlab", "--contract", "mjlab_g1_tracking", "--print-contract"]
    full = yaml.safe_load(main_output(argv))
    full["reference"]["num_frames"] = 30
    with pytest.raises(PolicyImportError, match=r"time step 30 returns another frame .* longer than the 30 frames"):
        import_policy(source, stack="yaml", contract=full, out=None)
    bare = contract("mjlab_g1_tracking")
    del bare["reference"]["pairing"], bare["control_dt"]
    with pytest.raises(PolicyImportError, match=r"(?s)control_dt \(the exports carry no rate.*reference\.pairing"):
        import_policy(source, stack="mjlab", contract=bare, out=None)
    declared = contract("mjlab_g1_tracking")
    declared["reference"]["past_end"] = "loop"
    with pytest.raises(PolicyImportError, match=r"reference\.past_end: 'loop' is not supported; one of hold_last"):
        import_policy(source, stack="mjlab", contract=declared, out=None)


def test_a_file_without_the_exporters_metadata_is_not_taken_for_one(tmp_path: Path, mjlab_export) -> None:
    import onnx

    source, _ = export(mjlab_export, tmp_path / "policy.onnx")
    model = onnx.load(str(source))
    kept = [m for m in model.metadata_props if m.key != "joint_stiffness"]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    onnx.save(model, str(source))
    with pytest.raises(PolicyImportError, match=r"no \['joint_stiffness'\] metadata, so not an mjlab/BeyondMimic"):
        import_policy(source, stack="mjlab", contract=contract("mjlab_g1_tracking"), out=None)
    with pytest.raises(PolicyImportError, match=r"--stack-config .*: mjlab keeps its conventions in the ONNX"):
        import_policy(source, stack="mjlab", contract=None, out=None, sidecar=tmp_path / "deploy.yaml")


def main_output(argv: list[str]) -> str:
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(argv) == 0
    return buffer.getvalue()
