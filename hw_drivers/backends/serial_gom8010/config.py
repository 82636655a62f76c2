"""The options of a serial profile: ports, the motors on each port and the exchange settings (pure data)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from g1stack.contract.dataclass_io import POSITIVE, Range, check_fields
from g1stack.hw_drivers.codecs import gom8010 as go

MAX_MOTORS_PER_PORT = 15
"""Ids 0–14 (15 is the broadcast id, which no motor answers)."""


@dataclass(frozen=True)
class MotorConfig:
    """One motor on a port."""

    joint: str
    """The joint it drives (a name of the profile's joints)."""
    id: int
    """Motor id on its port, 0–14."""
    direction: int = 1
    """+1 when a positive rotor turn is a positive joint turn, −1 when the motor is mounted the other way."""
    zero_offset: Annotated[float, Range(unit="rad")] = 0.0
    """Joint angle at which the rotor reads 0, rad (joint side)."""
    gear_ratio: Annotated[float, POSITIVE] = go.GEAR_RATIO
    """Rotor turns per joint turn (6.33 for the GO-M8010-6; more with an external reduction)."""

    def __post_init__(self) -> None:
        if not self.joint:
            raise ValueError("a motor needs a joint name")
        if not 0 <= self.id < MAX_MOTORS_PER_PORT:
            raise ValueError(f"motor {self.joint!r}: id must be 0..14 (15 is broadcast), got {self.id}")
        if self.direction not in (1, -1):
            raise ValueError(f"motor {self.joint!r}: direction must be 1 or -1, got {self.direction}")
        check_fields(self, lambda name, message: ValueError(f"motor {self.joint!r}: {name}: {message}"))


@dataclass(frozen=True)
class PortConfig:
    """One RS-485 port (a USB adapter) and the motors on it, in exchange order."""

    device: str
    """Port path, e.g. /dev/ttyUSB0 (a /dev/serial/by-id/… link survives re-plugging)."""
    motors: tuple[MotorConfig, ...]
    """At most 15, ids unique on the port."""
    baudrate: int = go.BAUD_RATE
    """Bit/s; the GO-M8010-6 speaks 4 000 000."""

    def __post_init__(self) -> None:
        if not self.device:
            raise ValueError("a port needs a device path")
        if not 1 <= len(self.motors) <= MAX_MOTORS_PER_PORT:
            raise ValueError(
                f"port {self.device}: {len(self.motors)} motors; a port carries 1..{MAX_MOTORS_PER_PORT} "
                "(ids 0–14); put the others on another port"
            )
        seen: dict[int, str] = {}
        for m in self.motors:
            if m.id in seen:
                raise ValueError(f"port {self.device}: id {m.id} is used by both {seen[m.id]!r} and {m.joint!r}")
            seen[m.id] = m.joint
        if self.baudrate <= 0:
            raise ValueError(f"port {self.device}: baudrate must be > 0")


@dataclass(frozen=True)
class GoM8010Options:
    """``options`` of a serial profile."""

    ports: tuple[PortConfig, ...]
    """The RS-485 ports, each with its motors; a joint appears on exactly one port."""
    reply_timeout_s: float = 0.002
    """How long a worker waits for one motor's reply, s (the wire time of an exchange is 83 µs at 4 Mbaud; USB
    adapters add up to ~1 ms; the SDK's 20 ms would stall a 15-motor port for 300 ms when a motor is missing)."""
    max_temperature_c: float = 90.0
    """A reply hotter than this marks the joint OVER_TEMPERATURE, °C."""
    frozen_replies: int = 8
    """A motor in FOC that sends this many consecutive replies with bit-identical position, speed and torque is
    frozen (a hung firmware repeating itself): its joint_stamp goes back to when the readings
    stopped changing, so it is STALE once that is ``stale_after_s`` ago. Real encoders and current sensors are
    noisy enough that a live motor never does this. 0 turns the check off."""
    low_latency: bool = True
    """Ask the driver for ASYNC_LOW_LATENCY (FTDI adapters: 1 ms instead of 16 ms USB latency); ignored where the
    port does not support it (pseudo-terminals, some adapters) — ``port_stats()`` says whether it took."""
    reopen_interval_s: float = 0.2
    """After a port fails (adapter unplugged), how often the worker tries to reopen it, s."""
    parallel_ports: bool = True
    """The ports' workers run their cycles at the same time (a cycle takes as long as the busiest port). False: one
    port after the other, port 0 first (the sum of the ports; for comparison and for adapters that cannot share a
    USB hub's bandwidth)."""
    bus_lost_after_s: float = 0.05
    """A port none of whose motors answered for this long is lost, s: exactly its joints read DISCONNECTED and read()
    stops waiting for it (the other ports keep their cycle time); while it is lost, a cycle probes its first motor
    only, so the port's worker notices within one reply timeout when it answers again."""

    def __post_init__(self) -> None:
        if not self.ports:
            raise ValueError("at least one port is needed")
        devices = [p.device for p in self.ports]
        dup = sorted({d for d in devices if devices.count(d) > 1})
        if dup:
            raise ValueError(f"port(s) {dup} listed twice; list each port once with all its motors")
        owner: dict[str, str] = {}
        for p in self.ports:
            for m in p.motors:
                if m.joint in owner:
                    raise ValueError(f"joint {m.joint!r} is on both {owner[m.joint]} and {p.device}")
                owner[m.joint] = p.device
        if not (self.reply_timeout_s > 0.0 and self.reopen_interval_s > 0.0 and self.bus_lost_after_s > 0.0):
            raise ValueError("reply_timeout_s, reopen_interval_s and bus_lost_after_s must be > 0")
        if self.frozen_replies < 0:
            raise ValueError("frozen_replies must be >= 0 (0: off)")
