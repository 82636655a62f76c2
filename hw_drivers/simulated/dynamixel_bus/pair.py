"""The dynamixel simulated pair: a DynamixelBackend (built, not configured) on a started DynamixelBus, with the
default Dex3-style hand servos and their plant."""

from __future__ import annotations

from typing import Any

import numpy as np

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.backends import dynamixel as dxl
from g1stack.hw_drivers.plant import JointSpacePlant, Plant
from g1stack.hw_drivers.profile import load_profile, parse_options
from g1stack.hw_drivers.simulated.dynamixel_bus.bus import DynamixelBus
from g1stack.hw_drivers.simulated.dynamixel_bus.servo import SERVO_FRICTION, SERVO_LINK_INERTIA
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError

SIM_READ_TIMEOUT_S = 0.02
"""The pair's default timing.read_timeout_s, s. The replies of this bus arrive in ~0.3 ms, but its emulator is a
thread of the test process: on shared CI cores it is sometimes descheduled for more than the 5 ms a real profile
uses, which would read as a servo timeout. (A stalled backend thread is harmless: replies already waiting are
parsed whatever the deadline.) Pass ``timing={"read_timeout_s": …}`` to test with another."""

# Dex3-1-style hand joints (Unitree's G1 hand naming), 7 per hand. Ranges are Dex3-like, rad, not official
# figures: check them against your hand's URDF.
DEX3_STYLE_JOINTS: dict[str, tuple[float, float]] = {
    "left_hand_thumb_0_joint": (-1.0472, 1.0472),
    "left_hand_thumb_1_joint": (-0.7243, 1.0472),
    "left_hand_thumb_2_joint": (0.0, 1.7453),
    "left_hand_middle_0_joint": (-1.5708, 0.0),
    "left_hand_middle_1_joint": (-1.7453, 0.0),
    "left_hand_index_0_joint": (-1.5708, 0.0),
    "left_hand_index_1_joint": (-1.7453, 0.0),
    "right_hand_thumb_0_joint": (-1.0472, 1.0472),
    "right_hand_thumb_1_joint": (-1.0472, 0.7243),
    "right_hand_thumb_2_joint": (-1.7453, 0.0),
    "right_hand_middle_0_joint": (0.0, 1.5708),
    "right_hand_middle_1_joint": (0.0, 1.7453),
    "right_hand_index_0_joint": (0.0, 1.5708),
    "right_hand_index_1_joint": (0.0, 1.7453),
}


G1_JOINT_MODEL = "xm540-w270"
"""Servo model for G1 joints put on a Dynamixel bus (a wrist, say): 10.6 N·m, the strongest in the table."""


def default_servos(joint_names: tuple[str, ...]) -> list[dict[str, Any]]:
    """Servo entries (profile form) for ``joint_names``: the left hand on ids 1–7, the right on 11–17 (mirrored,
    direction −1), all XL330-M288; other joints on ids 21, 22, … (G1 joints on G1_JOINT_MODEL)."""
    names, g1 = list(DEX3_STYLE_JOINTS), set(g1_robot_spec().joint_names)
    servos, extra_id = [], 21
    for joint in joint_names:
        model = G1_JOINT_MODEL if joint in g1 else "xl330-m288"
        if joint in DEX3_STYLE_JOINTS:
            k = names.index(joint)
            sid, direction = (1 + k, 1) if k < 7 else (11 + k - 7, -1)
        else:
            sid, direction, extra_id = extra_id, 1, extra_id + 1
        servos.append({"joint": joint, "id": sid, "model": model, "direction": direction})
    return servos


_OPTIONS = {"baudrate", "servos", "timing", "inertia", "friction", "extra_joints", "backend_options", "baud_check"}


