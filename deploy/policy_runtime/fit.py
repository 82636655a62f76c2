"""Whether a policy fits this backend: its joints, and where each observation input it needs would come from.

``contract.compat`` compares a policy with the robot; this adds what only deploy knows: which ObsInputs fields a
RobotState, the runtime itself, the policy's gait clock or its reference motion fill (``STATE_INPUTS``,
``RUNTIME_INPUTS``, ``CLOCK_INPUTS``, the motion inputs), and which anchor bodies deploy can orient (the pelvis from
the IMU, the torso from the IMU and the waist joints). Every problem is a ContractMismatch naming its field.
"""

from __future__ import annotations

from g1stack.contract.errors import ContractMismatch, JointMapError
from g1stack.contract.joint_map import JointMap
from g1stack.contract.obs_terms import MOTION_INPUTS, OBS_TERMS
from g1stack.contract.policy_spec import PolicySpec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy.policy_runtime.motion_table import MotionReference

STATE_INPUTS: dict[str, str] = {
    "joint_pos": "q",
    "joint_vel": "dq",
    "base_quat_wxyz": "imu_quat",
    "base_ang_vel": "imu_gyro",
}
"""ObsInputs fields the runtime fills from a RobotState (field → its attribute) when the backend provides them."""

RUNTIME_INPUTS = frozenset({"last_action", "velocity_command"})
"""ObsInputs fields the runtime itself holds: the previous raw action and the commanded base velocity."""

CLOCK_INPUTS = frozenset({"gait_phase"})
"""ObsInputs fields the runtime steps from the policy's own clock (PolicySpec.gait_clock) every tick."""

IMU_INPUTS = frozenset({"base_quat_wxyz", "base_ang_vel"})
"""ObsInputs fields that come from the IMU (NaN when a state arrives with ``has_imu`` False)."""

PELVIS_BODIES = frozenset({"pelvis"})
"""Anchor bodies whose orientation is the base IMU's (the G1's main IMU sits in the pelvis)."""
WAIST_JOINTS = ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
"""The joints between the pelvis and the torso, in the order the torso kinematics takes their angles."""
TORSO_BODIES = frozenset({"torso_link"})
"""Anchor bodies whose orientation deploy computes from the pelvis IMU and the waist joints (forward kinematics,
``contract.torso_kinematics``)."""


def anchor_body_of(spec: PolicySpec) -> str:
    """The body the policy's anchor terms read ("" when none): from its MotionRef or its graph reference."""
    if spec.motion is not None:
        return spec.motion.anchor_body
    if spec.onnx_reference is not None:
        return spec.onnx_reference.anchor_body
    return ""


def backend_joint_mismatches(spec: PolicySpec, robot: RobotSpec, names: tuple[str, ...]) -> list[ContractMismatch]:
    """The backend's joints ``names`` against the policy's (each must be fed) and the robot's (each must exist)."""
    out = []
    try:
        JointMap.between(names, spec.robot.joint_names, allow_extra=True)
    except JointMapError as exc:
        out.append(ContractMismatch("robot.joint_names", f"the backend's joints cannot feed the policy: {exc}"))
    on_robot = set(robot.joint_names)
    unknown = [n for n in names if n not in on_robot]
    if unknown:
        out.append(
            ContractMismatch(
                "robot.joint_names",
                f"the backend drives joints {unknown} that robot {robot.variant!r} does not have; "
                "the runtime has no default pose or gains for them",
            )
        )
    return out


def unavailable_reason(
    name: str, backend_provides: frozenset[str], spec: PolicySpec, motion: MotionReference | None
) -> str | None:
    """Why the runtime cannot fill ObsInputs field ``name`` (None if it can)."""
    if name in RUNTIME_INPUTS:
        return None
    if name in CLOCK_INPUTS:
        return None if spec.gait_clock is not None else "which deploy steps only from the policy's gait_clock (none)"
    if name in STATE_INPUTS:
        if name in backend_provides:
            return None
        return f"which this backend does not provide (it provides {sorted(backend_provides)})"
    if name == "phase":
        return None if motion is not None else "which deploy derives only from a reference motion (time / duration)"
    if name == "robot_anchor_quat_w":
        anchor = anchor_body_of(spec)
        if anchor in PELVIS_BODIES or anchor in TORSO_BODIES:
            if "base_quat_wxyz" in backend_provides:
                return None
            return f"the {anchor} orientation, which needs the pelvis IMU this backend does not provide"
        return (
            f"the orientation of anchor body {anchor!r}, which deploy derives only for the pelvis (the IMU) and the "
            f"torso (the IMU and the waist joints) anchors: {sorted(PELVIS_BODIES | TORSO_BODIES)}"
        )
    if name in MOTION_INPUTS:
        if motion is None:
            return "a reference motion, and none is loaded"
        key = {"motion_anchor_pos_w": "anchor_pos_w", "motion_anchor_quat_w": "anchor_quat_w"}.get(name)
        if key is not None and getattr(motion, key) is None:
            return f"reference motion {motion.ref.id!r}, whose file {motion.path.name} has no {key!r}"
        return None
    listed = " (the backend lists it, but a RobotState has no field to carry it)" if name in backend_provides else ""
    return f"which deploy cannot produce: no backend state or estimator fills it yet{listed}"


def obs_input_mismatches(
    spec: PolicySpec, backend_provides: frozenset[str], motion: MotionReference | None
) -> list[ContractMismatch]:
    """One ContractMismatch ``obs.terms[i]`` per observation term that needs an input the runtime cannot fill (its
    first such input). Unknown terms and missing motions are left to the problems reported elsewhere."""
    out = []
    for i, term in enumerate(spec.obs.terms):
        known = OBS_TERMS.get(term.name)
        if known is None:
            continue  # reported by collect_mismatches as obs.terms[i].name
        for name in known.requires:
            if name in MOTION_INPUTS and spec.motion is None and spec.onnx_reference is None:
                continue  # reported by collect_mismatches as "motion"
            if name in MOTION_INPUTS and motion is None:
                continue  # the motion file's own problem is already listed
            reason = unavailable_reason(name, backend_provides, spec, motion)
            if reason is not None:
                out.append(
                    ContractMismatch(f"obs.terms[{i}]", f"observation term {term.name!r} needs {name}: {reason}")
                )
                break
    return out
