"""The options of a ``backend: can`` profile: the bus, the motors on it (id, model, mounting, reply layout) and the
reply-layout constants; pure data, checked in ``__post_init__``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

from g1stack.contract.dataclass_io import POSITIVE, Range, check_fields
from g1stack.hw_drivers.codecs import mit_can as mit

REPLY_LAYOUTS = ("auto", "plain", "ak", "damiao")
"""How a motor's reply bytes 6–7 and its byte-0 id are laid out (see :class:`MotorConfig.reply_layout`)."""

REPLY_LENGTH = {"plain": mit.REPLY_MIN_SIZE, "ak": mit.REPLY_MAX_SIZE, "damiao": mit.REPLY_MAX_SIZE}
"""Shortest reply accepted per layout, bytes (plain accepts 6–8 and ignores bytes 6–7)."""

AK_TEMP_RANGE = (-20.0, 127.0)
"""°C mapped onto the 8-bit temperature byte of AK 8-byte replies (canmotorlib C_MIN/C_MAX)."""

DAMIAO_ENABLED = 0x1
"""Damiao state nibble: 0 = disabled, 1 = enabled, 8…E = faults (over/under-voltage, over-current, over-temperature,
communication loss, overload)."""

DAMIAO_FAULT_MIN = 0x8
MOTOR_DISABLED_WHILE_ACTIVE = 0x100
"""Synthetic ``motor_error`` bit (not a motor code): a Damiao reports itself disabled while the backend drives it
(it rebooted or dropped out of enable and applies no torque)."""

MAX_STANDARD_ID = 0x7FF


@dataclass(frozen=True)
class MotorConfig:
    """One motor on the bus and the joint it drives."""

    joint: str
    """The joint this motor drives (one of the profile's joints)."""
    can_id: int
    """Standard (11-bit) arbitration id the motor's commands go to, 0…0x7FF; the motor puts its low 8 bits (Damiao:
    low 4 bits) in byte 0 of every reply."""
    model: str
    """Motor model / firmware whose ranges scale the frames: a ``mit_can.MOTOR_RANGES`` name (``"ak10-9-v1.1"``,
    ``"dm8009"``, ``"mit-classic"`` …). Must equal the motor's own flash/register values."""
    direction: int = 1
    """+1 or −1: the sign between joint and motor angle (mounting, mirrored limbs, the vendor AXIS_DIRECTION)."""
    zero_offset: Annotated[float, Range(unit="rad")] = 0.0
    """Joint position at which the motor reads zero, rad (joint side)."""
    gear_ratio: Annotated[float, POSITIVE] = 1.0
    """Motor turns per joint turn beyond the motor's own output (a belt, a linkage), > 0. The model's ranges are the
    motor output's; the joint sees ±P/g rad, ±V/g rad/s, ±T·g N·m, kp up to g²·KP_MAX."""
    reply_id: int | None = None
    """Arbitration id of this motor's replies; None: the bus's ``host_id`` (bgkatz CAN_MASTER, CubeMars). Damiao
    motors answer on their MST_ID register."""
    reply_timeout_s: Annotated[float | None, Range(gt=0.0, unit="s")] = None
    """How long read() waits for this motor's reply, s; None: ``timing.read_timeout_s``. A read waits for the
    longest timeout among the motors it still awaits."""
    reply_layout: str = "auto"
    """``"plain"`` (6 bytes: id, p, v, t), ``"ak"`` (8 bytes: + temperature byte, error byte), ``"damiao"``
    (ERR·ID in byte 0, + T_MOS °C, T_rotor °C) or ``"auto"`` (damiao for DM models, ak for AK10-9 V1.1, else plain)."""

    def __post_init__(self) -> None:
        who = f"motor {self.joint!r} (can_id {self.can_id})"
        if isinstance(self.can_id, bool) or not isinstance(self.can_id, int) or not 0 <= self.can_id <= MAX_STANDARD_ID:
            raise ValueError(f"{who}: can_id must be a standard id 0…0x7FF")
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ValueError(f"{who}: direction must be +1 or -1, got {self.direction!r}")
        check_fields(self, lambda name, message: ValueError(f"{who}: {name}: {message}"))
        if self.reply_id is not None and not 0 <= self.reply_id <= MAX_STANDARD_ID:
            raise ValueError(f"{who}: reply_id must be a standard id 0…0x7FF")
        if self.reply_layout not in REPLY_LAYOUTS:
            raise ValueError(f"{who}: reply_layout must be one of {REPLY_LAYOUTS}, got {self.reply_layout!r}")


