"""The screen in numpy: proves, cheaply, that no enabled state trigger can fire on this tick.

The healthy tick is the one to make cheap: this screen answers it with about seven numpy calls instead of the
exact checks' twenty-five. Each test errs one way only: passing proves the exact check (``triggers.py``) would not
fire; failing (a NaN, a value at or near a threshold, a fault) hands the tick to the exact code, which decides.
Nothing here raises a floating-point flag (isfinite, abs, comparisons, Python floats): a numpy RuntimeWarning
printed from the tick would be I/O. Masks are read back as bytes (``mask.tobytes().strip(ONE_BYTE)`` is empty
exactly when every element is True).

It is what runs without numba, and the reference the compiled screen (``fast_path.py``, ``kernels.safety_screen``)
is tested against.
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.deploy.safety.config import SafetyConfig
from g1stack.deploy.safety.layout import FusedBlock
from g1stack.deploy.safety.triggers import TickCounters, joint_limit_window
from g1stack.deploy.safety.ufuncs import F32, F64, ONE_BYTE, ZERO_BYTE
from g1stack.hw_drivers.types import JointLimits, RobotState


class NumpyScreen:
    """The screen's thresholds and buffers for one layer. Its per-joint thresholds are rows of the fused block
    (``FusedBlock.screen_limits``), which the compiled screen reads too."""

    def __init__(self, config: SafetyConfig, limits: JointLimits, counters: TickCounters, fused: FusedBlock) -> None:
        c = config
        n = limits.num_joints
        self.config = config
        self._counters = counters
        # Thresholds are arrays: a Python scalar operand costs a ufunc call ~0.3 µs more (the same comparison either
        # way for float64).
        self._limit_lo, self._limit_hi = fused.joint_limit_low, fused.joint_limit_high
        self._limit_lo[...], self._limit_hi[...] = joint_limit_window(c, limits)
        self._temperature_limit = fused.temperature_limit
        self._temperature_limit[...] = c.max_temperature_c
        # Masks read back as bytes, with their row views made once.
        self._inside = np.ones((3, n), dtype=bool)  # rows: q > low, q < high, dq finite (see clear)
        self._inside_rows = tuple(self._inside)
        self._hot = np.zeros(n, dtype=bool)
        self.fall_cos_clear = math.cos(c.fall_max_tilt) + 1e-9
        """A cosine of the tilt above this clears the fall trigger (see clear)."""
        self._act_abs = np.zeros(0, dtype=np.float32)
        self._act_ok = np.zeros(0, dtype=bool)
        self._obs_ok = np.zeros(0, dtype=bool)
        # |a| < limit in the action's own precision. For float32 actions the limit is rounded up to a float32:
        # no float32 lies strictly between the float64 limit and that value, so the comparison is the exact one.
        # Without the trigger the limit is +inf, which leaves only the finiteness test.
        limit = c.max_abs_action if c.action_limit_enabled else math.inf
        with np.errstate(over="ignore"):
            limit32 = np.float32(limit)
        if float(limit32) < limit:
            limit32 = np.nextafter(limit32, np.float32(np.inf))
        self.action_limit64, self.action_limit32 = np.array(limit), np.array(limit32)  # 0-d: see above
        """|raw action| below these clears the action-limit trigger, for float64 and float32 actions."""

    def clear(
        self,
        state: RobotState,
        obs: np.ndarray | None,
        action: np.ndarray | None,
        now: float,
        base_height: float | None,
    ) -> bool:
        """True when no enabled trigger can fire on this tick; False: run the exact checks, which decide.

        now: the check's time.monotonic(), s. base_height: the pelvis height, m, or None (no height test).
        """
        c, counters = self.config, self._counters
        if c.stale_enabled and not counters.fresh(state, now, c.stale_max_age_ms, c.stale_max_repeats):
            return False
        # Bus: every joint OK (code 0, never an immediate fault: all bytes zero), the unhealthy streak short.
        if c.bus_enabled and (
            counters.unhealthy >= c.bus_max_unhealthy_ticks or state.joint_fault.tobytes().strip(ZERO_BYTE)
        ):
            return False
        if c.motor_error_enabled and state.motor_error.tobytes().strip(ZERO_BYTE):  # no error bit at all, any mask
            return False
        quat = state.imu_quat.tolist() if state.has_imu else None  # Python floats: no numpy overflow warnings
        if c.fall_enabled:
            if base_height is not None and c.fall_min_height is not None and base_height <= c.fall_min_height:
                return False
            if quat is not None:
                w, x, y, z = quat
                norm2 = w * w + x * x + y * y + z * z
                # The exact check's cosine; acos falls at least as fast as its argument rises (|acos′| ≥ 1), so a
                # cosine 1e-9 above cos(max tilt) is a tilt at least 1e-9 rad below it, far beyond rounding.
                if 0.0 < norm2 < math.inf and (w * w - x * x - y * y + z * z) / norm2 <= self.fall_cos_clear:
                    return False
        if (
            (c.nonfinite_enabled or c.action_limit_enabled)
            and action is not None
            and action.size > 0
            and not self.action_clear(action)
        ):
            return False
        if c.nonfinite_enabled or c.joint_limit_enabled:
            # Rows: lo < q, q < hi (the negations of the joint-limit tests; False for NaN, and for ±inf with finite
            # limits, so they also prove q finite), dq finite. Without the joint-limit trigger, row 0 is isfinite(q).
            rows = self._inside_rows
            if c.joint_limit_enabled:
                np.greater(state.q, self._limit_lo, out=rows[0])
                np.less(state.q, self._limit_hi, out=rows[1])
            else:
                np.isfinite(state.q, out=rows[0])
            if c.nonfinite_enabled:
                np.isfinite(state.dq, out=rows[2])
            if self._inside.tobytes().strip(ONE_BYTE):
                return False
        if c.nonfinite_enabled:
            # A sum of Python floats is finite only if every term is (an overflow merely sends the tick to the
            # exact check).
            if quat is not None and not (math.isfinite(sum(quat)) and math.isfinite(sum(state.imu_gyro.tolist()))):
                return False
            if obs is not None:
                buf = self._obs_ok
                if buf.shape != obs.shape:
                    buf = self._obs_ok = np.zeros(obs.shape, dtype=bool)  # once per new shape
                np.isfinite(obs, out=buf)
                if buf.tobytes().strip(ONE_BYTE):
                    return False
        if c.temperature_enabled:
            temperature = state.temperature
            if temperature.dtype is not F64:  # the exact check compares in the array's own precision
                return False
            np.greater_equal(temperature, self._temperature_limit, out=self._hot)  # NaN (not reported): False
            if self._hot.tobytes().strip(ZERO_BYTE):
                return False
        return True

    def action_clear(self, action: np.ndarray) -> bool:
        """True when every raw action element is finite and below max_abs_action in magnitude (NaN fails ``<``):
        then neither the non-finite nor the action-limit check can fire on it."""
        dtype = action.dtype
        if dtype is F32:
            limit = self.action_limit32
        elif dtype is F64:
            limit = self.action_limit64
        else:
            return False
        buf, ok = self._act_abs, self._act_ok
        if buf.shape != action.shape or buf.dtype is not dtype:
            buf = self._act_abs = np.zeros(action.shape, dtype=dtype)  # once per new shape
        if ok.shape != action.shape:
            ok = self._act_ok = np.zeros(action.shape, dtype=bool)
        np.abs(action, out=buf)
        np.less(buf, limit, out=ok)
        return not ok.tobytes().strip(ONE_BYTE)
