"""PolicyRuntime: load refusals, the observation the contract prescribes, joints by name, motions, no allocation."""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import tracemalloc
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import onnx
import pytest

from g1stack.contract import (
    METADATA_KEY_SPEC,
    ActionSpec,
    ContractMismatch,
    MotionRef,
    ObsBuilder,
    ObsInputs,
    ObsSpec,
    ObsTermSpec,
    PolicySpec,
    RobotContract,
    g1_robot_spec,
    policy_spec_to_metadata,
    term_spec,
)
from g1stack.deploy.errors import PolicyLoadError
from g1stack.deploy.policy_runtime import (
    PolicyRuntime,
    load_motion,
    measure_tick,
    read_policy_spec,
    sha256_file,
)
from g1stack.deploy.safety import SafetyConfig, SafetyLayer
from g1stack.deploy.standing_policy import (
    build_standing_policy,
    standing_policy_spec,
    standing_policy_weight,
    write_linear_policy,
)
from g1stack.hw_drivers.types import JointLimits, RobotState

IMU_BACKEND = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})
G1 = g1_robot_spec("g1_29dof")
NAMES = G1.joint_names


@pytest.fixture(scope="module")
def standing(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("standing") / "standing.onnx"
    build_standing_policy(G1, path)
    return path


def load(path: Path, **overrides: object) -> PolicyRuntime:
    kwargs: dict[str, object] = {
        "backend_joint_names": NAMES,
        "backend_provides": IMU_BACKEND,
        "robot": G1,
        "control_dt": 0.02,
    }
    kwargs.update(overrides)
    return PolicyRuntime.load(path, **kwargs)  # type: ignore[arg-type]


def make_state(names: Sequence[str] = NAMES, q: np.ndarray | None = None, *, has_imu: bool = True) -> RobotState:
    """A healthy state at the default pose (or ``q``, given in ``names`` order), upright IMU."""
    state = RobotState.allocate(tuple(names), has_imu=has_imu)
    state.q[:] = [G1.joint(n).default_pos for n in names] if q is None else q
    state.healthy, state.seq, state.timestamp = True, 1, 0.0
    return state


def random_state(seed: int, names: Sequence[str] = NAMES) -> RobotState:
    rng = np.random.default_rng(seed)
    state = make_state(names)
    state.q += rng.uniform(-0.2, 0.2, len(names))
    state.dq[:] = rng.normal(0.0, 1.0, len(names))
    quat = rng.normal(size=4)
    state.imu_quat[:] = quat / np.linalg.norm(quat)
    state.imu_gyro[:] = rng.normal(0.0, 0.5, 3)
    return state


def rewrite_metadata(src: Path, dst: Path, props: dict[str, str] | None) -> Path:
    """Copy an ONNX model with its metadata_props replaced (None: removed)."""
    model = onnx.load(src)
    del model.metadata_props[:]
    for key, value in (props or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, dst)
    return dst


def with_spec(src: Path, dst: Path, spec: PolicySpec) -> Path:
    return rewrite_metadata(src, dst, policy_spec_to_metadata(spec))


# -- holding the pose, the observation, joint order ----------------------------------------------------------------


def test_the_standing_policy_holds_the_default_pose(standing: Path) -> None:
    runtime = load(standing)
    cmd = runtime.step(make_state())
    assert cmd.joint_names == NAMES
    assert np.array_equal(cmd.q, G1.default_pos)
    assert np.array_equal(cmd.kp, G1.kp) and np.array_equal(cmd.kd, G1.kd)
    assert not np.any(cmd.dq) and not np.any(cmd.tau)
    assert not np.any(runtime.raw_action)
    assert runtime.obs_finite and runtime.action_finite
    assert runtime.tick == 1
    assert runtime.timings.inference_s > 0.0 and runtime.timings.total_s < 0.1


def test_the_observation_is_the_obs_builders_bit_for_bit(tmp_path: Path) -> None:
    # A policy with history, scales and clips (so the ring buffer, reset fill and processing order all matter),
    # random weights; the reference is an ObsBuilder fed inputs built here from the states, not the runtime's.
    n = G1.num_joints
    terms = (
        term_spec("base_ang_vel", num_joints=n, num_actions=n, scale=0.25, history_length=3),
        term_spec("projected_gravity", num_joints=n, num_actions=n, history_length=3),
        term_spec("joint_pos_rel", num_joints=n, num_actions=n, clip=0.15, history_length=2),
        term_spec("joint_vel", num_joints=n, num_actions=n, scale=0.05, clip=3.0),
        term_spec("last_action", num_joints=n, num_actions=n),
        term_spec("velocity_command", num_joints=n, num_actions=n, scale=(2.0, 2.0, 0.5)),
    )
    spec = dataclasses.replace(standing_policy_spec(G1), obs=ObsSpec(terms))
    weight = np.random.default_rng(1).normal(0.0, 0.1, (spec.obs.dim, n))
    path = write_linear_policy(spec, tmp_path / "history.onnx", weight)
    runtime = load(path)
    reference = ObsBuilder.from_policy(spec, 1)
    last_action = np.zeros((1, n), dtype=np.float32)
    command = np.zeros((1, 3))
    for k in range(6):
        state = random_state(k)
        if k == 3:
            command = np.array([[0.5, -0.2, 0.3]])
        runtime.step(state, velocity_command=command[0] if k == 3 else None)
        inputs = ObsInputs(
            joint_pos=state.q[None].copy(),
            joint_vel=state.dq[None].copy(),
            base_quat_wxyz=state.imu_quat[None].copy(),
            base_ang_vel=state.imu_gyro[None].copy(),
            last_action=last_action.copy(),
            velocity_command=command.copy(),
        )
        if k == 0:
            reference.reset(inputs=inputs)
        expected = reference.compute(inputs)
        assert runtime.obs.dtype == np.float32
        assert np.array_equal(runtime.obs.view(np.uint32), expected.view(np.uint32)), f"step {k}"
        last_action = runtime.raw_action.copy()
    assert np.array_equal(runtime.velocity_command, [0.5, -0.2, 0.3])  # None kept the last command given


def test_a_backend_in_another_joint_order_gets_the_same_targets_by_name(standing: Path) -> None:
    reversed_names = NAMES[::-1]
    canonical = load(standing)
    mirrored = load(standing, backend_joint_names=reversed_names)
    for seed in range(3):
        state = random_state(seed)
        flipped = random_state(seed, reversed_names)
        flipped.q[:], flipped.dq[:] = state.q[::-1], state.dq[::-1]
        flipped.imu_quat[:], flipped.imu_gyro[:] = state.imu_quat, state.imu_gyro
        a = canonical.step(state)
        b = mirrored.step(flipped)
        assert b.joint_names == reversed_names
        assert np.array_equal(b.q, a.q[::-1])
        assert np.array_equal(b.kp, a.kp[::-1]) and np.array_equal(b.kd, a.kd[::-1])
        assert np.array_equal(canonical.obs, mirrored.obs)  # the policy sees its own order either way
    assert not np.array_equal(a.q, G1.default_pos)  # the states were off the default pose


def test_joints_the_policy_does_not_drive_hold_the_default_pose_with_robot_gains(tmp_path: Path) -> None:
    legs = NAMES[:12]
    path = tmp_path / "legs.onnx"
    build_standing_policy(G1, path, action_joint_names=legs)
    runtime = load(path)
    state = random_state(4)
    cmd = runtime.step(state)
    arms = slice(12, None)
    assert np.array_equal(cmd.q[arms], G1.default_pos[arms])
    assert np.array_equal(cmd.kp[arms], G1.kp[arms]) and np.array_equal(cmd.kd[arms], G1.kd[arms])
    assert not np.allclose(cmd.q[:12], G1.default_pos[:12])  # the legs follow the policy's correction
    assert runtime.summary()["undriven_joints"] == list(NAMES[12:])
    assert runtime.driven.tolist() == [True] * 12 + [False] * 17


def test_reset_clears_last_action_and_command_and_step_resets_on_first_use(standing: Path) -> None:
    runtime = load(standing)
    state = random_state(0)
    runtime.step(state, velocity_command=np.array([1.0, 0.0, 0.0]))  # resets itself first
    runtime.step(state)
    assert runtime.tick == 2 and np.any(runtime.raw_action)
    runtime.reset(state)
    assert runtime.tick == 0
    assert not np.any(runtime.raw_action) and not np.any(runtime.velocity_command)
    assert not np.any(runtime.inputs.last_action)


def test_a_state_for_other_joints_is_a_programming_error(standing: Path) -> None:
    runtime = load(standing)
    with pytest.raises(ValueError, match="RobotState is for joints"):
        runtime.step(make_state(NAMES[::-1]))


def test_read_policy_spec_reads_without_checking(standing: Path) -> None:
    spec = read_policy_spec(standing)
    assert spec.robot.variant == "g1_29dof" and spec.extra["policy"] == "standing"


# -- refusals: unreadable files ------------------------------------------------------------------------------------


def test_a_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(PolicyLoadError, match="no such file"):
        load(tmp_path / "nope.onnx")


def test_a_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(PolicyLoadError, match="not a regular file"):
        load(tmp_path)


def test_an_empty_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "empty.onnx"
    path.write_bytes(b"")
    with pytest.raises(PolicyLoadError, match="empty") as info:
        load(path)
    assert info.value.path == str(path)


def test_corrupt_bytes_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "corrupt.onnx"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(PolicyLoadError, match="onnxruntime cannot load it"):
        load(path)


@pytest.mark.parametrize("fraction", [0.02, 0.25, 0.5, 0.75, 0.95, 0.999])
def test_a_truncated_file_is_refused(standing: Path, tmp_path: Path, fraction: float) -> None:
    data = standing.read_bytes()
    path = tmp_path / "truncated.onnx"
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(PolicyLoadError):
        load(path)


def test_an_onnx_without_metadata_is_refused(standing: Path, tmp_path: Path) -> None:
    path = rewrite_metadata(standing, tmp_path / "bare.onnx", {"producer": "someone else"})
    with pytest.raises(
        PolicyLoadError, match=r"no g1stack PolicySpec in the ONNX metadata: was it exported by g1stack"
    ):
        load(path)


def test_unreadable_metadata_is_refused(standing: Path, tmp_path: Path) -> None:
    props = policy_spec_to_metadata(read_policy_spec(standing))
    props[METADATA_KEY_SPEC] = props[METADATA_KEY_SPEC][:-10]  # cut JSON
    with pytest.raises(PolicyLoadError, match=r"metadata is unreadable.*not valid JSON"):
        load(rewrite_metadata(standing, tmp_path / "cut.onnx", props))


def test_a_model_that_cannot_run_on_the_contract_shape_is_refused(tmp_path: Path) -> None:
    # Declared input width 93, but the weight expects 94 columns: onnxruntime refuses at load or at warm-up.
    spec = standing_policy_spec(G1)
    wide = dataclasses.replace(
        spec, obs=ObsSpec((*spec.obs.terms, ObsTermSpec("phase", 1)))
    )  # 94 wide, for the weight only
    path = write_linear_policy(wide, tmp_path / "wide.onnx", np.zeros((94, 29)))
    model = onnx.load(path)
    model.graph.input[0].type.tensor_type.shape.dim[1].dim_value = spec.obs.dim
    del model.metadata_props[:]
    for key, value in policy_spec_to_metadata(spec).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, path)
    with pytest.raises(PolicyLoadError):
        load(path)


