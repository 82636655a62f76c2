"""The exact trigger checks: every enabled state trigger evaluated in table order, each firing with its reason.

``TriggerChecks.evaluate`` decides. It runs only on a tick the screen (``screen.py``, or its compiled form in
``fast_path.py``) could not clear, so it is written for clarity and for its messages (which joint, what value,
which threshold), not for speed. ``TickCounters`` are the per-check counts the stale and bus triggers read.
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.deploy.safety.config import SafetyConfig
from g1stack.deploy.safety.ufuncs import max_of
from g1stack.deploy.safety.verdict import _INDEX, SafetyVerdict, Trigger
from g1stack.hw_drivers.types import JointFault, JointLimits, RobotState


class TickCounters:
    """How many checks in a row saw the same ``seq``, the same ``device_tick``, an unhealthy state.

    Advanced once per check whether or not their triggers are enabled, so enabling one mid-run starts from the truth.
    """

    __slots__ = ("last_seq", "last_tick", "seq_repeats", "tick_repeats", "unhealthy")

    last_seq: int | None
    last_tick: int | None
    seq_repeats: int
    """Checks in a row whose ``seq`` equalled the previous one, ticks."""
    tick_repeats: int
    """Checks in a row whose ``device_tick`` (where the device has one, ≥ 0) equalled the previous one, ticks."""
    unhealthy: int
    """Checks in a row with ``state.healthy`` False, ticks."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.last_seq = self.last_tick = None
        self.seq_repeats = self.tick_repeats = self.unhealthy = 0

    def advance(self, state: RobotState) -> None:
        """Count this check's state (call exactly once per check)."""
        seq = state.seq
        self.seq_repeats = self.seq_repeats + 1 if seq == self.last_seq else 0
        self.last_seq = seq
        tick = state.device_tick
        if tick >= 0:
            self.tick_repeats = self.tick_repeats + 1 if tick == self.last_tick else 0
            self.last_tick = tick
        self.unhealthy = 0 if state.healthy else self.unhealthy + 1

    def fresh(self, state: RobotState, now: float, max_age_ms: float, max_repeats: int) -> bool:
        """True when the stale trigger cannot fire: ``state`` younger than ``max_age_ms`` (ms; NaN fails) at ``now``
        (time.monotonic(), s), and neither its seq nor its device tick repeated for ``max_repeats`` checks."""
        return (
            (now - state.timestamp) * 1e3 < max_age_ms
            and self.seq_repeats < max_repeats
            and self.tick_repeats < max_repeats
        )


