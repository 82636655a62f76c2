"""Loop monitors: the safety triggers one state cannot show, checked by the policy tick (``LOOP_TRIGGERS``).

==================  =========================================================================================
trigger             fires when
==================  =========================================================================================
``writer``          the command writer's heartbeat (``CommandWriter.heartbeat``: the end of its last cycle) is
                    ``writer_max_gap_ms`` old: the writer is wedged (in ``backend.read``, say) and the motors get
                    nothing; the daemon exits non-zero if it does not recover (``loop.writer_wedged_exit_s``)
``overrun``         ``overrun_max_late`` (k) of the last ``overrun_window`` (n) policy ticks ended after the next
                    deadline: the policy runs at the wrong rate
``frozen_encoder``  a joint commanded to move (kp > 0 and |q* − q| ≥ ``frozen_encoder_min_error``) reports a
                    bit-identical position in ``frozen_encoder_ticks`` fresh states in a row (a stuck encoder:
                    valid CRC, in-range value, never changing)
==================  =========================================================================================

Independent of the policy: they read the measured state, the command the tick published (after the safety filter)
and the loop's own timing. The verdict has the SafetyLayer's form (``SafetyVerdict``); the tick reports it like any
other trigger (event, blackbox ``verdict`` code, DAMP or ESTOP in the same tick). Allocation-free per tick: every
array is allocated here; the frozen-encoder step is one compiled call (``kernels.frozen_streaks``, its numpy
reference beside it; ~10 µs of ufunc calls before).
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.deploy import kernels
from g1stack.deploy.safety import SafetyConfig, SafetyVerdict, Trigger
from g1stack.deploy.safety.triggers import fire
from g1stack.hw_drivers.types import JointCommand, RobotState


class LoopMonitors:
    """The loop triggers of ``config`` for joints ``joint_names`` (the backend's order) at policy period ``period_s``.

    Per tick: ``check(state, now, heartbeat)`` first (the verdict), then ``note_command(cmd)`` with the command
    published, then ``note_tick(overran)``. ``reset()`` when arming.
    """

    def __init__(self, config: SafetyConfig, joint_names: tuple[str, ...], period_s: float) -> None:
        self.config = config
        self.joint_names = tuple(joint_names)
        self.period_s = float(period_s)
        n = len(self.joint_names)
        self._verdict = SafetyVerdict()
        # Overruns: a ring of the last n ticks (True = overran) and its running count.
        self._late = np.zeros(config.overrun_window, dtype=bool)
        self._late_i = 0
        self.late_count = 0
        """Overran ticks among the last ``overrun_window``."""
        # Frozen encoder: the previous fresh q, the command's target and kp > 0, the per-joint streaks.
        self._prev_q = np.full(n, np.nan)
        self._target = np.zeros(n)
        self._driven = np.zeros(n, dtype=bool)  # kp > 0 in the last command
        self._have_cmd = False
        self._last_seq: int | None = None
        self.frozen_ticks = np.zeros(n, dtype=np.int64)
        """Per joint: fresh states in a row with a bit-identical position while commanded to move. Shape: (n,)."""
        self._err = np.zeros(n)
        self._m = np.zeros(n, dtype=bool)
        self._same = np.zeros(n, dtype=bool)
        self._min_error = np.full(n, config.frozen_encoder_min_error)
        self._writer_ms = config.writer_max_gap_ms
        self.compiled = kernels.AVAILABLE
        """Run the frozen-encoder step compiled (False: numpy; the tests compare the two)."""

    def reset(self) -> None:
        """Forget the frozen-encoder streaks and the last command (arming); the overrun history is kept (it is
        the loop's, not the robot's)."""
        self.frozen_ticks.fill(0)
        self._have_cmd = False
        self._last_seq = None
        self._prev_q.fill(np.nan)

    # -- per tick ------------------------------------------------------------------------------------------------

    def note_tick(self, overran: bool) -> None:
        """Record whether this tick ended after the next deadline."""
        i = self._late_i
        self.late_count += int(overran) - int(self._late[i])
        self._late[i] = overran
        self._late_i = i + 1 if i + 1 < self._late.size else 0

    def note_command(self, cmd: JointCommand) -> None:
        """The command published this tick (what the joints were told to do until the next tick)."""
        np.copyto(self._target, cmd.q)
        np.greater(cmd.kp, 0.0, out=self._driven)
        self._have_cmd = True

    def check(self, state: RobotState, now: float, heartbeat: float = math.nan) -> SafetyVerdict:
        """Every enabled loop trigger. ``heartbeat``: time.monotonic() of the writer's last completed cycle (NaN or
        −inf: no writer, or not started; nothing to check). Returns this object's verdict (overwritten next call)."""
        v = self._verdict
        if not v.ok:
            v.clear()
        c = self.config
        if c.writer_enabled and heartbeat > -math.inf:  # False for NaN too
            age_ms = (now - heartbeat) * 1e3
            if age_ms >= self._writer_ms:
                fire(
                    v,
                    c,
                    Trigger.WRITER,
                    f"the command writer has not completed a cycle for {age_ms:.0f} ms (limit {self._writer_ms:g} ms):"
                    " it is wedged, nothing reaches the motors",
                    value=age_ms,
                    threshold=self._writer_ms,
                )
        if c.overrun_enabled and self.late_count >= c.overrun_max_late:
            fire(
                v,
                c,
                Trigger.OVERRUN,
                f"{self.late_count} of the last {c.overrun_window} policy ticks overran the "
                f"{self.period_s * 1e3:.1f} ms period (limit {c.overrun_max_late})",
                value=self.late_count,
                threshold=c.overrun_max_late,
            )
        seq = state.seq
        if seq != self._last_seq:  # a fresh state (a repeated one is the stale trigger's)
            self._last_seq = seq
            if not c.frozen_encoder_enabled:
                np.copyto(self._prev_q, state.q)
            elif self._frozen(state.q):  # (remembers q as the previous reading)
                i = int(np.argmax(self.frozen_ticks))
                ticks = int(self.frozen_ticks[i])
                fire(
                    v,
                    c,
                    Trigger.FROZEN_ENCODER,
                    f"joint {self.joint_names[i]} reads {float(state.q[i]):.6f} rad unchanged for {ticks} states while "
                    f"commanded to {float(self._target[i]):.4f} rad (limit {c.frozen_encoder_ticks})",
                    joint=self.joint_names[i],
                    value=ticks,
                    threshold=c.frozen_encoder_ticks,
                )
        return v

    def _frozen(self, q: np.ndarray) -> bool:
        """Advance the per-joint streaks with this fresh ``q`` (and remember it); True when one reached the limit.
        One compiled call (``kernels.frozen_streaks``) for a float64 state, else the numpy reference."""
        if not self._have_cmd:
            np.copyto(self._prev_q, q)
            return False
        if self.compiled and q.dtype == np.float64 and q.flags.c_contiguous:
            best = kernels.frozen_streaks(self._target, q, self._prev_q, self._driven, self._min_error,
                                          self.frozen_ticks)  # fmt: skip
            return best >= self.config.frozen_encoder_ticks
        hit = self._frozen_reference(q)
        np.copyto(self._prev_q, q)
        return hit

    def _frozen_reference(self, q: np.ndarray) -> bool:
        """The frozen-encoder step in numpy (the readable version, and the compiled one's reference)."""
        err, m, same, streak = self._err, self._m, self._same, self.frozen_ticks
        np.subtract(self._target, q, out=err)
        np.abs(err, out=err)
        np.greater_equal(err, self._min_error, out=m)  # NaN compares False: the nonfinite trigger's
        np.logical_and(m, self._driven, out=m)
        np.equal(q, self._prev_q, out=same)  # bit-identical (exact float equality on purpose)
        np.logical_and(m, same, out=m)
        np.add(streak, 1, out=streak)
        np.multiply(streak, m, out=streak)  # a joint that moved, or is not commanded to, starts again from 0
        return int(np.maximum.reduce(streak)) >= self.config.frozen_encoder_ticks