# -- refusals: contract mismatches -------------------------------------------------------------------------------


def test_another_robot_variant_is_refused(standing: Path) -> None:
    locked = g1_robot_spec("g1_29dof_waist_locked")
    with pytest.raises(ContractMismatch) as info:
        load(standing, robot=locked, backend_joint_names=locked.joint_names)
    assert info.value.field == "robot.variant"
    assert "more: robot.mode_machine, robot.joint_names" in str(info.value)


def test_a_backend_missing_a_policy_joint_is_refused(standing: Path) -> None:
    with pytest.raises(ContractMismatch, match="left_knee_joint") as info:
        load(standing, backend_joint_names=tuple(n for n in NAMES if n != "left_knee_joint"))
    assert info.value.field == "robot.joint_names"


def test_a_backend_joint_the_robot_does_not_have_is_refused(standing: Path) -> None:
    with pytest.raises(ContractMismatch, match="left_hand_thumb") as info:
        load(standing, backend_joint_names=(*NAMES, "left_hand_thumb"))
    assert info.value.field == "robot.joint_names"


def test_another_control_period_is_refused(standing: Path) -> None:
    with pytest.raises(ContractMismatch, match="100 Hz") as info:
        load(standing, control_dt=0.01)
    assert info.value.field == "control_dt"


