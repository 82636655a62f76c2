"""Joint ↔ servo units for a Dynamixel bus: the shared JointMotorMap (gear ratio 1/scale) plus ticks and current units.

Per servo (``ServoConfig``)::

    θ_servo = (ticks − 2048) · 2π/4096          rad, 0 at the centre tick 2048, 4096 ticks per turn
    q_joint = direction · scale · θ_servo + zero_offset

so ``zero_offset`` is joint side, like the serial and CAN backends': the joint position at which the servo sits at its
centre tick. ``scale`` (joint units per servo radian) is the reciprocal of their gear ratio; the joint ↔ servo-radian
formulas are :mod:`g1stack.hw_drivers.backends.joint_map`'s, and this module adds the tick, velocity-unit and
current-unit scalings of the X-series control table.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from g1stack.hw_drivers.backends.dynamixel.config import ServoConfig
from g1stack.hw_drivers.backends.dynamixel.control_table import (
    CENTRE_TICK,
    RAD_PER_TICK,
    RAD_S_PER_VELOCITY_UNIT,
    X_SERIES_MODELS,
)
from g1stack.hw_drivers.backends.joint_map import FloatArray, JointMotorMap


class ServoMap(JointMotorMap):
    """Joint ↔ servo units for a bus, vectorised. Shapes: (num_servos,), in the backend's joint order.

    Args:
        direction: ±1 per servo.
        scale: joint units per servo radian, > 0 (the gear ratio is 1/scale).
        zero_offset: joint position at the centre tick, rad (m).
        torque_per_unit: output-shaft N·m per Present_Current unit.
    """

    def __init__(
        self,
        direction: npt.ArrayLike,
        scale: npt.ArrayLike,
        zero_offset: npt.ArrayLike,
        torque_per_unit: npt.ArrayLike,
    ) -> None:
        scale_array = np.array(scale, dtype=np.float64)
        super().__init__(direction, zero_offset, 1.0 / scale_array)
        self.scale: FloatArray = scale_array
        """Joint units per servo radian."""
        self.torque_per_unit: FloatArray = np.array(torque_per_unit, dtype=np.float64)
        """Output-shaft N·m per Present_Current unit."""

    @classmethod
    def from_servos(cls, servos: tuple[ServoConfig, ...]) -> ServoMap:
        return cls(
            direction=np.array([s.direction for s in servos], dtype=np.float64),
            scale=np.array([s.scale for s in servos], dtype=np.float64),
            zero_offset=np.array([s.zero_offset for s in servos], dtype=np.float64),
            torque_per_unit=np.array([X_SERIES_MODELS[s.model].torque_per_unit for s in servos]),
        )

    def ticks(self, q: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Joint position (rad or m) → servo position, fractional ticks (round before sending)."""
        out = self.position_to_motor(q, out=out)
        out /= RAD_PER_TICK
        out += CENTRE_TICK
        return out

    def position(self, ticks: npt.NDArray[np.integer] | FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Servo ticks (Present_Position / Goal_Position) → joint position."""
        out = np.subtract(ticks, CENTRE_TICK, out=out, dtype=np.float64)
        out *= RAD_PER_TICK
        return self.position_to_joint(out, out=out)

    def velocity(self, units: npt.NDArray[np.integer] | FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Present_Velocity units (0.229 rev/min) → joint velocity (rad/s or m/s)."""
        out = np.multiply(units, RAD_S_PER_VELOCITY_UNIT, out=out, dtype=np.float64)
        return self.velocity_to_joint(out, out=out)

    def torque(self, units: npt.NDArray[np.integer] | FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Present_Current units → estimated joint torque (N·m, or N for a linear joint)."""
        out = np.multiply(units, self.torque_per_unit, out=out, dtype=np.float64)
        return self.torque_to_joint(out, out=out)
