"""The serial simulated pair: the GO-M8010 backend (built, not configured) on a started GoM8010Bus, with the
G1's default port split and mounting."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.backends.serial_gom8010 import (
    MAX_MOTORS_PER_PORT,
    GoM8010Backend,
    GoM8010Options,
    MotorConfig,
    PortConfig,
)
from g1stack.hw_drivers.base import BackendTiming
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.plant import JointSpacePlant, Plant
from g1stack.hw_drivers.simulated.gom8010_bus.bus import GoM8010Bus
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError, JointLimits

_LEGS_AND_WAIST = ("hip", "knee", "ankle", "waist")


def default_port_split(joint_names: Sequence[str]) -> list[list[str]]:
    """G1 joints onto ports: legs + waist on the first, arms on the second (the 29 G1 joints: 15 + 14).

    Joints beyond 15 on a port (a larger custom robot) spill onto further ports of up to 15.
    """
    legs = [n for n in joint_names if any(k in n for k in _LEGS_AND_WAIST)]
    arms = [n for n in joint_names if n not in legs]
    ports = []
    for group in (legs, arms):
        for i in range(0, len(group), MAX_MOTORS_PER_PORT):
            ports.append(group[i : i + MAX_MOTORS_PER_PORT])
    return [p for p in ports if p]


def simulated_pair(
    *,
    joint_names: tuple[str, ...] | None = None,
    seed: int = 0,
    plant: Plant | None = None,
    ports: Sequence[Sequence[str]] | None = None,
    mounting: str = "varied",
    **options: Any,
) -> SimPair:
    """The serial backend (built, not configured) on simulated GO-M8010-6 motors, device started.

    Args:
        joint_names: G1 joints to drive (default: all 29).
        seed: seed of the fault draws, the sensor noise and the ``varied`` zero offsets.
        plant: the physics (default: the MuJoCo G1 with its pelvis held, ``make_g1_plant``).
        ports: joint names per port (default: :func:`default_port_split`); ids 0, 1, … in that order.
        mounting: ``"varied"`` (right-side motors mounted reversed, direction −1, and zero offsets drawn in
            ±0.3 rad, so that the conformance runs exercise the mapping) or ``"plain"`` (direction +1, offset 0).
        options: keyword arguments of :func:`pair_for_motors` (``echo_tx``, ``noise_lsb``, ``reply_timeout_s``,
            ``timing``, ``record_raw``, ``wire_baud``) and GoM8010Options fields (``max_temperature_c``,
            ``frozen_replies``, …).
    """
    robot = g1_robot_spec()
    names = tuple(joint_names) if joint_names is not None else robot.joint_names
    unknown = [n for n in names if n not in robot.joint_names]
    if unknown:
        raise HardwareError(f"serial simulated_pair: {unknown} are not G1 joints")
    if mounting not in ("varied", "plain"):
        raise HardwareError(f"serial simulated_pair: mounting must be 'varied' or 'plain', got {mounting!r}")
    split = [list(p) for p in ports] if ports is not None else default_port_split(names)
    if sorted(n for p in split for n in p) != sorted(names):
        raise HardwareError("serial simulated_pair: ports must list every joint exactly once")
    rng = np.random.default_rng(seed)
    varied = mounting == "varied"
    motor_ports = [
        [
            MotorConfig(
                joint=name,
                id=k,
                direction=-1 if varied and name.startswith("right_") else 1,
                zero_offset=round(float(rng.uniform(-0.3, 0.3)), 3) if varied else 0.0,
            )
            for k, name in enumerate(group)
        ]
        for group in split
    ]
    return pair_for_motors(motor_ports, joint_names=names, plant=plant, seed=seed, **options)


def pair_for_motors(
    motor_ports: Sequence[Sequence[MotorConfig]],
    *,
    joint_names: tuple[str, ...] | None = None,
    plant: Plant | None = None,
    limits: JointLimits | None = None,
    seed: int = 0,
    echo_tx: bool = False,
    noise_lsb: float = 2.0,
    reply_timeout_s: float = 0.02,
    timing: BackendTiming | None = None,
    record_raw: int = 0,
    wire_baud: float | None = None,
    **options: Any,
) -> SimPair:
    """The serial backend on simulated motors described motor by motor (each port's MotorConfigs).

    Args:
        motor_ports: the motors of each port; the device mounts them exactly as the backend is told they are.
        joint_names: the backend's joints, in its order (default: the motors' joints, port by port).
        plant: the physics (default: the MuJoCo G1, pelvis held).
        limits: the backend's limits (default: the G1's for ``joint_names``).
        seed: seed of the fault draws and the noise.
        echo_tx, noise_lsb, record_raw, wire_baud: see :class:`GoM8010Bus`.
        reply_timeout_s: the backend's per-motor reply timeout, s. Larger than on hardware: the simulated motors
            run on a Python thread, and a thread woken by its pty can wait for the GIL up to the interpreter's
            5 ms switch interval (twice in an exchange), more on a loaded machine.
        timing: the backend's timing (default: read_timeout_s 50 ms for the same reason, other fields default).
        options: other GoM8010Options fields.
    """
    names = tuple(joint_names) if joint_names is not None else tuple(m.joint for p in motor_ports for m in p)
    if limits is None:
        limits = JointLimits.from_robot_spec(g1_robot_spec(), names)
    if plant is None:
        plant = _default_plant(names)
    device = GoM8010Bus(
        plant, motor_ports, names, echo_tx=echo_tx, noise_lsb=noise_lsb, seed=seed, record_raw=record_raw,
        wire_baud=wire_baud,
    )  # fmt: skip
    try:
        port_cfgs = tuple(
            PortConfig(device=path, motors=tuple(row)) for path, row in zip(device.paths, motor_ports, strict=True)
        )
        try:
            backend_options = GoM8010Options(ports=port_cfgs, reply_timeout_s=reply_timeout_s, **options)
        except (TypeError, ValueError) as exc:
            raise HardwareError(f"serial simulated pair: {exc}") from None
        backend = GoM8010Backend(
            limits, backend_options, timing=timing if timing is not None else BackendTiming(read_timeout_s=0.05)
        )
        device.start()
    except BaseException:
        device.stop()
        raise
    gear = np.array([m.gear_ratio for p in motor_ports for m in p])
    return SimPair(
        backend=backend,
        device=device,
        plant=plant,
        lock_step=True,
        settle_s=0.0005,
        notes={
            "transport": "pty",
            "ports": [[m.joint for m in p] for p in motor_ports],
            # One quantum of the reply's position field, joint side (plus float32 and 2π-constant rounding).
            "q_tolerance": float(np.max(go.SDK_TWO_PI / 32768 / gear)) * 1.01,
            "reply_timeout_s": reply_timeout_s,
        },
    )


def _default_plant(joint_names: tuple[str, ...]) -> Plant:
    """The MuJoCo G1 (pelvis fixed); a JointSpacePlant with the G1 efforts if MuJoCo's plant is unavailable."""
    try:
        from g1stack.hw_drivers.mujoco_plant import make_g1_plant
    except ImportError:  # pragma: no cover - the MuJoCo plant is part of the core install
        robot = g1_robot_spec()
        effort = np.array([robot.joint(n).effort for n in joint_names])
        return JointSpacePlant(joint_names, effort=effort)
    return make_g1_plant(joint_names)
