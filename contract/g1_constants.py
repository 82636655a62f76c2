"""Unitree G1 constants: joint table, motor table and the gains derived from them.

Sources (facts, not code):
- Joint order, ranges, effort, velocity and motor models: Unitree's public G1 29-DoF description and
  SDK motor-slot order, as collected in shared/reference/g1_interface.md.
- Ankle and waist roll/pitch effort 50 N·m and speed 37 rad/s: the MuJoCo Menagerie / mjlab G1 model
  (the URDF says 35 N·m / 30 rad/s; we follow the simulator model the hardware gains were tuned with).
- Armature (reflected rotor inertia) per motor: mjlab ``g1_constants.py`` (rotor inertia × gear ratio²,
  two-stage planetary). The ankle and waist 4-bar linkages are approximated as two 5020 motors.
- Gains: natural frequency 10 Hz and damping ratio 2 (BeyondMimic, mjlab, holosoma), so that
  kp = J·ω², kd = 2·ζ·J·ω and action_scale = 0.25 · effort / kp.
- Default pose "knees bent" and pelvis height 0.76 m: mjlab ``KNEES_BENT`` keyframe.
- mode_machine codes: 5 = 29-DoF rev 1.0, 6 = 29-DoF waist-locked (Unitree SDK).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from g1stack.contract.robot_spec import JointSpec, RobotSpec

NATURAL_FREQUENCY_HZ = 10.0
"""Closed-loop natural frequency of every joint's PD loop, Hz."""
DAMPING_RATIO = 2.0
"""Damping ratio ζ of every joint's PD loop (over-damped on purpose: hides the ~ms actuation lag)."""
ACTION_SCALE_EFFORT_FRACTION = 0.25
"""A unit action moves the target by the angle at which the PD torque reaches this fraction of effort."""

OMEGA = 2.0 * math.pi * NATURAL_FREQUENCY_HZ
"""Natural frequency, rad/s."""


@dataclass(frozen=True)
class MotorModel:
    """One motor model of the G1, with the gains derived from its armature."""

    name: str
    armature: float
    """Reflected inertia at the joint, kg·m²."""

    @property
    def kp(self) -> float:
        """kp = J·ω², N·m/rad."""
        return self.armature * OMEGA**2

    @property
    def kd(self) -> float:
        """kd = 2·ζ·J·ω, N·m·s/rad."""
        return 2.0 * DAMPING_RATIO * self.armature * OMEGA


MOTORS: dict[str, MotorModel] = {
    m.name: m
    for m in (
        MotorModel("5020", 0.003609725),  # shoulders, elbows, wrist roll
        MotorModel("7520-14", 0.010177520),  # hip pitch, hip yaw, waist yaw
        MotorModel("7520-22", 0.025101925),  # hip roll, knee
        MotorModel("4010", 0.00425),  # wrist pitch/yaw
        MotorModel("2x5020", 0.007219450),  # ankle and waist roll/pitch linkages: 2 × 5020 rotor inertia
    )
}

# name, SDK slot, lower [rad], upper [rad], effort [N·m], velocity [rad/s], motor
_G1_29DOF_JOINTS: tuple[tuple[str, int, float, float, float, float, str], ...] = (
    ("left_hip_pitch_joint", 0, -2.5307, 2.8798, 88.0, 32.0, "7520-14"),
    ("left_hip_roll_joint", 1, -0.5236, 2.9671, 139.0, 20.0, "7520-22"),
    ("left_hip_yaw_joint", 2, -2.7576, 2.7576, 88.0, 32.0, "7520-14"),
    ("left_knee_joint", 3, -0.087267, 2.8798, 139.0, 20.0, "7520-22"),
    ("left_ankle_pitch_joint", 4, -0.87267, 0.5236, 50.0, 37.0, "2x5020"),
    ("left_ankle_roll_joint", 5, -0.2618, 0.2618, 50.0, 37.0, "2x5020"),
    ("right_hip_pitch_joint", 6, -2.5307, 2.8798, 88.0, 32.0, "7520-14"),
    ("right_hip_roll_joint", 7, -2.9671, 0.5236, 139.0, 20.0, "7520-22"),
    ("right_hip_yaw_joint", 8, -2.7576, 2.7576, 88.0, 32.0, "7520-14"),
    ("right_knee_joint", 9, -0.087267, 2.8798, 139.0, 20.0, "7520-22"),
    ("right_ankle_pitch_joint", 10, -0.87267, 0.5236, 50.0, 37.0, "2x5020"),
    ("right_ankle_roll_joint", 11, -0.2618, 0.2618, 50.0, 37.0, "2x5020"),
    ("waist_yaw_joint", 12, -2.618, 2.618, 88.0, 32.0, "7520-14"),
    ("waist_roll_joint", 13, -0.52, 0.52, 50.0, 37.0, "2x5020"),
    ("waist_pitch_joint", 14, -0.52, 0.52, 50.0, 37.0, "2x5020"),
    ("left_shoulder_pitch_joint", 15, -3.0892, 2.6704, 25.0, 37.0, "5020"),
    ("left_shoulder_roll_joint", 16, -1.5882, 2.2515, 25.0, 37.0, "5020"),
    ("left_shoulder_yaw_joint", 17, -2.618, 2.618, 25.0, 37.0, "5020"),
    ("left_elbow_joint", 18, -1.0472, 2.0944, 25.0, 37.0, "5020"),
    ("left_wrist_roll_joint", 19, -1.97222, 1.97222, 25.0, 37.0, "5020"),
    ("left_wrist_pitch_joint", 20, -1.61443, 1.61443, 5.0, 22.0, "4010"),
    ("left_wrist_yaw_joint", 21, -1.61443, 1.61443, 5.0, 22.0, "4010"),
    ("right_shoulder_pitch_joint", 22, -3.0892, 2.6704, 25.0, 37.0, "5020"),
    ("right_shoulder_roll_joint", 23, -2.2515, 1.5882, 25.0, 37.0, "5020"),
    ("right_shoulder_yaw_joint", 24, -2.618, 2.618, 25.0, 37.0, "5020"),
    ("right_elbow_joint", 25, -1.0472, 2.0944, 25.0, 37.0, "5020"),
    ("right_wrist_roll_joint", 26, -1.97222, 1.97222, 25.0, 37.0, "5020"),
    ("right_wrist_pitch_joint", 27, -1.61443, 1.61443, 5.0, 22.0, "4010"),
    ("right_wrist_yaw_joint", 28, -1.61443, 1.61443, 5.0, 22.0, "4010"),
)

