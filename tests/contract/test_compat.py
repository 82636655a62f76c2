"""check_policy_matches / collect_mismatches: each class of mismatch is refused with its field named."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from g1stack.contract import (
    ContractMismatch,
    MetadataError,
    ObsInputs,
    ObsSpec,
    ObsTermSpec,
    PolicySpec,
    RobotContract,
    RobotSpec,
    check_policy_matches,
    collect_mismatches,
    g1_robot_spec,
)

ALL_INPUTS = ObsInputs().__dataclass_fields__.keys()
BACKEND_INPUTS = {"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel", "last_action"}


def _with_robot(policy: PolicySpec, **changes: object) -> PolicySpec:
    return dataclasses.replace(policy, robot=dataclasses.replace(policy.robot, **changes))


def _raises(policy: PolicySpec, robot: RobotSpec, field: str, match: str, **kwargs: object) -> ContractMismatch:
    with pytest.raises(ContractMismatch, match=match) as info:
        check_policy_matches(policy, robot, **kwargs)  # type: ignore[arg-type]
    assert info.value.field == field
    return info.value


def test_a_matching_policy_passes_every_check(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    check_policy_matches(
        bm_policy,
        g1,
        control_dt=0.02,
        physics_dt=0.005,
        available_inputs=ALL_INPUTS,
        motion_sha256=bm_policy.motion.sha256 if bm_policy.motion else None,
        onnx_inputs={"obs": [1, 160]},
        onnx_outputs={"actions": ["batch", 29]},
    )
    assert collect_mismatches(bm_policy, g1) == []


def test_variant_and_mode_machine(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    _raises(_with_robot(bm_policy, variant="h1"), g1, "robot.variant", "trained for 'h1', this robot is 'g1_29dof'")
    _raises(_with_robot(bm_policy, mode_machine=6), g1, "robot.mode_machine", "expects mode_machine 6")


def test_joint_count_names_the_missing_joints(bm_policy: PolicySpec) -> None:
    locked = g1_robot_spec("g1_29dof_waist_locked")
    err = _raises(
        bm_policy,
        locked,
        "robot.variant",
        "trained for 'g1_29dof', this robot is 'g1_29dof_waist_locked'",
    )
    assert "robot.joint_names" in err.message  # "(and N more: …)" lists the other fields
    fields = [m.field for m in collect_mismatches(bm_policy, locked)]
    assert fields[:3] == ["robot.variant", "robot.mode_machine", "robot.joint_names"]
    joints = next(m for m in collect_mismatches(bm_policy, locked) if m.field == "robot.joint_names")
    assert joints.message == (
        "policy has 29 joints, robot 'g1_29dof_waist_locked' has 27; "
        "not on the robot: ['waist_roll_joint', 'waist_pitch_joint']"
    )


def test_joint_names_differ(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    names = list(bm_policy.robot.joint_names)
    names[12] = "torso_joint"
    # The action must name the renamed joint too, or the PolicySpec itself is inconsistent.
    renamed = dataclasses.replace(
        bm_policy,
        robot=dataclasses.replace(bm_policy.robot, joint_names=tuple(names)),
        action=dataclasses.replace(bm_policy.action, joint_names=tuple(names)),
    )
    _raises(renamed, g1, "robot.joint_names", r"not on the robot: \['torso_joint'\]; not in the policy: \['waist_yaw")


def test_joint_order_names_the_first_differing_index(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    order = list(g1.joint_names)
    order[3], order[4] = order[4], order[3]
    reordered = dataclasses.replace(bm_policy, robot=RobotContract.from_robot_spec(g1, order))
    _raises(
        reordered,
        g1,
        "robot.joint_names",
        r"joint order differs at index 3: policy has 'left_ankle_pitch_joint', robot has 'left_knee_joint'",
    )
    # Deploy maps by name when told to; the figures are still compared joint by joint.
    assert collect_mismatches(reordered, g1, allow_reorder=True) == []


@pytest.mark.parametrize(
    ("label", "joint", "value", "match"),
    [
        ("default_pos", 3, 0.7, r"joint 'left_knee_joint': policy 0\.7 rad, robot 0\.669 rad"),
        ("kp", 0, 40.0, r"joint 'left_hip_pitch_joint': policy 40\.0 N·m/rad, robot 40\.17\d+ N·m/rad"),
        ("kd", 28, 1.0, r"joint 'right_wrist_yaw_joint': policy 1\.0 N·m·s/rad, robot 1\.06\d+ N·m·s/rad"),
        ("effort", 5, 35.0, r"joint 'left_ankle_roll_joint': policy 35\.0 N·m, robot 50\.0 N·m"),
        ("lower", 3, -0.087, r"policy -0\.087 rad, robot -0\.087267 rad"),
        ("upper", 3, 2.88, r"policy 2\.88 rad, robot 2\.8798 rad"),
    ],
)
def test_figures_beyond_tolerance_name_the_joint_and_both_values(
    bm_policy: PolicySpec, g1: RobotSpec, label: str, joint: int, value: float, match: str
) -> None:
    values = list(getattr(bm_policy.robot, label))
    values[joint] = value
    _raises(_with_robot(bm_policy, **{label: tuple(values)}), g1, f"robot.{label}", match)


def test_three_decimal_rounding_is_caught_but_float_noise_is_not(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    # The classic CSV-metadata failure: kp written with 3 decimals.
    rounded = _with_robot(bm_policy, kp=tuple(round(k, 3) for k in bm_policy.robot.kp))
    err = _raises(rounded, g1, "robot.kp", r"more joints differ")
    assert "joint 'left_hip_pitch_joint'" in err.message
    nudged = _with_robot(bm_policy, kp=tuple(k * (1 + 1e-12) for k in bm_policy.robot.kp))
    assert collect_mismatches(nudged, g1) == []
    assert collect_mismatches(rounded, g1, rtol=1e-3) == []


def test_control_and_physics_dt(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    _raises(
        bm_policy, g1, "control_dt", r"trained at 0\.02 s \(50 Hz\), deploy runs at 0\.01 s \(100 Hz\)", control_dt=0.01
    )
    _raises(bm_policy, g1, "physics_dt", r"trained at 0\.005 s \(200 Hz\), deploy runs at 0\.002 s", physics_dt=0.002)
    check_policy_matches(bm_policy, g1, control_dt=1 / 50)


def test_unknown_term_and_wrong_size(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    terms = list(bm_policy.obs.terms)
    terms[5] = ObsTermSpec("imu_temperature", 1)
    unknown = dataclasses.replace(bm_policy, obs=ObsSpec(tuple(terms)))
    _raises(unknown, g1, "obs.terms[5].name", "unknown observation term 'imu_temperature'; known terms: ")
    terms = list(bm_policy.obs.terms)
    terms[6] = ObsTermSpec("joint_pos_rel", 27)
    short = dataclasses.replace(bm_policy, obs=ObsSpec(tuple(terms)))
    _raises(short, g1, "obs.terms[6].size", r"term 'joint_pos_rel' has size 27 in the policy, but 29 \(num_joints\)")


def test_term_needing_an_input_the_backend_lacks(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    available = BACKEND_INPUTS | {"robot_anchor_pos_w", "robot_anchor_quat_w"} | {"motion_joint_pos"}
    available |= {"motion_joint_vel", "motion_anchor_pos_w", "motion_anchor_quat_w"}
    _raises(
        bm_policy,
        g1,
        "obs.terms[4]",
        "observation term 'base_lin_vel' needs base_lin_vel, which this backend does not provide",
        available_inputs=available,
    )


def test_reference_motion_required_but_not_loaded(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    available = set(ALL_INPUTS) - {
        "motion_joint_pos",
        "motion_joint_vel",
        "motion_anchor_pos_w",
        "motion_anchor_quat_w",
    }
    _raises(
        bm_policy,
        g1,
        "motion",
        "policy needs reference motion 'cmu_walk'.*and none is loaded",
        available_inputs=available,
    )
    _raises(bm_policy, g1, "motion.sha256", "trained on motion 'cmu_walk' with sha256 0123", motion_sha256="f" * 64)
    # A tracking term in a policy that records no motion is a broken contract.
    _raises(
        dataclasses.replace(bm_policy, motion=None), g1, "motion", r"read a reference motion, but the policy has none"
    )


def test_onnx_io_shapes(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    ok_out = {"actions": [1, 29]}
    _raises(
        bm_policy, g1, "onnx_input_name", r"no input 'obs': \['observations'\]", onnx_inputs={"observations": [1, 160]}
    )
    _raises(bm_policy, g1, "obs", r"shape \[1, 154\], the contract says \(batch, 160\)", onnx_inputs={"obs": [1, 154]})
    _raises(
        bm_policy,
        g1,
        "onnx_input_name",
        r"inputs \['time_step'\] besides 'obs'",
        onnx_inputs={"obs": [1, 160], "time_step": [1, 1]},
    )
    _raises(
        bm_policy, g1, "action.joint_names", r"output 'actions' has shape \[1, 23\]", onnx_outputs={"actions": [1, 23]}
    )
    check_policy_matches(bm_policy, g1, onnx_inputs={"obs": ["N", 160]}, onnx_outputs=ok_out)


def test_a_runners_observation_and_action_layout_compare_field_by_field(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    # An eval env builds its own ObsSpec / ActionSpec: every field that differs is named by its dotted path.
    check_policy_matches(bm_policy, g1, obs=bm_policy.obs, action=bm_policy.action, runner="the eval env")
    terms = list(bm_policy.obs.terms)
    terms[1] = dataclasses.replace(terms[1], scale=0.5 if terms[1].scale != 0.5 else 0.25)
    obs = ObsSpec(tuple(terms), bm_policy.obs.history_layout)
    kp = list(bm_policy.action.kp)
    kp[3] += 1.0
    action = dataclasses.replace(bm_policy.action, kp=tuple(kp))
    found = collect_mismatches(bm_policy, g1, obs=obs, action=action, runner="the eval env")
    assert [m.field for m in found] == ["obs.terms[1].scale", "action.kp"]
    assert f"(term {terms[1].name!r})" in found[0].message and "the eval env has 0." in found[0].message
    assert f"first at index 3: {kp[3]!r} vs {bm_policy.action.kp[3]!r}" in found[1].message
    fewer = ObsSpec(tuple(terms[:-1]), bm_policy.obs.history_layout)
    _raises(bm_policy, g1, "obs.terms", r"the eval env has \[.*\], the policy \[", obs=fewer, runner="the eval env")
    _raises(bm_policy, g1, "control_dt", r"0\.02 s \(50 Hz\), the eval env runs at 0\.01 s", control_dt=0.01,
            runner="the eval env")  # fmt: skip


def test_collect_returns_every_mismatch_and_check_raises_the_first(bm_policy: PolicySpec, g1: RobotSpec) -> None:
    broken = _with_robot(bm_policy, variant="h1", kd=tuple(0.0 for _ in bm_policy.robot.kd))
    found = collect_mismatches(broken, g1, control_dt=0.01, available_inputs=BACKEND_INPUTS)
    fields = [m.field for m in found]
    assert fields[:3] == ["robot.variant", "robot.kd", "control_dt"]
    assert "obs.terms[4]" in fields
    assert "motion" in fields
    assert all(isinstance(m, ContractMismatch) for m in found)
    err = _raises(broken, g1, "robot.variant", rf"and {len(found) - 1} more: robot\.kd, control_dt", control_dt=0.01,
                  available_inputs=BACKEND_INPUTS)  # fmt: skip
    assert str(err).startswith("robot.variant: policy was trained for 'h1'")


def test_errors_survive_pickling() -> None:
    # Vectorised training envs and the deploy daemon's worker processes pass errors between processes.
    for err in (ContractMismatch("robot.kp", "differs"), MetadataError("obs.terms[0].size", "missing")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err)
        assert (back.field, back.message, str(back)) == (err.field, err.message, str(err))
