"""The compiled fast path: the screen, the filter and both fused, as calls of the numba kernels.

Three kernels (``deploy.kernels``): ``safety_screen`` is ``NumpyScreen.clear`` in one call, ``safety_filter`` is
``CommandFilter.reference`` when nothing needs replacing or capping, ``safety_screen_filter`` is both on the healthy
RUN tick. Each errs one way only: where a kernel cannot answer (a dtype it was not compiled for, a command that
needs the slow steps, a screen that fails) it writes nothing and the numpy code decides. tests/deploy/test_kernels.py
runs this path against the numpy one (``screen_flags = filter_flags = -1``), tick by tick, bit for bit.

The kernels read the fused block (``layout.py``): this module only prepares their scalar arguments.
"""

from __future__ import annotations

import numpy as np

from g1stack.deploy import kernels
from g1stack.deploy.safety.config import SafetyConfig
from g1stack.deploy.safety.filter import CommandFilter
from g1stack.deploy.safety.layout import FusedBlock
from g1stack.deploy.safety.screen import NumpyScreen
from g1stack.deploy.safety.triggers import TickCounters
from g1stack.deploy.safety.ufuncs import F32, F64
from g1stack.hw_drivers.types import JointCommand, RobotState

NOT_FUSED = -1
"""``FastPath.screen_filter``: the fused call does not apply (nothing done; run check, then filter)."""
SCREEN_FAILED = 0
"""The fused kernel's screen failed: nothing written; the exact checks decide, then (if ok) the filter."""
FILTER_DECLINED = 1
"""The screen passed, the compiled filter declined: nothing written; the numpy filter runs."""
FILTERED = 2
"""Both passed: the command rows hold the filtered command, the previous target is updated."""


