"""RobotSpec: the joints, limits and gains of one robot variant, as data.

Everything a policy and a driver must agree on about the robot lives here: joint names in the canonical
(SDK motor-slot) order, position ranges, effort and velocity limits, motor armature, PD gains, action
scales and the default pose. Arrays are exposed in that canonical order, shape ``(num_joints,)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, overload

import numpy as np

from g1stack.contract.dataclass_io import Range, check_fields


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint of the robot."""

    name: str
    """MJCF/URDF joint name, e.g. ``"left_knee_joint"``."""
    sdk_index: int
    """Motor slot in the Unitree low-level messages (LowCmd_/LowState_ ``motor_cmd[i]``)."""
    lower: Annotated[float, Range(unit="rad")]
    """Hard position limit, rad."""
    upper: Annotated[float, Range(unit="rad")]
    """Hard position limit, rad."""
    effort: Annotated[float, Range(unit="N·m")]
    """Peak torque, N·m."""
    velocity: Annotated[float, Range(unit="rad/s")]
    """Peak joint speed, rad/s."""
    motor: str
    """Motor model name, e.g. ``"7520-22"`` (key into the motor table)."""
    armature: Annotated[float, Range(unit="kg·m²")]
    """Reflected rotor inertia at the joint, kg·m²."""
    kp: Annotated[float, Range(unit="N·m/rad")]
    """Position gain, N·m/rad."""
    kd: Annotated[float, Range(unit="N·m·s/rad")]
    """Velocity gain, N·m·s/rad."""
    action_scale: Annotated[float, Range(unit="rad")]
    """rad per unit of policy action: target = default_pos + action_scale · action."""
    default_pos: Annotated[float, Range(unit="rad")]
    """Joint position of the default (nominal standing) pose, rad."""

    def __post_init__(self) -> None:
        check_fields(self, lambda field, message: ValueError(f"joint {self.name!r}: {field}: {message}"))
        if not self.lower < self.upper:
            raise ValueError(f"joint {self.name!r}: lower limit {self.lower} must be below upper {self.upper}")
        if not self.lower <= self.default_pos <= self.upper:
            raise ValueError(
                f"joint {self.name!r}: default position {self.default_pos} outside [{self.lower}, {self.upper}]"
            )
        for label in ("effort", "velocity", "armature", "kp", "kd", "action_scale"):
            if getattr(self, label) <= 0.0:
                raise ValueError(f"joint {self.name!r}: {label} must be positive, got {getattr(self, label)}")
        if self.sdk_index < 0:
            raise ValueError(f"joint {self.name!r}: sdk_index must be >= 0")


class _JointArray:
    """A RobotSpec attribute read like a property: the JointSpec field of the same name over every joint, canonical
    order, as a fresh read-only float64 array. Shape: (num_joints,)."""

    @classmethod
    def each(cls, count: int) -> tuple[_JointArray, ...]:
        """``count`` of them, to unpack into as many names."""
        return tuple(cls() for _ in range(count))

    def __set_name__(self, owner: type, name: str) -> None:
        self.field = name

    @overload
    def __get__(self, spec: None, owner: type | None = None) -> _JointArray: ...

    @overload
    def __get__(self, spec: RobotSpec, owner: type | None = None) -> np.ndarray: ...

    def __get__(self, spec: RobotSpec | None, owner: type | None = None) -> np.ndarray | _JointArray:
        return self if spec is None else spec._array(self.field)


@dataclass(frozen=True)
class RobotSpec:
    """A robot variant: its joints in canonical order plus the figures deploy checks against a policy."""

    variant: str
    """Variant id, e.g. ``"g1_29dof"``; a policy trained for one variant is refused on another."""
    mode_machine: int
    """Robot type code the G1 firmware reports in LowState_ and expects echoed in LowCmd_."""
    joints: tuple[JointSpec, ...]
    """Actuated joints in canonical (SDK motor-slot) order."""
    soft_limit_factor: float = 0.9
    """Soft limits are this fraction of the hard range, about the range centre (dimensionless)."""
    nominal_pelvis_height: float = 0.76
    """Pelvis height above the floor in the default pose, m (nominal; sim computes the exact value)."""
    num_sdk_motor_slots: int = 35
    """Motor slots in the low-level messages; only ``sdk_index`` of each joint is used."""
    source: str = ""
    """Where the figures come from (free text, shown by ``g1stack robot info``)."""
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"robot {self.variant!r}: duplicate joint names {dupes}")
        slots = [j.sdk_index for j in self.joints]
        if len(set(slots)) != len(slots):
            raise ValueError(f"robot {self.variant!r}: two joints share one SDK motor slot")
        if any(s >= self.num_sdk_motor_slots for s in slots):
            raise ValueError(f"robot {self.variant!r}: SDK slot beyond {self.num_sdk_motor_slots - 1}")
        if slots != sorted(slots):
            raise ValueError(f"robot {self.variant!r}: joints must be listed in SDK motor-slot order")
        if not 0.0 < self.soft_limit_factor <= 1.0:
            raise ValueError(f"soft_limit_factor must be in (0, 1], got {self.soft_limit_factor}")
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    # -- lookups --------------------------------------------------------------------------------------

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint_index(self, name: str) -> int:
        """Canonical index of joint ``name``; KeyError naming the variant if it has no such joint."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"robot {self.variant!r} has no joint {name!r}") from None

    def joint(self, name: str) -> JointSpec:
        return self.joints[self.joint_index(name)]

    # -- arrays, shape (num_joints,), float64 -----------------------------------------------------------

    def _array(self, attr: str) -> np.ndarray:
        out = np.array([getattr(j, attr) for j in self.joints], dtype=np.float64)
        out.flags.writeable = False
        return out

    @property
    def sdk_indices(self) -> np.ndarray:
        out = np.array([j.sdk_index for j in self.joints], dtype=np.int64)
        out.flags.writeable = False
        return out

    # Every float field of JointSpec (units there) over the joints: lower, upper, effort, velocity, armature, kp,
    # kd, action_scale, default_pos.
    lower, upper, effort, velocity, armature, kp, kd, action_scale, default_pos = _JointArray.each(9)

    @property
    def soft_lower(self) -> np.ndarray:
        """Soft lower limit, rad: centre − factor · half-range."""
        centre, half = 0.5 * (self.upper + self.lower), 0.5 * (self.upper - self.lower)
        limit: np.ndarray = centre - self.soft_limit_factor * half
        return limit

    @property
    def soft_upper(self) -> np.ndarray:
        """Soft upper limit, rad: centre + factor · half-range."""
        centre, half = 0.5 * (self.upper + self.lower), 0.5 * (self.upper - self.lower)
        limit: np.ndarray = centre + self.soft_limit_factor * half
        return limit

    def table(self) -> list[dict[str, object]]:
        """One dict per joint (JSON-ready), canonical order, with soft limits included."""
        soft_lo, soft_hi = self.soft_lower, self.soft_upper
        rows = []
        for i, j in enumerate(self.joints):
            rows.append(
                {
                    "index": i,
                    "sdk_index": j.sdk_index,
                    "name": j.name,
                    "lower": j.lower,
                    "upper": j.upper,
                    "soft_lower": float(soft_lo[i]),
                    "soft_upper": float(soft_hi[i]),
                    "effort": j.effort,
                    "velocity": j.velocity,
                    "motor": j.motor,
                    "armature": j.armature,
                    "kp": j.kp,
                    "kd": j.kd,
                    "action_scale": j.action_scale,
                    "default_pos": j.default_pos,
                }
            )
        return rows