def simulated_pair(
    *, joint_names: tuple[str, ...] | None = None, seed: int = 0, plant: Plant | None = None, **options: Any
) -> SimPair:
    """A DynamixelBackend (built, not configured) on a started simulated bus.

    Default: the 14 Dex3-style hand joints of DEX3_STYLE_JOINTS on one bus (XL330-M288 servos), a JointSpacePlant
    for them (inertia SERVO_LINK_INERTIA, effort the stall torque). G1 joints keep their RobotSpec limits, and
    when every joint is a G1 joint the default plant is the fixed-base MuJoCo G1 (make_g1_plant).

    Options: ``baudrate``, ``servos`` (the profile's servo list, replacing the defaults), ``timing`` (profile
    timing keys; read_timeout_s defaults to SIM_READ_TIMEOUT_S), ``extra_joints`` (limits of joints that are
    neither Dex3-style nor G1 joints), ``inertia`` and ``friction`` (of the default plant), ``backend_options``
    (other keys of the profile's ``options``, e.g. ``slow_poll_s``), ``baud_check`` (see DynamixelBus).
    """
    unknown = sorted(set(options) - _OPTIONS)
    if unknown:
        raise HardwareError(f"dynamixel simulated_pair: unknown option(s) {unknown}; known: {sorted(_OPTIONS)}")
    names = tuple(joint_names) if joint_names is not None else tuple(DEX3_STYLE_JOINTS)
    raw_servos = options.get("servos") or default_servos(names)
    servos = [parse_options(dxl.ServoConfig, s, f"simulated_pair servos[{k}]") for k, s in enumerate(raw_servos)]
    robot = g1_robot_spec()
    extra = {n: {"lower": lo, "upper": hi} for n, (lo, hi) in DEX3_STYLE_JOINTS.items() if n in names}
    extra.update({n: {"lower": -1.5, "upper": 1.5} for n in names if n not in extra and n not in robot.joint_names})
    by_joint = {s.joint: s for s in servos}
    for n, limits in extra.items():
        model = dxl.X_SERIES_MODELS[by_joint[n].model] if n in by_joint else dxl.X_SERIES_MODELS["xl330-m288"]
        scale = by_joint[n].scale if n in by_joint else 1.0
        limits.update(velocity=model.no_load_speed_rad_s * scale, effort=model.stall_torque_nm / scale)
    extra.update(options.get("extra_joints", {}))
    if plant is None and all(n in robot.joint_names for n in names):
        from g1stack.hw_drivers.mujoco_plant import make_g1_plant  # imports mujoco: only for G1 joints

        plant = make_g1_plant(names)
    if plant is None:
        figures = {n: extra.get(n) or {"lower": float(robot.joint(n).lower), "upper": float(robot.joint(n).upper),
                                       "effort": float(robot.joint(n).effort)} for n in names}  # fmt: skip
        lower = np.array([figures[n]["lower"] for n in names])
        upper = np.array([figures[n]["upper"] for n in names])
        # Reflected through the joint's scale, so a linear gripper (scale in m/rad) behaves like a finger.
        scale2 = np.array([by_joint[n].scale if n in by_joint else 1.0 for n in names]) ** 2
        plant = JointSpacePlant(
            names,
            inertia=options.get("inertia", SERVO_LINK_INERTIA) / scale2,
            effort=np.array([figures[n]["effort"] for n in names]),
            friction=options.get("friction", SERVO_FRICTION) / scale2,
            dt=0.001,
            q0=np.clip(0.0, lower, upper),
        )
    baudrate = int(options.get("baudrate", 4_000_000))
    device = DynamixelBus(
        servos, plant, joint_names=names, baudrate=baudrate, seed=seed, baud_check=bool(options.get("baud_check"))
    )
    device.start()
    try:
        profile = load_profile({
            "backend": "dynamixel",
            "joints": list(names),
            "extra_joints": extra,
            "timing": {"read_timeout_s": SIM_READ_TIMEOUT_S, **options.get("timing", {})},
            "options": {"device": device.port, "baudrate": baudrate, "servos": list(raw_servos),
                        **options.get("backend_options", {})},
        })  # fmt: skip
        backend = dxl.DynamixelBackend.from_profile(profile)
    except BaseException:
        device.stop()
        raise
    scale = max(s.scale for s in servos)
    notes = {"port": device.port, "q_tolerance": dxl.RAD_PER_TICK * scale, "quantum_rad": dxl.RAD_PER_TICK}
    return SimPair(backend=backend, device=device, plant=plant, lock_step=True, notes=notes)
