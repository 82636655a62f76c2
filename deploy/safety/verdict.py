"""What the safety layer says: the actions a trigger can ask for, the triggers, and the verdict of one check.

The triggers themselves (what fires when) are documented in the package docstring; the exact checks are in
``triggers.py``, their thresholds in ``config.py``.
"""

from __future__ import annotations

import enum
import math

import numpy as np


class SafetyAction(enum.IntEnum):
    """What a trigger asks for, by severity."""

    NONE = 0
    """Nothing fired."""
    DAMP = 1
    """Send the damping command (kp = 0, kd = damping_kd); recoverable once the operator re-arms."""
    ESTOP = 2
    """Emergency stop: damping, latched by the state machine until an explicit reset (`g1stack ctl reset` → DAMP)."""


class Trigger(enum.Enum):
    """A safety trigger; its value is the prefix of its fields in SafetyConfig."""

    NONE = "none"
    NONFINITE = "nonfinite"
    STALE = "stale"
    BUS = "bus"
    MOTOR_ERROR = "motor_error"
    TEMPERATURE = "temperature"
    JOINT_LIMIT = "joint_limit"
    FALL = "fall"
    ACTION_LIMIT = "action_limit"
    WRITER = "writer"
    OVERRUN = "overrun"
    FROZEN_ENCODER = "frozen_encoder"


LOOP_TRIGGERS: tuple[Trigger, ...] = (Trigger.WRITER, Trigger.OVERRUN, Trigger.FROZEN_ENCODER)
"""Triggers that need more than one state to see: the command writer's heartbeat, the policy loop's own timing, a
joint that does not follow its command. Evaluated by ``deploy.monitors.LoopMonitors`` on the policy tick."""
STATE_TRIGGERS: tuple[Trigger, ...] = tuple(t for t in Trigger if t is not Trigger.NONE and t not in LOOP_TRIGGERS)
"""Triggers ``SafetyLayer.check`` evaluates on one state, observation and action."""
TRIGGERS: tuple[Trigger, ...] = STATE_TRIGGERS + LOOP_TRIGGERS
"""Every trigger, in evaluation order (the blackbox's ``verdict`` column is 1 + the index here)."""
_INDEX = {t: i for i, t in enumerate(TRIGGERS)}
"""Trigger → its index in TRIGGERS (and in ``SafetyVerdict.fired``)."""


class SafetyVerdict:
    """The outcome of one ``check``. The layer returns the same object every tick: ``copy()`` what you keep."""

    __slots__ = ("action", "fired", "joint", "ok", "reason", "threshold", "trigger", "value")

    def __init__(self) -> None:
        self.ok = True
        """True when nothing fired."""
        self.trigger = Trigger.NONE
        """The trigger the verdict reports (the most severe that fired; the first of equals)."""
        self.action = SafetyAction.NONE
        """What it asks for."""
        self.reason = ""
        """One human-readable line: what fired, where, the value and the threshold."""
        self.joint = ""
        """The joint concerned, "" when none."""
        self.value = math.nan
        """The offending value, in the trigger's unit (rad, ms, ticks, °C, m, action units)."""
        self.threshold = math.nan
        """The threshold it reached, same unit."""
        self.fired = np.zeros(len(TRIGGERS), dtype=bool)
        """Every trigger that fired this tick, in TRIGGERS order. Shape: (len(TRIGGERS),)."""

    def clear(self) -> None:
        if not self.ok:
            self.ok, self.trigger, self.action, self.reason = True, Trigger.NONE, SafetyAction.NONE, ""
            self.joint, self.value, self.threshold = "", math.nan, math.nan
            self.fired.fill(False)

    def fired_triggers(self) -> tuple[Trigger, ...]:
        return tuple(t for t, f in zip(TRIGGERS, self.fired, strict=True) if f)

    def copy(self) -> SafetyVerdict:
        out = SafetyVerdict()
        out.ok, out.trigger, out.action, out.reason = self.ok, self.trigger, self.action, self.reason
        out.joint, out.value, out.threshold = self.joint, self.value, self.threshold
        out.fired[:] = self.fired
        return out

    def as_dict(self) -> dict[str, object]:
        return {
            "ok": self.ok,
            "trigger": self.trigger.value,
            "action": self.action.name.lower(),
            "reason": self.reason,
            "joint": self.joint,
            "value": self.value,
            "threshold": self.threshold,
            "fired": [t.value for t in self.fired_triggers()],
        }

    def __repr__(self) -> str:
        if self.ok:
            return "SafetyVerdict(ok)"
        return f"SafetyVerdict({self.action.name} {self.trigger.value}: {self.reason})"