def test_changed_robot_figures_are_refused(standing: Path, tmp_path: Path) -> None:
    spec = read_policy_spec(standing)
    kp = list(spec.robot.kp)
    kp[3] = round(kp[3], 3)  # the 3-decimal rounding other stacks suffer from
    robot = dataclasses.replace(spec.robot, kp=tuple(kp))
    with pytest.raises(ContractMismatch, match="left_knee_joint") as info:
        load(with_spec(standing, tmp_path / "kp.onnx", dataclasses.replace(spec, robot=robot)))
    assert info.value.field == "robot.kp"


def test_an_input_the_backend_cannot_produce_is_refused(tmp_path: Path) -> None:
    n = G1.num_joints
    spec = standing_policy_spec(G1)
    terms = (term_spec("base_lin_vel", num_joints=n, num_actions=n), *spec.obs.terms)
    spec = dataclasses.replace(spec, obs=ObsSpec(terms))
    path = write_linear_policy(spec, tmp_path / "linvel.onnx", np.zeros((spec.obs.dim, n)))
    with pytest.raises(ContractMismatch, match="base_lin_vel") as info:
        load(path)
    assert info.value.field == "obs.terms[0]"
    # Even a backend that lists it cannot pass it on: a RobotState has no field for it.
    with pytest.raises(ContractMismatch, match="RobotState has no field"):
        load(path, backend_provides=IMU_BACKEND | {"base_lin_vel"})


