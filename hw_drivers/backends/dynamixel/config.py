"""The ``options`` of a dynamixel profile: the bus (port, baud rate, polling) and each servo with its joint, model
and mounting; pure data, checked in ``__post_init__``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from g1stack.contract.dataclass_io import POSITIVE, Range, check_fields
from g1stack.hw_drivers.backends.dynamixel.control_table import SDK_BAUD_RATES, X_SERIES_MODELS


@dataclass(frozen=True)
class ServoConfig:
    """One servo and the joint it drives."""

    joint: str
    """Joint name (a profile joint, usually declared in ``extra_joints``)."""
    id: int
    """Servo ID on the bus, 0..252."""
    model: str
    """A key of X_SERIES_MODELS, e.g. "xl330-m288"; configure() checks it against the servo's Model_Number."""
    direction: int = 1
    """+1 or −1: the sign of joint motion for positive servo rotation."""
    zero_offset: Annotated[float, Range(unit="rad")] = 0.0
    """Joint position at which the servo sits at its centre tick 2048, rad (m for a linear joint)."""
    scale: Annotated[float, POSITIVE] = 1.0
    """Joint units per servo radian (> 0): 1 for a joint on the horn; a gear ratio 1/N; for a linear gripper joint
    the pinion radius, m/rad (its torque/effort figures are then forces, N)."""

    def __post_init__(self) -> None:
        model_names = ", ".join(X_SERIES_MODELS)
        if not 0 <= self.id <= 252:
            raise ValueError(f"servo {self.joint}: id {self.id} outside 0..252")
        if self.model not in X_SERIES_MODELS:
            raise ValueError(f"servo {self.joint}: unknown model {self.model!r}; known: {model_names}")
        if self.direction not in (1, -1):
            raise ValueError(f"servo {self.joint}: direction must be 1 or -1, got {self.direction}")
        check_fields(self, lambda name, message: ValueError(f"servo {self.joint}: {name}: {message}"))


@dataclass(frozen=True)
class DynamixelConfig:
    """The ``options`` of a dynamixel profile."""

    device: str
    """Serial port of the bus adapter, e.g. /dev/serial/by-id/usb-FTDI_…-if00-port0 (stable across reboots)."""
    servos: tuple[ServoConfig, ...]
    """Every servo on the bus, one per profile joint."""
    baudrate: int = 1_000_000
    """Bus rate, baud: one of SDK_BAUD_RATES and the servos' Baud_Rate register (factory default 57600)."""
    protocol: float = 2.0
    """Dynamixel protocol version; only 2.0 is supported."""
    slow_poll_s: Annotated[float, Range(gt=0.0, unit="s")] = 0.5
    """Period of the torque / hardware-error / temperature poll, s."""
    max_temperature_c: Annotated[float, Range(unit="°C")] = 70.0
    """Present_Temperature at or above which a joint is OVER_TEMPERATURE, °C (the XL330's shutdown limit is 70)."""
    latency_budget_s: Annotated[float, Range(ge=0.0, unit="s")] = 0.0
    """Host-side receive latency to allow for on top of the wire time when checking read_timeout_s, s (an FTDI
    adapter adds up to its latency_timer: 16 ms by default, 1 ms after ``echo 1 > …/latency_timer``)."""

    def __post_init__(self) -> None:
        if self.protocol != 2.0:
            raise ValueError(f"protocol {self.protocol}: only Dynamixel Protocol 2.0 is supported")
        if self.baudrate not in SDK_BAUD_RATES:
            raise ValueError(f"baudrate {self.baudrate} is not one the dynamixel_sdk accepts: {SDK_BAUD_RATES}")
        if not self.servos:
            raise ValueError("servos: at least one servo is needed")
        ids = [s.id for s in self.servos]
        joints = [s.joint for s in self.servos]
        columns: tuple[tuple[str, list[object]], ...] = (("id", list(ids)), ("joint", list(joints)))
        for what, values in columns:
            dupes = sorted({v for v in values if values.count(v) > 1}, key=str)
            if dupes:
                raise ValueError(f"servos: duplicate {what}(s) {dupes}")
        check_fields(self)
