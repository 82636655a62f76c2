"""One simulated GO-M8010-6 motor: its mounting, its firmware state (mode, bootloader, last reply, a stuck
encoder) and its own scalar joint ↔ rotor conversion, written apart from the backend's JointMotorMap on purpose."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from g1stack.hw_drivers.backends.serial_gom8010 import MotorConfig
from g1stack.hw_drivers.codecs import gom8010 as go

SPEED_LSB = go.SDK_TWO_PI / 256
"""Quantum of the reply's speed field, rotor rad/s."""
TORQUE_LSB = 1.0 / 256
"""Quantum of the reply's torque field, rotor N·m."""


@dataclass(eq=False)
class _Motor:
    """One simulated motor: its mounting and its firmware state."""

    cfg: MotorConfig
    plant_idx: np.ndarray
    """Shape (1,): the joint's index in the plant."""
    log_idx: int
    """The joint's index in ``received``."""
    mode: int = go.GoMode.BRAKE
    boot: bool = False
    """In the bootloader: control frames are ignored, bootloader frames are served."""
    enabled: bool | None = None
    last_reply: bytes = b""
    stuck: tuple[float, float] | None = None
    log_sel: np.ndarray = field(init=False, repr=False)
    """Shape (1,): ``log_idx`` as the index array CommandLog takes."""

    def __post_init__(self) -> None:
        self.log_sel = np.array([self.log_idx], dtype=np.int64)

    # Joint ↔ rotor, written independently of the backend's vectorised RotorMap (through the codec's helpers) so
    # that a sign or scale mistake on either side shows up in the tests instead of cancelling out.
    def command_to_joint(self, cmd: go.GoCommand) -> tuple[float, float, float, float, float]:
        """Rotor command → joint side (q rad, dq rad/s, tau N·m, kp N·m/rad, kd N·m·s/rad)."""
        c, r = self.cfg, self.cfg.gear_ratio
        q_out, dq_out, tau_out = go.rotor_to_joint(cmd.q, cmd.dq, cmd.tau, r)
        return (
            c.zero_offset + c.direction * q_out,
            c.direction * dq_out,
            c.direction * tau_out,
            cmd.kp * r * r,
            cmd.kd * r * r,
        )

    def state_to_rotor(self, q: float, dq: float, tau: float) -> tuple[float, float, float]:
        """Joint state (rad, rad/s, N·m) → what the rotor's sensors read (q, dq, tau), rotor side."""
        c = self.cfg
        q_r, dq_r, tau_r, _kp, _kd = go.joint_to_rotor(
            c.direction * (q - c.zero_offset), c.direction * dq, c.direction * tau, 0.0, 0.0, c.gear_ratio
        )
        return q_r, dq_r, tau_r