def test_an_imu_term_on_a_backend_without_imu_is_refused(standing: Path) -> None:
    with pytest.raises(ContractMismatch, match=r"base_ang_vel.*does not provide") as info:
        load(standing, backend_provides=frozenset({"joint_pos", "joint_vel"}))
    assert info.value.field == "obs.terms[0]"


def test_an_unknown_observation_term_is_refused(standing: Path, tmp_path: Path) -> None:
    spec = read_policy_spec(standing)
    doc = json.loads(policy_spec_to_metadata(spec)[METADATA_KEY_SPEC])
    doc["obs"]["terms"][0]["name"] = "base_ang_vel_filtered"
    props = {**policy_spec_to_metadata(spec), METADATA_KEY_SPEC: json.dumps(doc)}
    with pytest.raises(ContractMismatch, match="unknown observation term") as info:
        load(rewrite_metadata(standing, tmp_path / "unknown.onnx", props))
    assert info.value.field == "obs.terms[0].name"


def test_onnx_io_that_disagrees_with_the_contract_is_refused(standing: Path, tmp_path: Path) -> None:
    spec = read_policy_spec(standing)
    legs = standing_policy_spec(G1, action_joint_names=NAMES[:12])  # its graph outputs 12 actions
    legs_path = write_linear_policy(legs, tmp_path / "legs.onnx", standing_policy_weight(legs, 0.25))
    with pytest.raises(ContractMismatch) as info:
        load(with_spec(legs_path, tmp_path / "io.onnx", spec))
    assert info.value.field == "obs"  # the legs graph's input is narrower too (last_action 12 wide)
    assert "action.joint_names" in str(info.value)
    renamed = dataclasses.replace(spec, onnx_input_name="observation")
    with pytest.raises(ContractMismatch) as info:
        load(with_spec(standing, tmp_path / "renamed.onnx", renamed))
    assert info.value.field == "onnx_input_name"


