"""SafetyLayer: one object per backend, between every command and the motors; it wires the parts together.

The layer owns the per-tick order (count the state, screen, check exactly only when the screen cannot clear, log a
change of trigger once) and the public surface the loop and the daemon call. The parts:
``triggers.py`` (the exact checks and their counters), ``screen.py`` (the numpy screen), ``filter.py`` (the numpy
filter), ``fast_path.py`` (their compiled forms and the fused call), ``layout.py`` (the one block they share).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy.safety.config import SafetyConfig
from g1stack.deploy.safety.fast_path import FILTER_DECLINED, FILTERED, NOT_FUSED, FastPath
from g1stack.deploy.safety.filter import CommandFilter
from g1stack.deploy.safety.layout import FusedBlock
from g1stack.deploy.safety.screen import NumpyScreen
from g1stack.deploy.safety.triggers import TickCounters, TriggerChecks
from g1stack.deploy.safety.verdict import SafetyVerdict, Trigger
from g1stack.hw_drivers.types import JointCommand, JointLimits, RobotState

log = logging.getLogger("g1stack.deploy.safety")  # the package's name, as before it was a package: log filters use it


class SafetyLayer:
    """Checks states, observations and actions, and filters every command into the limits (see the package docstring).

    ``limits`` are the backend's (its joint order is the order of every array here). ``robot``, when given, supplies
    the default pose used as the first hold target for a joint whose state is unusable, and must know every joint.
    """

    def __init__(self, config: SafetyConfig, limits: JointLimits, robot: RobotSpec | None = None) -> None:
        self.config = config
        self.limits = limits
        self.joint_names = limits.joint_names
        self._fused = FusedBlock(limits.num_joints)
        self._filter = CommandFilter(config, limits, robot, self._fused)
        self.soft_lower = self._filter.soft_lower
        """Position targets are clamped to [soft_lower, soft_upper], rad. Shape: (n,)."""
        self.soft_upper = self._filter.soft_upper
        self.torque_cap = self._filter.torque_cap
        """|estimated torque| the filter allows, N·m. Shape: (n,)."""
        self._out = self._filter.out  # the filtered command (the fused block's command rows)
        self._prev = self._fused.prev_target  # the previous filtered target, rad
        self._verdict = SafetyVerdict()
        self._counters = TickCounters()
        self._checks = TriggerChecks(config, limits, self._verdict, self._counters)
        self._screen = NumpyScreen(config, limits, self._counters, self._fused)
        self._fast = FastPath(config, self._counters, self._fused, self._screen, self._filter)
        self._last_logged = Trigger.NONE
        self.filtered: JointCommand | None = None
        """The command ``check_and_filter`` filtered this tick (the layer's own buffer), None when it did not."""
        self.first_trip: SafetyVerdict | None = None
        """A copy of the first verdict that fired since the last reset (None if none)."""
        self.filter_stats = self._filter.stats
        """Filter interventions since construction, counted per command (telemetry)."""

    # -- lifecycle -------------------------------------------------------------------------------------------------

    def reset(self, state: RobotState | None = None) -> None:
        """Forget counters and the latched first trip; start the rate limit from ``state.q`` (clipped to soft limits).

        Call when arming. Without a state the rate limit starts from the first filtered command's measured q.
        """
        self._verdict.clear()
        self._counters.reset()
        self.first_trip = None
        self._last_logged = Trigger.NONE
        self._filter.have_prev = False
        if state is not None:
            self._filter.init_prev(state)

    def damping_command(self) -> JointCommand:
        """The DAMP command: kp = 0, dq* = 0, τ = 0, kd = damping_kd (≤ kd_max). Shared buffer: do not modify."""
        return self._filter.damping

    # -- check -----------------------------------------------------------------------------------------------------

    def check(
        self,
        state: RobotState,
        obs: np.ndarray | None = None,
        action: np.ndarray | None = None,
        *,
        now: float | None = None,
        base_height: float | None = None,
    ) -> SafetyVerdict:
        """Evaluate every enabled trigger on this tick's state, observation and raw action. Call exactly once per tick
        (the staleness and bus counters count calls).

        now: time.monotonic() of the check, s (default: now). base_height: pelvis height above the floor, m, where an
        estimator or the simulator knows it. Returns the layer's own SafetyVerdict (overwritten by the next call).
        """
        v = self._verdict
        if not v.ok:
            v.clear()
        if state.joint_names is not self.joint_names and state.joint_names != self.joint_names:
            raise ValueError("the RobotState's joints are not the safety layer's (build both from the backend)")
        self._counters.advance(state)
        now = time.monotonic() if now is None else now
        if not self._fast.clear(state, obs, action, now, base_height):
            self._checks.evaluate(state, obs, action, now, base_height)
        if v.trigger is not self._last_logged:
            self._log_change(v)
        return v

    def check_and_filter(
        self,
        state: RobotState,
        obs: np.ndarray | None,
        action: np.ndarray | None,
        cmd: JointCommand,
        *,
        now: float,
        packed: np.ndarray | None = None,
    ) -> SafetyVerdict:
        """``check(state, obs, action, now=now)`` and, when its verdict is ok, ``filter(cmd, state)`` into
        ``self.filtered`` (None when the verdict is not ok: nothing was filtered). The same verdict, counters,
        command, previous target and filter_stats as the two calls (tests/deploy/test_kernels.py), in one compiled
        call on the healthy tick (kernels.safety_screen_filter) where the two would cost two calls and their Python.

        For the policy tick in RUN once the hand-over is complete, where the state machine passes the policy's
        command through unchanged (``StateMachine.handed_over``): the command to filter is known before the
        verdict. packed: ``state``'s bytes in ``kernels.PACKED_LAYOUT`` (``loop.PackedState.buffer``) when the
        caller knows ``state``'s arrays are its views; None runs the screen and the filter as two calls.
        """
        code = self._fast.screen_filter(state, obs, action, cmd, now, packed)
        if code == NOT_FUSED:
            # The first tick of a new observation or action array (check() accepts it for the compiled screen),
            # a command that is not one block, no packed state: the two calls.
            verdict = self.check(state, obs, action, now=now)
            self.filtered = self.filter(cmd, state) if verdict.ok else None
            return verdict
        v = self._verdict
        if not v.ok:
            v.clear()
        if code == FILTERED:
            self.filtered = self._out
        elif code == FILTER_DECLINED:
            self.filtered = self._filter.reference(cmd, state)
        else:
            self._checks.evaluate(state, obs, action, now, None)
            self.filtered = None if not v.ok else self.filter(cmd, state)
        if v.trigger is not self._last_logged:
            self._log_change(v)
        return v

    def _log_change(self, v: SafetyVerdict) -> None:
        """Log when the reported trigger changes (one that stays on must not print 50 lines a second); latch the
        first trip."""
        if not v.ok:
            log.warning("safety %s → %s: %s", v.trigger.value, v.action.name, v.reason)
            if self.first_trip is None:
                self.first_trip = v.copy()
        self._last_logged = v.trigger

    # -- filter ----------------------------------------------------------------------------------------------------

    def filter(self, cmd: JointCommand, state: RobotState) -> JointCommand:
        """The command, made safe, in the layer's own buffer (overwritten by the next call). See the package docstring.

        ``cmd`` and ``state`` must be in the layer's joint order. Never raises on values (NaN, Inf, negative gains):
        whatever comes in, every field of the result is finite and within the soft limits, velocity, kp_max, kd_max,
        effort, and the torque estimate within the cap for every joint with a usable state.
        """
        names = self.joint_names
        if (cmd.joint_names is not names and cmd.joint_names != names) or (
            state.joint_names is not names and state.joint_names != names
        ):
            raise ValueError("command and state must be in the safety layer's joint order (the backend's)")
        if not self._filter.have_prev:
            self._filter.init_prev(state)
        return self._fast.filter(cmd, state)