def joint_limit_window(config: SafetyConfig, limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """(low, high): a measured q at or beyond them trips the joint-limit trigger (hard range ∓ margin), rad.

    Shape: (n,) each.
    """
    lower, upper = np.asarray(limits.lower, dtype=np.float64), np.asarray(limits.upper, dtype=np.float64)
    return lower - config.joint_limit_margin, upper + config.joint_limit_margin


def fire(
    verdict: SafetyVerdict,
    config: SafetyConfig,
    trigger: Trigger,
    reason: str,
    *,
    joint: str = "",
    value: float = math.nan,
    threshold: float = math.nan,
) -> None:
    """Mark ``trigger`` fired in ``verdict``, which reports it if it is the first, or more severe (by ``config``'s
    action for it) than the one reported. The one way both the state triggers and the loop monitors fire."""
    v = verdict
    action = config.action_of(trigger)
    v.fired[_INDEX[trigger]] = True
    if v.ok or action > v.action:
        v.ok, v.trigger, v.action, v.reason = False, trigger, action, reason
        v.joint, v.value, v.threshold = joint, float(value), float(threshold)


class TriggerChecks:
    """The exact checks of one layer: its config, limits, verdict and counters, and the buffers the checks use."""

    def __init__(
        self, config: SafetyConfig, limits: JointLimits, verdict: SafetyVerdict, counters: TickCounters
    ) -> None:
        c = config
        n = limits.num_joints
        self.config = config
        self.limits = limits
        self.joint_names = limits.joint_names
        self._verdict = verdict
        self._counters = counters
        self._limit_lo, self._limit_hi = joint_limit_window(c, limits)
        self._immediate = np.zeros(256, dtype=bool)  # JointFault code → trips at once
        self._immediate[[int(f) for f in c.bus_immediate_faults]] = True
        self._u32 = np.zeros(n, dtype=np.uint32)
        self._error_mask = np.uint32(c.motor_error_mask)
        self._quat_ok, self._gyro_ok = np.zeros(4, dtype=bool), np.zeros(3, dtype=bool)
        self._m = [np.zeros(n, dtype=bool) for _ in range(2)]  # scratch
        self._obs_ok = np.zeros(0, dtype=bool)  # sized to the observation on first use
        self._act_ok = np.zeros(0, dtype=bool)

    def _joint_name(self, mask: np.ndarray) -> tuple[int, str]:
        i = int(np.flatnonzero(mask)[0])
        return i, self.joint_names[i]

    def evaluate(
        self,
        state: RobotState,
        obs: np.ndarray | None,
        action: np.ndarray | None,
        now: float,
        base_height: float | None,
    ) -> None:
        """Every enabled trigger, exactly, in table order (fires into the verdict)."""
        c, counters, v = self.config, self._counters, self._verdict
        seq, tick = state.seq, state.device_tick
        if c.nonfinite_enabled:
            self._check_nonfinite(state, obs, action)
        if c.stale_enabled:
            age_ms = (now - state.timestamp) * 1e3
            if not age_ms < c.stale_max_age_ms:  # NaN and −inf timestamps trip too
                fire(
                    v,
                    c,
                    Trigger.STALE,
                    f"state is {age_ms:.1f} ms old (limit {c.stale_max_age_ms:g} ms)",
                    value=age_ms,
                    threshold=c.stale_max_age_ms,
                )
            else:
                # Either counter at the limit: the seq first (its message names the value that stopped advancing).
                for what, stuck, repeats in (("state seq", seq, counters.seq_repeats),
                                             ("device tick", tick, counters.tick_repeats)):  # fmt: skip
                    if repeats >= c.stale_max_repeats:
                        fire(v, c, Trigger.STALE, f"{what} {stuck} has not advanced for {repeats} ticks", value=repeats,
                             threshold=c.stale_max_repeats)  # fmt: skip
                        break
        if c.bus_enabled:
            m = self._m[0]
            self._immediate.take(state.joint_fault, out=m, mode="clip")  # the method: np.take's wrapper costs µs
            if np.count_nonzero(m):
                i, name = self._joint_name(m)
                code = int(state.joint_fault[i])
                fault = JointFault(code).name
                # Every joint with that fault (a lost bus: exactly its joints), so the reason says what is unusable.
                same = [self.joint_names[k] for k in np.flatnonzero(state.joint_fault == code)]
                more = f" ({len(same)} joints: {', '.join(same)})" if len(same) > 1 else ""
                fire(v, c, Trigger.BUS, f"joint {name} reports {fault}{more}", joint=name, value=code)
            elif counters.unhealthy >= c.bus_max_unhealthy_ticks:
                bad = np.flatnonzero(state.joint_fault)
                detail = ", ".join(
                    f"{self.joint_names[i]}={JointFault(int(state.joint_fault[i])).name}" for i in bad[:3]
                )
                fire(
                    v,
                    c,
                    Trigger.BUS,
                    f"state unhealthy for {counters.unhealthy} ticks ({detail or 'no fresh data'})",
                    value=counters.unhealthy,
                    threshold=c.bus_max_unhealthy_ticks,
                )
        if c.motor_error_enabled:
            np.bitwise_and(state.motor_error, self._error_mask, out=self._u32)
            if np.count_nonzero(self._u32):
                i, name = self._joint_name(self._u32 != 0)
                bits = int(self._u32[i])
                fire(
                    v,
                    c,
                    Trigger.MOTOR_ERROR,
                    f"joint {name} reports motor error bits 0x{bits:08x}",
                    joint=name,
                    value=bits,
                )
        if c.temperature_enabled:
            m = self._m[0]
            np.greater_equal(state.temperature, c.max_temperature_c, out=m)
            if np.count_nonzero(m):
                temps = np.where(m, state.temperature, -np.inf)
                i = int(np.argmax(temps))
                name, temp = self.joint_names[i], float(state.temperature[i])
                fire(
                    v,
                    c,
                    Trigger.TEMPERATURE,
                    f"motor {name} at {temp:.1f} °C (limit {c.max_temperature_c:g} °C)",
                    joint=name,
                    value=temp,
                    threshold=c.max_temperature_c,
                )
        if c.joint_limit_enabled:
            lo, hi = self._m[0], self._m[1]
            np.less_equal(state.q, self._limit_lo, out=lo)
            np.greater_equal(state.q, self._limit_hi, out=hi)
            np.logical_or(lo, hi, out=lo)
            if np.count_nonzero(lo):
                i, name = self._joint_name(lo)
                q = float(state.q[i])
                a, b = float(self.limits.lower[i]), float(self.limits.upper[i])
                fire(
                    v,
                    c,
                    Trigger.JOINT_LIMIT,
                    f"joint {name} at {q:.4f} rad, beyond [{a:g}, {b:g}] by the {c.joint_limit_margin:g} rad margin",
                    joint=name,
                    value=q,
                    threshold=a - c.joint_limit_margin if q < a else b + c.joint_limit_margin,
                )
        if c.fall_enabled:
            if state.has_imu:
                w, x, y, z = state.imu_quat.tolist()  # Python floats: no numpy overflow warnings
                norm2 = w * w + x * x + y * y + z * z
                if 0.0 < norm2 < math.inf:  # non-finite quaternions are the nonfinite trigger's
                    # Tilt = angle between the base z axis and world up: cos = R₂₂ = (w² − x² − y² + z²) / |q|².
                    cos_tilt = min(1.0, max(-1.0, (w * w - x * x - y * y + z * z) / norm2))
                    tilt = math.acos(cos_tilt)
                    if tilt >= c.fall_max_tilt:
                        fire(
                            v,
                            c,
                            Trigger.FALL,
                            f"base tilted {math.degrees(tilt):.1f}° (limit {math.degrees(c.fall_max_tilt):.1f}°)",
                            value=tilt,
                            threshold=c.fall_max_tilt,
                        )
            if base_height is not None and c.fall_min_height is not None and base_height <= c.fall_min_height:
                fire(
                    v,
                    c,
                    Trigger.FALL,
                    f"pelvis height {base_height:.3f} m (limit {c.fall_min_height:g} m)",
                    value=base_height,
                    threshold=c.fall_min_height,
                )
        if c.action_limit_enabled and action is not None and action.size:
            peak = max(float(max_of(action, axis=None)), -float(np.minimum.reduce(action, axis=None)))
            if peak >= c.max_abs_action:  # NaN compares False: the nonfinite trigger's
                fire(
                    v,
                    c,
                    Trigger.ACTION_LIMIT,
                    f"raw action reaches {peak:.4g} (limit {c.max_abs_action:g})",
                    value=peak,
                    threshold=c.max_abs_action,
                )

    def _check_nonfinite(self, state: RobotState, obs: np.ndarray | None, action: np.ndarray | None) -> None:
        c, v, m = self.config, self._verdict, self._m[0]
        checks = [("q", state.q, m), ("dq", state.dq, m)]
        if state.has_imu:
            checks += [("imu_quat", state.imu_quat, self._quat_ok), ("imu_gyro", state.imu_gyro, self._gyro_ok)]
        for label, values, buf in checks:
            np.isfinite(values, out=buf)
            if np.count_nonzero(buf) != buf.size:
                i = int(np.flatnonzero(~buf)[0])
                name = self.joint_names[i] if buf is m else ""
                where = f"state.{label} of {name}" if name else f"state.{label}[{i}]"
                fire(v, c, Trigger.NONFINITE, f"{where} is {float(values[i])!r}", joint=name, value=float(values[i]))
                return
        for label, array, attr in (("observation", obs, "_obs_ok"), ("raw action", action, "_act_ok")):
            if array is None:
                continue
            ok: np.ndarray = getattr(self, attr)
            if ok.shape != array.shape:
                ok = np.zeros(array.shape, dtype=bool)  # once per new shape
                setattr(self, attr, ok)
            np.isfinite(array, out=ok)
            if np.count_nonzero(ok) != ok.size:
                i = int(np.flatnonzero(~ok.reshape(-1))[0])
                fire(v, c, Trigger.NONFINITE, f"{label}[{i}] is {float(array.reshape(-1)[i])!r}")
                return