def test_a_double_precision_input_is_refused(standing: Path, tmp_path: Path) -> None:
    model = onnx.load(standing)
    model.graph.input[0].type.tensor_type.elem_type = onnx.TensorProto.DOUBLE
    cast = onnx.helper.make_node("Cast", ["obs"], ["obs_f"], to=onnx.TensorProto.FLOAT)
    for node in model.graph.node:
        node.input[:] = ["obs_f" if i == "obs" else i for i in node.input]
    model.graph.node.insert(0, cast)
    onnx.save(model, tmp_path / "double.onnx")
    with pytest.raises(ContractMismatch, match=r"tensor\(double\)") as info:
        load(tmp_path / "double.onnx")
    assert info.value.field == "obs"


# -- tracking policies: the reference motion ---------------------------------------------------------------------

TRACKING_TERMS = ("motion_joint_pos", "motion_joint_vel", "base_ang_vel", "joint_pos_rel", "joint_vel", "last_action")


def motion_npz(path: Path, *, fps: float = 50.0, frames: int = 100, names: Sequence[str] = NAMES,
               anchor: bool = True, yaw_rate: float = 0.0) -> Path:  # fmt: skip
    """A synthetic clip: every joint swings ±0.1 rad about the default pose at 0.5 Hz; the anchor turns in yaw."""
    t = np.arange(frames) / fps
    default = np.array([G1.joint(n).default_pos for n in names])
    phase = 2.0 * np.pi * 0.5 * t[:, None] + np.arange(len(names))[None, :]
    arrays: dict[str, np.ndarray] = {
        "joint_names": np.array(names),
        "fps": np.array(fps),
        "joint_pos": default + 0.1 * np.sin(phase),
        "joint_vel": 0.1 * np.pi * np.cos(phase),
        "body_pos_w": np.zeros((frames, 14, 3)),  # extra keys are ignored
    }
    if anchor:
        yaw = yaw_rate * t
        arrays["anchor_pos_w"] = np.stack([0.3 * t, np.zeros(frames), np.full(frames, 0.76)], axis=1)
        arrays["anchor_quat_w"] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    np.savez(path, **arrays)
    return path


def tracking_policy(folder: Path, *, terms: Sequence[str] = TRACKING_TERMS, anchor_body: str = "pelvis",
                    fps: float = 50.0, frames: int = 100, sha256: str | None = None,
                    motion_id: str = "swing") -> tuple[Path, PolicySpec]:  # fmt: skip
    """A policy whose action is (motion_joint_pos − default) / scale: its targets are the reference pose."""
    n = G1.num_joints
    clip = folder / f"{motion_id}.npz"
    if not clip.exists():
        motion_npz(clip, fps=fps, frames=frames)
    ref = MotionRef(
        id=motion_id, sha256=sha256 or sha256_file(clip), fps=fps, num_frames=frames, anchor_body=anchor_body
    )
    spec = PolicySpec(
        robot=RobotContract.from_robot_spec(G1),
        obs=ObsSpec(tuple(term_spec(t, num_joints=n, num_actions=n) for t in terms)),
        action=ActionSpec.from_robot_spec(G1),
        control_dt=0.02,
        physics_dt=0.005,
        g1stack_version="0.1.0",
        motion=ref,
    )
    weight = np.zeros((spec.obs.dim, n))
    start = spec.obs.layout()[0].start  # motion_joint_pos comes first
    weight[start : start + n] = np.diag(1.0 / np.array(spec.action.scale))
    bias = -np.array(spec.action.offset) / np.array(spec.action.scale)
    return write_linear_policy(spec, folder / "tracker.onnx", weight, bias=bias), spec


def test_a_tracking_policy_reads_its_reference_frame_by_frame(tmp_path: Path) -> None:
    path, spec = tracking_policy(tmp_path)
    runtime = load(path)
    motion = runtime.motion
    assert motion is not None and motion.num_ticks == 100 and motion.sha256 == spec.motion.sha256  # type: ignore[union-attr]
    raw = np.load(tmp_path / "swing.npz")
    state = make_state()
    for k in range(100):
        assert runtime.motion_frame == k
        cmd = runtime.step(state)
        # Tick k reads frame k (fps = control rate): the targets are the reference pose (float32 network).
        assert np.allclose(cmd.q, raw["joint_pos"][k], atol=2e-6), k
        assert np.array_equal(runtime.inputs.motion_joint_vel[0], raw["joint_vel"][k])
        assert runtime.inputs.phase is None  # no term reads it
    assert runtime.motion_finished
    cmd = runtime.step(state)  # past the end: the last frame is held
    assert np.allclose(cmd.q, raw["joint_pos"][99], atol=2e-6)
    runtime.reset(state)
    assert runtime.motion_frame == 0 and not runtime.motion_finished


