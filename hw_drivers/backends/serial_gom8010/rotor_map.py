"""Joint ↔ rotor for GO-M8010-6 motors: the shared JointMotorMap plus what the codec can carry, joint side.

Everything on the bus is rotor side; per motor ``direction`` s = ±1, ``zero_offset`` q₀ (joint rad: the joint angle at
which the rotor reads 0) and ``gear_ratio`` r::

    q_rotor = s·r·(q − q₀)    dq_rotor = s·r·dq    tau_rotor = s·tau / r    kp_rotor = kp / r²    kd_rotor = kd / r²
    q = q₀ + s·q_rotor / r    dq = s·dq_rotor / r    tau_est = s·r·tau_rotor

The gains follow from the motor law at the rotor, τ_r = τ_ff,r + kp_r·(θ*_r − θ_r) + kd_r·(ω*_r − ω_r), and the
gearbox, τ = s·r·τ_r, θ_r = s·r·(q − q₀): τ = s·r·τ_ff,r + kp_r·r²·(q* − q) + kd_r·r²·(dq* − dq), hence
kp = kp_r·r² and kd = kd_r·r² (s² = 1: a gain has no direction). The formulas are
:mod:`g1stack.hw_drivers.backends.joint_map`'s, shared with the CAN and Dynamixel backends.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from g1stack.hw_drivers.backends.joint_map import FloatArray, JointMotorMap
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.types import JointLimits

_SAFETY = 1.0 - 1e-9
"""Joint limits derived from the codec bounds stay this fraction inside them, so that float rounding in the
joint → rotor conversion can never push a value past a bound the codec would clamp."""


class RotorMap(JointMotorMap):
    """Vectorised joint ↔ rotor conversion for a set of motors (:class:`JointMotorMap` with the codec's bounds).

    Args:
        direction: ±1 per motor. Shape: (n,).
        zero_offset: joint angle at rotor 0, rad. Shape: (n,).
        gear_ratio: rotor turns per joint turn. Shape: (n,).
    """

    def take(self, idx: npt.NDArray[np.int64]) -> RotorMap:
        """The map of motors ``idx`` in that order (e.g. bus order from joint order). Shape: idx (m,)."""
        return RotorMap(self.direction[idx], self.zero_offset[idx], self.gear_ratio[idx])

    def command_to_rotor(
        self, q: FloatArray, dq: FloatArray, tau: FloatArray, kp: FloatArray, kd: FloatArray, out: FloatArray
    ) -> None:
        """Joint-side command → rotor side, into ``out`` rows (q, dq, tau, kp, kd). Shapes: (n,) → out (5, n)."""
        self.command_to_motor(q, dq, tau, kp, kd, out)

    def joint_bounds(self) -> dict[str, np.ndarray]:
        """What the codec can carry, joint side: {q_lower, q_upper, velocity, effort, kp_max, kd_max}, (n,) each."""
        r, q0 = self.gear_ratio, self.zero_offset
        return {
            "q_lower": q0 - go.Q_LIMIT / r * _SAFETY,
            "q_upper": q0 + go.Q_LIMIT / r * _SAFETY,
            "velocity": go.DQ_LIMIT / r * _SAFETY,
            "effort": go.TAU_LIMIT * r * _SAFETY,
            "kp_max": go.K_LIMIT * r * r * _SAFETY,
            "kd_max": go.K_LIMIT * r * r * _SAFETY,
        }


def fit_limits(limits: JointLimits, rotor_map: RotorMap) -> JointLimits:
    """``limits`` tightened to what the codec can carry (``rotor_map`` in ``limits.joint_names`` order).

    The HAL clamps every command into these before the protocol sees it, so the clamp is reported in WriteResult and
    ``health.clamped_commands`` rather than happening silently inside the encoder. With the G1 limits and the
    6.33 gear nothing is tightened (the codec carries up to 810 N·m, 127 rad/s and kp 1025 N·m/rad joint side).
    """
    b = rotor_map.joint_bounds()
    return JointLimits(
        joint_names=limits.joint_names,
        lower=np.maximum(limits.lower, b["q_lower"]),
        upper=np.minimum(limits.upper, b["q_upper"]),
        velocity=np.minimum(limits.velocity, b["velocity"]),
        effort=np.minimum(limits.effort, b["effort"]),
        kp_max=np.minimum(limits.kp_max, b["kp_max"]),
        kd_max=np.minimum(limits.kd_max, b["kd_max"]),
    )