_BUS_KEYS = frozenset({"interface", "channel", "bitrate", "can_filters", "receive_own_messages"})
"""``can.Bus`` keywords the backend sets itself (not allowed in ``bus_options``)."""


@dataclass(frozen=True)
class CanMitConfig:
    """The ``options`` of a ``backend: can`` profile."""

    motors: tuple[MotorConfig, ...]
    """One entry per joint of the profile."""
    interface: str = "virtual"
    """python-can interface: ``"socketcan"`` for real buses (and vcan), ``"virtual"`` for the in-process test bus."""
    channel: str = "can0"
    """python-can channel: the SocketCAN device (``can0``, ``vcan0``) or any name for ``virtual``."""
    bitrate: Annotated[int, Range(ge=1, unit="bit/s")] = 1_000_000
    """bit/s, handed to python-can. SocketCAN ignores it: set it with ``ip link set can0 type can bitrate 1000000``."""
    bus_options: dict[str, Any] = field(default_factory=dict)
    """Further keyword arguments of ``can.Bus`` for the interface, e.g. ``{host: 127.0.0.1, port: 29536, tcp_tune:
    true}`` for ``interface: socketcand`` (a socketcand daemon serving the bus over TCP; the simulated motors of
    ``bench hw``'s device process are served so)."""
    host_id: int = 0
    """Arbitration id replies come back on unless a motor has its own ``reply_id`` (bgkatz CAN_MASTER = 0)."""
    enable_timeout_s: Annotated[float, Range(gt=0.0, unit="s")] = 0.1
    """How long activate()/deactivate()/set_zero() wait for each round of replies, s."""
    enable_attempts: Annotated[int, Range(ge=1)] = 3
    """Rounds of enter-motor-mode sent to motors that have not answered before activate() gives up."""
    send_timeout_s: Annotated[float, Range(gt=0.0, unit="s")] = 0.001
    """How long one frame may wait for room in the transmit queue, s (a full queue means a bus problem)."""
    position_margin: Annotated[float, Range(ge=0.0, unit="rad")] = 0.5
    """A reply whose joint position lies further than this outside the joint limits is discarded as MALFORMED, rad."""
    stale_on_repeat: bool = True
    """A reply byte-identical to the motor's previous one brings no fresh data (its joint turns STALE after
    ``stale_after_s``): how a frozen motor shows. Real current and encoder noise make exact repeats rare while a
    motor is enabled; turn off for motors that report noiseless values."""
    max_temperature_c: Annotated[float | None, Range(unit="°C")] = None
    """Joints whose motor reports more than this are OVER_TEMPERATURE, °C (None: not checked)."""
    poll_when_inactive: bool = True
    """read() while INACTIVE sends each motor a zero-gain, zero-torque command to get its state (the motors are in
    menu mode / disabled and apply nothing; one left enabled by an earlier session goes limp)."""

    def __post_init__(self) -> None:
        if not self.motors:
            raise ValueError("motors: at least one motor is needed")
        if not 0 <= self.host_id <= MAX_STANDARD_ID:
            raise ValueError("host_id must be a standard id 0…0x7FF")
        check_fields(self)
        taken = sorted(set(self.bus_options) & _BUS_KEYS)
        if taken:
            raise ValueError(f"bus_options: {taken} are the backend's (interface, channel and bitrate have own keys)")