def test_a_clip_at_another_frame_rate_is_interpolated_to_the_policy_period(tmp_path: Path) -> None:
    clip = motion_npz(tmp_path / "slow.npz", fps=25.0, frames=11)  # 0.4 s
    ref = MotionRef(id="slow", sha256=sha256_file(clip), fps=25.0, num_frames=11)
    motion = load_motion(clip, ref, NAMES[::-1], control_dt=0.02)
    raw = np.load(clip)
    assert motion.num_ticks == 21  # t = 0, 0.02, …, 0.40 s
    # Tick 1 is halfway between frames 0 and 1; tick 2 is frame 1 exactly; columns in the requested order.
    assert np.allclose(motion.joint_pos[1], 0.5 * (raw["joint_pos"][0] + raw["joint_pos"][1])[::-1])
    assert np.array_equal(motion.joint_pos[2], raw["joint_pos"][1][::-1])
    assert np.array_equal(motion.joint_pos[20], raw["joint_pos"][10][::-1])
    assert not motion.joint_pos.flags.writeable


def test_phase_runs_over_the_clip(tmp_path: Path) -> None:
    path, _ = tracking_policy(tmp_path, terms=(*TRACKING_TERMS, "phase"))
    runtime = load(path)
    state = make_state()
    runtime.step(state)
    runtime.step(state)
    assert runtime.inputs.phase is not None and runtime.inputs.phase[0] == pytest.approx(1 / 100)


def test_the_reference_heading_is_aligned_with_the_robots_at_reset(tmp_path: Path) -> None:
    # The robot faces +90° (IMU yaw); the clip starts facing 0°. Training began every episode on the reference, so
    # motion_anchor_ori_b must start at the identity: [R00 R01 R10 R11 R20 R21] = [1 0 0 1 0 0].
    path, _ = tracking_policy(tmp_path, terms=(*TRACKING_TERMS, "motion_anchor_ori_b"))
    runtime = load(path)
    state = make_state()
    state.imu_quat[:] = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    runtime.step(state)
    start = runtime.spec.obs.layout()[-1].start
    assert np.allclose(runtime.obs[0, start : start + 6], [1, 0, 0, 1, 0, 0], atol=1e-6)


def test_a_missing_motion_is_refused(tmp_path: Path) -> None:
    path, _ = tracking_policy(tmp_path)
    (tmp_path / "swing.npz").unlink()
    with pytest.raises(ContractMismatch, match=r"reference motion 'swing' not found") as info:
        load(path)
    assert info.value.field == "motion"


def test_a_motion_dir_is_searched_instead_of_the_policys_folder(tmp_path: Path) -> None:
    path, _ = tracking_policy(tmp_path)
    elsewhere = tmp_path / "clips"
    elsewhere.mkdir()
    (tmp_path / "swing.npz").rename(elsewhere / "swing.npz")
    assert load(path, motion_dir=elsewhere).motion is not None


def test_another_clip_under_the_same_name_is_refused(tmp_path: Path) -> None:
    path, _ = tracking_policy(tmp_path, sha256="0" * 64)
    with pytest.raises(ContractMismatch, match="sha256") as info:
        load(path)
    assert info.value.field == "motion.sha256"


def test_a_tracking_term_without_a_motion_ref_is_refused(tmp_path: Path) -> None:
    path, spec = tracking_policy(tmp_path)
    with pytest.raises(ContractMismatch, match="read a reference motion") as info:
        load(with_spec(path, tmp_path / "nomotion.onnx", dataclasses.replace(spec, motion=None)))
    assert info.value.field == "motion"


