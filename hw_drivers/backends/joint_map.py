"""The joint ↔ motor mapping every motor-bus backend shares (serial GO-M8010, CAN MIT, Dynamixel), batch first.

A motor drives its joint through a mounting: a direction s = ±1 (mounted mirrored: −1), a zero offset q₀ (the
joint position at which the motor reads 0, joint side) and a gear ratio g (motor turns per joint turn; > 0). Per
motor, with everything on the bus motor side::

    p   = s·g·(q − q₀)     v   = s·g·dq      t   = s·tau / g      kp_m = kp / g²     kd_m = kd / g²
    q   = q₀ + s·p / g     dq  = s·v / g     tau = s·g·t

The torque follows from power balance (τ·ω equal on both sides), the gains from the motor law at the motor,
t = kp_m·(p* − p) = kp_m·s·g·(q* − q): on the joint τ = s·g·t = kp_m·g²·(q* − q), so kp = g²·kp_m (kd likewise;
s² = 1, a gain has no direction). A Dynamixel's ``scale`` (joint units per servo radian) is g = 1/scale.

:class:`JointMotorMap` holds these per motor as arrays of shape (n,) and converts whole vectors in place (no
per-joint Python loop, no allocation with ``out``); :func:`joint_to_motor` / :func:`motor_to_joint` are the same
formulas written out for floats or arrays, the readable reference the tests compare the batched form with. Each
backend adds only its own extras (the serial codec's bounds, a servo's ticks and current units).
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""A float64 vector, one value per motor. Shape: (n,)."""

_T = TypeVar("_T", float, FloatArray)


class JointMotorMap:
    """Vectorised joint ↔ motor conversion for a set of motors (formulas in the module docstring).

    Args:
        direction: ±1 per motor. Shape: (n,).
        zero_offset: joint position at which the motor reads 0, rad (m for a linear joint). Shape: (n,).
        gear_ratio: motor turns per joint turn, > 0. Shape: (n,).
    """

    def __init__(self, direction: npt.ArrayLike, zero_offset: npt.ArrayLike, gear_ratio: npt.ArrayLike) -> None:
        self.direction: FloatArray = np.array(direction, dtype=np.float64)
        self.zero_offset: FloatArray = np.array(zero_offset, dtype=np.float64)
        self.gear_ratio: FloatArray = np.array(gear_ratio, dtype=np.float64)
        if not self.direction.shape == self.zero_offset.shape == self.gear_ratio.shape:
            raise ValueError(
                f"joint map: direction {self.direction.shape}, zero_offset {self.zero_offset.shape} and gear_ratio "
                f"{self.gear_ratio.shape} must have one shape"
            )
        self.dir_g: FloatArray = self.direction * self.gear_ratio
        """s·g: motor rad per joint rad (and joint N·m per motor N·m)."""
        self.dir_over_g: FloatArray = self.direction / self.gear_ratio
        """s/g: joint rad per motor rad (and motor N·m per joint N·m)."""
        self.inv_g2: FloatArray = 1.0 / (self.gear_ratio * self.gear_ratio)
        """1/g²: motor gain per joint gain."""

    @property
    def num_motors(self) -> int:
        return int(self.direction.shape[0])

    def take(self, idx: npt.NDArray[np.int64]) -> JointMotorMap:
        """The map of motors ``idx`` in that order (e.g. bus order from joint order). Shape: idx (m,)."""
        return JointMotorMap(self.direction[idx], self.zero_offset[idx], self.gear_ratio[idx])

    # -- joint side → motor side --------------------------------------------------------------------------

    def position_to_motor(self, q: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """p = s·g·(q − q₀), motor rad. Shapes: (n,)."""
        out = np.subtract(q, self.zero_offset, out=out)
        np.multiply(out, self.dir_g, out=out)
        return out

    def velocity_to_motor(self, dq: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """v = s·g·dq, motor rad/s. Shapes: (n,)."""
        return np.multiply(dq, self.dir_g, out=out)

    def torque_to_motor(self, tau: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """t = s·tau/g, motor N·m. Shapes: (n,)."""
        return np.multiply(tau, self.dir_over_g, out=out)

    def gain_to_motor(self, k: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """k_m = k/g² (kp N·m/rad or kd N·m·s/rad, motor side). Shapes: (n,)."""
        return np.multiply(k, self.inv_g2, out=out)

    def command_to_motor(
        self, q: FloatArray, dq: FloatArray, tau: FloatArray, kp: FloatArray, kd: FloatArray, out: FloatArray
    ) -> None:
        """A joint-side command → motor side, into ``out`` rows (p, v, t, kp_m, kd_m). Shapes: (n,) → out (5, n)."""
        self.position_to_motor(q, out=out[0])
        self.velocity_to_motor(dq, out=out[1])
        self.torque_to_motor(tau, out=out[2])
        self.gain_to_motor(kp, out=out[3])
        self.gain_to_motor(kd, out=out[4])

    def range_to_motor(self, lower: FloatArray, upper: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The joint interval [lower, upper] on the motor side, as (low, high) whatever the direction. Shapes: (n,)."""
        a, b = self.position_to_motor(lower), self.position_to_motor(upper)
        return np.minimum(a, b), np.maximum(a, b)

    # -- motor side → joint side --------------------------------------------------------------------------

    def position_to_joint(self, p: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """q = q₀ + s·p/g, rad. Shapes: (n,)."""
        out = np.multiply(p, self.dir_over_g, out=out, dtype=np.float64)
        np.add(out, self.zero_offset, out=out)
        return out

    def velocity_to_joint(self, v: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """dq = s·v/g, rad/s. Shapes: (n,)."""
        return np.multiply(v, self.dir_over_g, out=out, dtype=np.float64)

    def torque_to_joint(self, t: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """tau = s·g·t, N·m. Shapes: (n,)."""
        return np.multiply(t, self.dir_g, out=out, dtype=np.float64)

    def state_to_joint(
        self, p: FloatArray, v: FloatArray, t: FloatArray, q: FloatArray, dq: FloatArray, tau: FloatArray
    ) -> None:
        """Motor-side state (p, v, t) → joint side, into ``q``, ``dq``, ``tau``. Shapes: (n,)."""
        self.position_to_joint(p, out=q)
        self.velocity_to_joint(v, out=dq)
        self.torque_to_joint(t, out=tau)


def joint_to_motor(
    q: _T, dq: _T, kp: _T, kd: _T, tau: _T, *, direction: _T, zero_offset: _T, gear_ratio: _T
) -> tuple[_T, _T, _T, _T, _T]:
    """Joint-side command → motor side (p rad, v rad/s, kp N·m/rad, kd N·m·s/rad, t N·m); floats or arrays.

    p = s·(q − q₀)·g, v = s·g·dq, kp/g², kd/g², t = s·tau/g (the reference form of :class:`JointMotorMap`).
    """
    dg = direction * gear_ratio
    g2 = gear_ratio * gear_ratio
    return dg * (q - zero_offset), dg * dq, kp / g2, kd / g2, direction * tau / gear_ratio


def motor_to_joint(p: _T, v: _T, t: _T, *, direction: _T, zero_offset: _T, gear_ratio: _T) -> tuple[_T, _T, _T]:
    """Motor-side state → joint side (q rad, dq rad/s, tau N·m): q = s·p/g + q₀, dq = s·v/g, tau = s·g·t."""
    return direction * p / gear_ratio + zero_offset, direction * v / gear_ratio, direction * gear_ratio * t


__all__ = ["FloatArray", "JointMotorMap", "joint_to_motor", "motor_to_joint"]