class FastPath:
    """The compiled paths of one layer, and the switches that turn them off.

    ``screen_flags`` / ``filter_flags``: the kernels' ``flags`` (enabled triggers, filter steps as bits), or −1
    where numba is missing: then every call here goes to the numpy screen and filter.
    """

    def __init__(
        self,
        config: SafetyConfig,
        counters: TickCounters,
        fused: FusedBlock,
        screen: NumpyScreen,
        command_filter: CommandFilter,
    ) -> None:
        c = config
        self.config = config
        self.joint_names = command_filter.joint_names
        self._counters = counters
        self._fused = fused
        self._screen = screen
        self._filter = command_filter
        # The compiled screen: enabled triggers as bits, the per-joint thresholds as the fused block's screen rows,
        # the action limits as Python floats.
        bits = (
            (c.stale_enabled, kernels.SCREEN_STALE),
            (c.bus_enabled, kernels.SCREEN_BUS),
            (c.motor_error_enabled, kernels.SCREEN_MOTOR_ERROR),
            (c.fall_enabled, kernels.SCREEN_FALL),
            (c.action_limit_enabled, kernels.SCREEN_ACTION),
            (c.joint_limit_enabled, kernels.SCREEN_JOINT_LIMIT),
            (c.nonfinite_enabled, kernels.SCREEN_NONFINITE),
            (c.temperature_enabled, kernels.SCREEN_TEMPERATURE),
        )
        self.screen_flags: int = sum(bit for on, bit in bits if on) if kernels.AVAILABLE else -1
        """``kernels.safety_screen``'s flags (SCREEN_IMU is added per state), −1: the numpy screen runs."""
        self._action_limit32_f, self._action_limit64_f = float(screen.action_limit32), float(screen.action_limit64)
        self._fall_cos_clear = screen.fall_cos_clear
        self._screen_obs: np.ndarray | None = None  # the last obs / action accepted by the compiled screen
        self._screen_action: np.ndarray | None = None
        self._screen_action_limit = 0.0
        # Config figures as plain attributes (a frozen dataclass attribute costs a lookup through its instance).
        self._stale_ms, self._stale_repeats_limit = c.stale_max_age_ms, c.stale_max_repeats
        self._bus_ticks_limit, self._min_height = c.bus_max_unhealthy_ticks, c.fall_min_height
        n = len(self.joint_names)
        self._no_obs = np.zeros((0, 0), dtype=np.float32)
        self._no_action = np.zeros((1, 0), dtype=np.float32)
        self._no_temperature = np.zeros(n)
        # The compiled filter: its steps as bits, its constants the fused block's filter rows.
        self.filter_flags: int = (
            (
                (kernels.FILTER_RATE if c.rate_limit_enabled else 0)
                | (kernels.FILTER_TORQUE if c.torque_cap_enabled else 0)
                | (0 if command_filter.soft_in_hard else kernels.FILTER_HARD)
            )
            if kernels.AVAILABLE
            else -1
        )
        """``kernels.safety_filter``'s flags, −1: the numpy filter runs."""

    def clear(
        self,
        state: RobotState,
        obs: np.ndarray | None,
        action: np.ndarray | None,
        now: float,
        base_height: float | None,
    ) -> bool:
        """``NumpyScreen.clear`` (same arguments, same answer) in one compiled call where the arrays allow."""
        fast = self.screen_flags
        if fast >= 0:
            # Arrays of the types the kernel was compiled for are remembered by identity (the tick passes the
            # runtime's obs and raw action every time).
            if obs is None:
                obs = self._no_obs
            elif obs is not self._screen_obs:
                if obs.dtype is not F32 or obs.ndim != 2 or not obs.flags.c_contiguous:
                    return self._screen.clear(state, obs, action, now, base_height)
                self._screen_obs = obs
            if action is None:
                action, limit = self._no_action, 0.0
            elif action is self._screen_action:
                limit = self._screen_action_limit
            else:
                if not action.size:
                    action, limit = self._no_action, 0.0
                elif action.ndim != 2 or not action.flags.c_contiguous or action.dtype not in (F32, F64):
                    return self._screen.clear(state, obs, action, now, base_height)
                else:
                    limit = self._action_limit32_f if action.dtype is F32 else self._action_limit64_f
                    self._screen_action, self._screen_action_limit = action, limit
            temperature = state.temperature
            if temperature.dtype is not F64:
                if self.config.temperature_enabled:
                    return False  # the exact check compares in the array's own precision
                temperature = self._no_temperature  # not read: keeps the kernel's one compiled signature
            counters = self._counters
            clear: bool = kernels.safety_screen(
                state.q,
                state.dq,
                state.imu_quat,
                state.imu_gyro,
                temperature,
                state.joint_fault,
                state.motor_error,
                obs,
                action,
                self._fused.screen_limits,
                fast | kernels.SCREEN_IMU if state.has_imu else fast,
                counters.fresh(state, now, self._stale_ms, self._stale_repeats_limit),
                counters.unhealthy < self._bus_ticks_limit,
                base_height is None or self._min_height is None or not base_height <= self._min_height,
                self._fall_cos_clear,
                limit,
            )
            return clear
        return self._screen.clear(state, obs, action, now, base_height)

    def filter(self, cmd: JointCommand, state: RobotState) -> JointCommand:
        """``CommandFilter.reference`` (same result), in one compiled call when nothing needs replacing or capping
        (the healthy tick); otherwise the kernel writes nothing and the numpy filter decides. Joint order checked
        and the previous target set by the caller."""
        f = self._filter
        flags = self.filter_flags
        if flags >= 0:
            source = f.source_block(cmd)
            if source is None:
                f.copy_in(cmd)
                source = f.block
            fused = self._fused
            if kernels.safety_filter(source, state.q, state.dq, fused.work, fused.filter_const, fused.prev_target,
                                     flags):  # fmt: skip
                return f.out
        return f.reference(cmd, state)

    def screen_filter(
        self,
        state: RobotState,
        obs: np.ndarray | None,
        action: np.ndarray | None,
        cmd: JointCommand,
        now: float,
        packed: np.ndarray | None,
    ) -> int:
        """The screen and the filter of ``cmd`` in one compiled call (``kernels.safety_screen_filter``).

        NOT_FUSED, having done nothing, unless ``packed`` holds ``state``'s bytes, ``obs`` and ``action`` are the
        arrays the compiled screen accepted last (``clear`` accepts a new one), ``cmd`` is one block, the previous
        target is set and both are in the layer's joint order. Otherwise it counts the state (``TickCounters.advance``,
        as a check does) and returns the kernel's code: SCREEN_FAILED, FILTER_DECLINED or FILTERED.
        """
        flags = self.screen_flags
        block = self._filter.source_block(cmd) if flags >= 0 and self.filter_flags >= 0 else None
        names = self.joint_names
        if (
            block is None
            or packed is None
            or obs is None
            or obs is not self._screen_obs
            or action is None
            or action is not self._screen_action
            or not self._filter.have_prev
            or (state.joint_names is not names and state.joint_names != names)
            or (cmd.joint_names is not names and cmd.joint_names != names)
        ):
            return NOT_FUSED
        counters = self._counters
        counters.advance(state)
        code: int = kernels.safety_screen_filter(
            packed,
            obs,
            action,
            self._fused.array,
            flags | kernels.SCREEN_IMU if state.has_imu else flags,
            counters.fresh(state, now, self._stale_ms, self._stale_repeats_limit),
            counters.unhealthy < self._bus_ticks_limit,
            self._fall_cos_clear,
            self._screen_action_limit,
            block,
            self.filter_flags,
        )
        return code