@pytest.mark.parametrize(
    ("change", "field"),
    [({"fps": 30.0}, "motion.fps"), ({"num_frames": 120}, "motion.num_frames")],
)
def test_a_clip_that_disagrees_with_its_motion_ref_is_refused(tmp_path: Path, change: dict, field: str) -> None:
    path, spec = tracking_policy(tmp_path)
    bad = dataclasses.replace(spec, motion=dataclasses.replace(spec.motion, **change))  # type: ignore[arg-type]
    with pytest.raises(ContractMismatch) as info:
        load(with_spec(path, tmp_path / "bad.onnx", bad))
    assert info.value.field == field


def test_a_clip_missing_policy_joints_is_refused(tmp_path: Path) -> None:
    motion_npz(tmp_path / "swing.npz", names=NAMES[:12])
    path, _ = tracking_policy(tmp_path)
    with pytest.raises(ContractMismatch, match="waist_yaw_joint") as info:
        load(path)
    assert info.value.field == "motion.joint_names"


def test_an_anchor_term_needs_anchor_data_and_a_pelvis_or_torso_anchor(tmp_path: Path) -> None:
    terms = (*TRACKING_TERMS, "motion_anchor_ori_b")
    path, _ = tracking_policy(tmp_path, terms=terms, anchor_body="left_wrist_yaw_link")
    with pytest.raises(ContractMismatch, match=r"only for the pelvis .* and the torso") as info:
        load(path)
    assert info.value.field == "obs.terms[6]"
    other = tmp_path / "other"
    other.mkdir()
    motion_npz(other / "swing.npz", anchor=False)
    path, _ = tracking_policy(other, terms=terms)
    with pytest.raises(ContractMismatch, match="has no 'anchor_quat_w'"):
        load(path)
    # The anchor position term needs the robot's position in the world: no estimator yet.
    path, _ = tracking_policy(tmp_path, terms=(*TRACKING_TERMS, "motion_anchor_pos_b"))
    with pytest.raises(ContractMismatch, match="robot_anchor_pos_w"):
        load(path)


def test_a_torso_anchor_reads_the_imu_carried_up_the_waist(tmp_path: Path) -> None:
    from g1stack.contract.torso_kinematics import torso_quat_w_floats

    terms = (*TRACKING_TERMS, "motion_anchor_ori_b")
    path, _ = tracking_policy(tmp_path, terms=terms, anchor_body="torso_link")
    runtime = load(path)
    state = make_state()
    waist = {"waist_yaw_joint": 0.4, "waist_roll_joint": -0.2, "waist_pitch_joint": 0.3}
    for name, angle in waist.items():
        state.q[NAMES.index(name)] = angle
    tilt = np.array([math.cos(0.15), math.sin(0.15), 0.0, 0.0])  # pelvis rolled by 0.3 rad
    state.imu_quat[:] = tilt
    runtime.step(state)
    want = torso_quat_w_floats(tilt.tolist(), list(waist.values()))
    assert runtime.inputs.robot_anchor_quat_w[0].tolist() == list(want)
    assert runtime.inputs.base_quat_wxyz is None or runtime.inputs.base_quat_wxyz[0].tolist() == tilt.tolist()
    # The reference heading is aligned with the torso's yaw at reset (0.4 rad of waist yaw), not the pelvis's.
    assert runtime.motion is not None and runtime.motion.anchor_quat_w is not None
    aligned = runtime.inputs.motion_anchor_quat_w[0]
    yaw = math.atan2(
        2 * (aligned[0] * aligned[3] + aligned[1] * aligned[2]), 1 - 2 * (aligned[2] ** 2 + aligned[3] ** 2)
    )
    w, x, y, z = want
    assert yaw == pytest.approx(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)), abs=1e-12)


def test_a_corrupt_motion_file_with_the_right_hash_is_a_load_error(tmp_path: Path) -> None:
    clip = tmp_path / "broken.npz"
    clip.write_bytes(b"PK\x03\x04 not really a zip")
    ref = MotionRef(id="broken", sha256=sha256_file(clip), fps=50.0, num_frames=10)
    with pytest.raises(PolicyLoadError, match=r"not a readable \.npz"):
        load_motion(clip, ref, NAMES, 0.02)


# -- NaN and Inf are flagged, never hidden -------------------------------------------------------------------------