# Default "knees bent" pose, rad; joints not listed are 0.
G1_DEFAULT_POSE: dict[str, float] = {
    "left_hip_pitch_joint": -0.312,
    "right_hip_pitch_joint": -0.312,
    "left_knee_joint": 0.669,
    "right_knee_joint": 0.669,
    "left_ankle_pitch_joint": -0.363,
    "right_ankle_pitch_joint": -0.363,
    "left_shoulder_pitch_joint": 0.2,
    "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
    "left_elbow_joint": 0.6,
    "right_elbow_joint": 0.6,
}

G1_NOMINAL_PELVIS_HEIGHT = 0.76
"""Pelvis height in the default pose, m."""

G1_JOINT_NAMES_SDK_ORDER: tuple[str, ...] = tuple(row[0] for row in _G1_29DOF_JOINTS)
"""All 29 G1 joint names in SDK motor-slot order (the canonical order of g1stack)."""

_WAIST_LOCKED_ABSENT = frozenset({"waist_roll_joint", "waist_pitch_joint"})

_VARIANTS: dict[str, tuple[int, frozenset[str], str]] = {
    # variant: (mode_machine, joints absent, description)
    "g1_29dof": (5, frozenset(), "G1 29-DoF rev 1.0"),
    "g1_29dof_waist_locked": (6, _WAIST_LOCKED_ABSENT, "G1 29-DoF with waist roll/pitch locked (27 actuated)"),
}


def _joint(row: tuple[str, int, float, float, float, float, str]) -> JointSpec:
    name, slot, lower, upper, effort, velocity, motor_name = row
    motor = MOTORS[motor_name]
    return JointSpec(
        name=name,
        sdk_index=slot,
        lower=lower,
        upper=upper,
        effort=effort,
        velocity=velocity,
        motor=motor_name,
        armature=motor.armature,
        kp=motor.kp,
        kd=motor.kd,
        action_scale=ACTION_SCALE_EFFORT_FRACTION * effort / motor.kp,
        default_pos=G1_DEFAULT_POSE.get(name, 0.0),
    )


def g1_variants() -> tuple[str, ...]:
    """Names of the G1 variants g1stack knows."""
    return tuple(_VARIANTS)


def g1_robot_spec(variant: str = "g1_29dof") -> RobotSpec:
    """The RobotSpec of a G1 variant; ValueError listing the known variants for an unknown one."""
    try:
        mode_machine, absent, description = _VARIANTS[variant]
    except KeyError:
        raise ValueError(f"unknown G1 variant {variant!r}; known: {', '.join(_VARIANTS)}") from None
    joints = tuple(_joint(row) for row in _G1_29DOF_JOINTS if row[0] not in absent)
    return RobotSpec(
        variant=variant,
        mode_machine=mode_machine,
        joints=joints,
        soft_limit_factor=0.9,
        nominal_pelvis_height=G1_NOMINAL_PELVIS_HEIGHT,
        source=f"{description}; Unitree SDK order, mjlab 1.6 armature, kp=J·ω² (10 Hz), kd=2ζJω (ζ=2)",
    )
