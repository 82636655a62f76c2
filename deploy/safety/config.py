"""SafetyConfig: every limit and trigger of the safety layer, its validation, and its YAML form.

The schema only: what each trigger checks is in ``triggers.py``, what the filter does with the limits in
``filter.py``. The fields are read from a session's ``safety:`` mapping (``deploy.config``) by ``from_dict``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Annotated, Any

from g1stack.contract.dataclass_io import Range, check_fields
from g1stack.deploy.errors import DeployConfigError
from g1stack.deploy.safety.verdict import TRIGGERS, SafetyAction, Trigger
from g1stack.hw_drivers.types import JointFault


def _action(value: object, field: str) -> SafetyAction:
    if isinstance(value, SafetyAction) and value is not SafetyAction.NONE:
        return value
    if isinstance(value, str) and value.lower() in ("damp", "estop"):
        return SafetyAction[value.upper()]
    raise DeployConfigError(field, f"must be DAMP or ESTOP (or 'damp' / 'estop'), got {value!r}")


@dataclass(frozen=True)
class SafetyConfig:
    """Every limit and trigger of the safety layer. Validated at construction (DeployConfigError naming the field)."""

    # -- command filters (always applied in this order; each can be switched off) --
    soft_limit_enabled: bool = True
    """Clamp position targets to the soft limits (otherwise only to the hard limits)."""
    soft_limit_factor: Annotated[float, Range(gt=0.0, le=1.0)] = 0.9
    """Soft range as a fraction of the hard range about its centre, dimensionless, (0, 1] (the G1 RobotSpec's 0.9)."""
    rate_limit_enabled: bool = True
    """Limit how far a position target may move per policy tick."""
    max_target_rate: Annotated[float, Range(gt=0.0, unit="rad/tick")] = 0.5
    """Largest change of a position target per policy tick, rad/tick (0.5 rad/tick = 25 rad/s at 50 Hz)."""
    torque_cap_enabled: bool = True
    """Cap the estimated motor torque kp·(q* − q) + kd·(dq* − dq) + τ (see the module docstring)."""
    torque_cap_factor: Annotated[float, Range(gt=0.0, le=1.0)] = 1.0
    """Torque cap as a fraction of each joint's effort limit, dimensionless, (0, 1]."""
    damping_kd: Annotated[float, Range(ge=0.0, unit="N·m·s/rad")] = 2.0
    """kd of the DAMP command and of joints whose state is not usable, N·m·s/rad (clipped to kd_max)."""

    # -- triggers --
    nonfinite_enabled: bool = True
    """Trip on NaN/Inf in the state (q, dq, IMU when present), the observation or the raw action."""
    nonfinite_action: SafetyAction = SafetyAction.DAMP
    """What a non-finite value asks for."""

    stale_enabled: bool = True
    """Trip on an old state or one whose sequence number stopped advancing."""
    stale_max_age_ms: Annotated[float, Range(gt=0.0, unit="ms")] = 50.0
    """State age (now − state.timestamp) that trips, ms (2.5 policy periods at 50 Hz)."""
    stale_max_repeats: Annotated[int, Range(ge=1, unit="ticks")] = 3
    """Consecutive checks without a new ``seq`` (or ``device_tick``, where the device has one) that trip, ticks."""
    stale_action: SafetyAction = SafetyAction.DAMP
    """What a stale state asks for."""

    bus_enabled: bool = True
    """Trip on bus health: unhealthy reads in a row, or a joint fault that cannot be transient."""
    bus_max_unhealthy_ticks: Annotated[int, Range(ge=1, unit="ticks")] = 3
    """Consecutive checks with ``state.healthy`` False that trip, ticks (one CRC or timeout glitch does not)."""
    bus_immediate_faults: tuple[JointFault, ...] = (JointFault.DISCONNECTED,)
    """JointFault codes that trip at once on any joint (TIMEOUT, CRC, STALE, MALFORMED count as unhealthy reads)."""
    bus_action: SafetyAction = SafetyAction.DAMP
    """What a bus fault asks for."""

    motor_error_enabled: bool = True
    """Trip on motor error bits."""
    motor_error_mask: Annotated[int, Range(ge=0, le=0xFFFFFFFF)] = 0xFFFFFFFF
    """Error bits that count (``state.motor_error & mask``), unsigned 32-bit; the meaning of bits is per protocol."""
    motor_error_action: SafetyAction = SafetyAction.DAMP
    """What a motor error asks for."""

    temperature_enabled: bool = True
    """Trip on a hot motor."""
    max_temperature_c: Annotated[float, Range(gt=-273.15, unit="°C")] = 90.0
    """Motor temperature that trips, °C (conservative; the motors' own protection is higher — tune per motor)."""
    temperature_action: SafetyAction = SafetyAction.DAMP
    """What an over-temperature asks for."""

    joint_limit_enabled: bool = True
    """Trip when a measured joint is beyond its hard range (an encoder fault, a broken linkage, a wrong offset)."""
    joint_limit_margin: Annotated[float, Range(ge=0.0, unit="rad")] = 0.1
    """How far beyond the hard range a measured position trips, rad."""
    joint_limit_action: SafetyAction = SafetyAction.DAMP
    """What a joint beyond its range asks for."""

    fall_enabled: bool = True
    """Trip on a fall: tilt from the IMU (when the state has one), pelvis height (when given to check)."""
    fall_max_tilt: Annotated[float, Range(gt=0.0, le=math.pi, unit="rad")] = 1.0
    """Angle between the base z axis and world up that trips, rad (1.0 rad ≈ 57°)."""
    fall_min_height: Annotated[float | None, Range(ge=0.0, unit="m")] = 0.35
    """Pelvis height that trips, m (nominal 0.76 m standing); None = no height check."""
    fall_action: SafetyAction = SafetyAction.DAMP
    """What a fall asks for."""

    action_limit_enabled: bool = True
    """Trip on a runaway policy output."""
    max_abs_action: Annotated[float, Range(gt=0.0)] = 50.0
    """|raw action| that trips, action units (trained G1 policies stay within about ±10)."""
    action_limit_action: SafetyAction = SafetyAction.DAMP
    """What a runaway action asks for (ESTOP suits hardware: a policy that diverged once will diverge again)."""

    # -- loop triggers (deploy.monitors, on the policy tick) --
    writer_enabled: bool = True
    """Trip when the command writer's heartbeat (the end of its last cycle) is too old: it is wedged (e.g. inside
    ``backend.read``) and nothing reaches the motors."""
    writer_max_gap_ms: Annotated[float, Range(gt=0.0, unit="ms")] = 40.0
    """Heartbeat age that trips, ms (20 writer cycles at 500 Hz; the stale trigger follows at 50 ms)."""
    writer_action: SafetyAction = SafetyAction.DAMP
    """What a wedged writer asks for."""

    overrun_enabled: bool = True
    """Trip when too many recent policy ticks ended after the next deadline (a policy slower than its period runs
    at the wrong rate: the observation history and the motion's clock no longer match training)."""
    overrun_max_late: Annotated[int, Range(ge=1, unit="ticks")] = 10
    """k: overran ticks among the last ``overrun_window`` that trip, ticks."""
    overrun_window: Annotated[int, Range(ge=1, unit="ticks")] = 50
    """n: ticks looked back over, ticks (1 s at 50 Hz)."""
    overrun_action: SafetyAction = SafetyAction.DAMP
    """What too many overruns ask for."""

    frozen_encoder_enabled: bool = True
    """Trip when a joint commanded to move reports exactly the same position for ``frozen_encoder_ticks`` fresh
    states in a row (a stuck encoder: valid checksum, in-range value, never changing)."""
    frozen_encoder_ticks: Annotated[int, Range(ge=1, unit="ticks")] = 25
    """Fresh states in a row with a bit-identical position that trip, ticks (0.5 s at 50 Hz)."""
    frozen_encoder_min_error: Annotated[float, Range(gt=0.0, unit="rad")] = 0.05
    """|q* − q| (with kp > 0) from which a joint counts as commanded to move, rad (a joint held at its target may
    legitimately read the same count)."""
    frozen_encoder_action: SafetyAction = SafetyAction.DAMP
    """What a frozen encoder asks for."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_enabled") and not isinstance(value, bool):
                raise DeployConfigError(f.name, f"must be true or false, got {value!r}")
        for trigger in TRIGGERS:
            name = f"{trigger.value}_action"
            set_(self, name, _action(getattr(self, name), name))
        check_fields(self, DeployConfigError)  # the Range of each number field
        if self.overrun_max_late > self.overrun_window:
            raise DeployConfigError(
                "overrun_max_late", f"must be <= overrun_window ({self.overrun_window}), got {self.overrun_max_late}"
            )
        given: tuple[int | str, ...] = self.bus_immediate_faults  # from YAML: names or codes, not yet JointFaults
        try:
            faults = tuple(JointFault(f) if not isinstance(f, str) else JointFault[f.upper()] for f in given)
        except (KeyError, ValueError, TypeError):
            known = [f.name for f in JointFault if f is not JointFault.OK]
            raise DeployConfigError(
                "bus_immediate_faults", f"must list JointFault names {known}, got {self.bus_immediate_faults!r}"
            ) from None
        if JointFault.OK in faults:
            raise DeployConfigError("bus_immediate_faults", "must not list OK")
        set_(self, "bus_immediate_faults", faults)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SafetyConfig:
        """Build from a YAML-style mapping; unknown keys are refused (a typo never silently keeps a default)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise DeployConfigError(unknown[0], f"unknown safety setting; known: {sorted(known)}")
        return cls(**values)

    def as_dict(self) -> dict[str, Any]:
        """Plain values (enum names as lower-case strings), for the session snapshot; ``from_dict`` reads it back."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, SafetyAction):
                out[key] = value.name.lower()
        out["bus_immediate_faults"] = [f.name for f in self.bus_immediate_faults]
        return out

    def action_of(self, trigger: Trigger) -> SafetyAction:
        action: SafetyAction = getattr(self, f"{trigger.value}_action")
        return action

    def enabled(self, trigger: Trigger) -> bool:
        return bool(getattr(self, f"{trigger.value}_enabled"))