def test_non_finite_state_observation_and_action_are_flagged(standing: Path, tmp_path: Path) -> None:
    runtime = load(standing)
    state = make_state()
    state.dq[5] = np.nan
    cmd = runtime.step(state)
    assert not runtime.obs_finite and not runtime.action_finite  # NaN·0 is NaN: it reaches the action too
    assert np.isnan(cmd.q).any()

    spec = read_policy_spec(standing)
    weight = np.zeros((spec.obs.dim, 29))
    weight[0, 0] = np.inf
    nan_policy = load(write_linear_policy(spec, tmp_path / "nan.onnx", weight))
    nan_policy.step(make_state())
    assert nan_policy.obs_finite and not nan_policy.action_finite


def test_a_state_without_imu_data_makes_the_observation_non_finite(standing: Path) -> None:
    runtime = load(standing)
    runtime.step(make_state(has_imu=False))
    assert not runtime.obs_finite


# -- realtime: no allocation, timings --------------------------------------------------------------------------------


def _tick(runtime: PolicyRuntime, safety: SafetyLayer, state: RobotState) -> None:
    state.seq += 1
    cmd = runtime.step(state)
    verdict = safety.check(state, runtime.obs, runtime.raw_action, now=state.timestamp)
    safety.filter(cmd, state) if verdict.ok else safety.damping_command()


def _traced_growth(runtime: PolicyRuntime) -> tuple[int, int]:
    """(bytes retained, peak bytes above the start) over 1000 ticks of runtime + safety, after 1000 warm ones."""
    safety = SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(G1), G1)
    state = random_state(0)
    gc.collect()
    tracemalloc.start()
    try:
        for _ in range(1000):
            _tick(runtime, safety, state)
        start, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(1000):
            _tick(runtime, safety, state)
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return current - start, peak - start


def test_a_tracking_tick_allocates_nothing_that_stays(tmp_path: Path) -> None:
    # motion_anchor_ori_b's quaternion helpers (contract) build small temporaries each tick: measured peak ≈ 7.6 KB
    # above the start, nothing retained.
    path, _ = tracking_policy(tmp_path, terms=(*TRACKING_TERMS, "motion_anchor_ori_b"))
    retained, peak = _traced_growth(load(path))
    assert retained < 1024 and peak < 32 * 1024


def test_a_tick_allocates_nothing_that_stays(standing: Path) -> None:
    # tracemalloc sees Python objects and numpy array buffers, not onnxruntime's C++ arena (measured below by RSS).
    # The first traced ticks refill CPython's tuple free list (≈115 KB of `.shape` tuples, handed back by a full
    # gc.collect()): bounded, not a leak; _traced_growth measures the steady state after them.
    retained, peak = _traced_growth(load(standing))
    # Measured: growth 0 B; peak ≈ 1.3 KB above start (one tick's transient tuples, numpy scalars and floats).
    assert retained < 1024, f"{retained} bytes stayed after 1000 ticks"
    assert peak < 8 * 1024, f"peak {peak} bytes above the start"


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc")
def test_onnxruntime_does_not_grow_the_process_over_many_ticks(standing: Path) -> None:
    runtime = load(standing)
    safety = SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(G1), G1)
    state = random_state(1)
    for _ in range(500):
        _tick(runtime, safety, state)
    before = _rss_bytes()
    for _ in range(20000):
        _tick(runtime, safety, state)
    # Measured: 0 KB (onnxruntime serves a bound, fixed-shape run from its arena after warm-up).
    assert _rss_bytes() - before < 1 << 20


def test_measure_tick_reports_every_stage_and_the_ratio(standing: Path) -> None:
    runtime = load(standing)
    safety = SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(G1), G1)
    result = measure_tick(runtime, safety, make_state(), n=200, warmup=20)
    for stage in ("obs", "inference", "decode_safety", "tick", "bare_run", "bare_iobinding"):
        assert result[f"{stage}_median_us"] > 0.0
        assert result[f"{stage}_p99_us"] >= result[f"{stage}_median_us"]
    assert result["ratio_median"] == pytest.approx(result["tick_median_us"] / result["bare_run_median_us"])
    assert result["tick_median_us"] > result["inference_median_us"]
