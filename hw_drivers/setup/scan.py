"""``g1stack hw scan``: which motor IDs (and models) answer on a bus.

- **Dynamixel** (Protocol 2.0, through the unmodified dynamixel_sdk): a broadcast Ping at each baud rate asked
  for (default: every rate of the Baud_Rate register, codes 0–6); every servo answers with its Model_Number and
  firmware version. The SDK's broadcast Ping waits for all 253 IDs' time slots (≈0.8 s at 4 Mbaud, ≈1.4 s at
  57600), so a scan of seven rates takes ~10 s.
- **GO-M8010-6** (RS-485, 4 Mbaud): one BRAKE command (mode 0, zero setpoints: the motor stays passive) to each ID
  0–14 in turn; a motor answers with its 16-byte reply (mode, temperature, MError). The protocol carries no model
  number: whatever answers this frame is a GO-M8010-6.
- **CAN (MIT protocol)**: one *exit motor mode* frame (``FF…FD``) to each arbitration ID asked for; the firmware
  answers every frame it receives, special frames included, with its status reply (protocols.md §3.1). Exit is
  chosen over *enter* so that a scan never enables a motor; on a motor already out of motor mode it changes
  nothing. The MIT protocol has no model number either: the reply's length and id byte say which family it is.

Every scan writes a progress line (to ``progress``) as it goes; a bus where nothing answers is a HardwareError.
A scan sends frames: run it on a bus no controller is driving (a GO-M8010 or CAN motor under control would be
braked or taken out of motor mode).
"""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

from g1stack.hw_drivers.types import HardwareError

Progress = Callable[[str], None]

DYNAMIXEL_RATES = (57600, 1_000_000, 115200, 2_000_000, 3_000_000, 4_000_000, 9600)
"""The rates of the X-series Baud_Rate register (codes 0–6), most likely first (factory default 57600)."""
BAUD_CODE = {9600: 0, 57600: 1, 115200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5, 4_000_000: 6}
"""Baud_Rate (address 8) code of each rate (e-Manual X-series; protocols.md §4)."""


class SerialPort(Protocol):
    """What the setup tools use of a pyserial ``Serial`` (pyserial ships no annotations)."""

    @property
    def in_waiting(self) -> int:
        """Bytes ready to read now."""
        ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def flush(self) -> None: ...


def _quiet(_: str) -> None:
    pass


@dataclass(frozen=True)
class FoundMotor:
    """One motor that answered."""

    id: int
    model: str
    """Model name (Dynamixel: from Model_Number), or the protocol family where the protocol carries none."""
    baudrate: int | None = None
    """The rate it answered at (serial buses), baud."""
    detail: str = ""
    """Firmware, mode, temperature, reply layout …"""

    def line(self) -> str:
        rate = f"  {self.baudrate} baud" if self.baudrate else ""
        return f"id {self.id:>3}  {self.model:<24}{rate}  {self.detail}".rstrip()


# -- Dynamixel ----------------------------------------------------------------------------------------------------


def open_dynamixel(port: str, baudrate: int) -> tuple[Any, Any]:
    """(PortHandler, PacketHandler) on ``port`` at ``baudrate``; HardwareError if it cannot be opened.

    dynamixel_sdk's classes, which carry no annotations (so Any here)."""
    from dynamixel_sdk import PacketHandler, PortHandler

    from g1stack.hw_drivers.backends.dynamixel import SDK_BAUD_RATES

    if baudrate not in SDK_BAUD_RATES:
        raise HardwareError(f"dynamixel: {baudrate} baud is not a rate the SDK can set; it can set {SDK_BAUD_RATES}")
    if not os.path.exists(port):
        raise HardwareError(f"dynamixel: port {port} does not exist (see `g1stack hw find-port`)")
    handler = PortHandler(port)
    try:
        opened = handler.setBaudRate(baudrate)
    except Exception as exc:
        raise HardwareError(f"dynamixel: cannot open {port}: {exc}") from None
    if not opened:
        raise HardwareError(f"dynamixel: cannot open {port} at {baudrate} baud")
    return handler, PacketHandler(2.0)


def dynamixel_model_name(number: int) -> str:
    from g1stack.hw_drivers.backends.dynamixel import MODEL_BY_NUMBER

    model = MODEL_BY_NUMBER.get(number)
    return model.name if model else f"model number {number}"


def scan_dynamixel(
    port: str, rates: Iterable[int] = DYNAMIXEL_RATES, *, progress: Progress = _quiet
) -> list[FoundMotor]:
    """Broadcast-ping at each rate; every servo that answers, in (rate, id) order."""
    from dynamixel_sdk import COMM_SUCCESS

    rates = tuple(rates)
    found: list[FoundMotor] = []
    for k, rate in enumerate(rates, 1):
        progress(f"[{k}/{len(rates)}] {port}: broadcast ping at {rate} baud …")
        handler, packets = open_dynamixel(port, rate)
        try:
            answers, comm = packets.broadcastPing(handler)
        finally:
            handler.closePort()
        if comm != COMM_SUCCESS and not answers:
            answers = {}
        for sid in sorted(answers):
            number, firmware = answers[sid]
            found.append(FoundMotor(sid, dynamixel_model_name(number), rate, f"firmware {firmware}"))
        progress(f"[{k}/{len(rates)}] {port}: {len(answers)} servo(s) at {rate} baud")
    if not found:
        raise HardwareError(
            f"dynamixel: no servo answered a broadcast ping on {port} at {', '.join(map(str, rates))} baud. Check the "
            "servos' power (they need their own supply, not the USB adapter's), the cable, and that they speak "
            "Protocol 2.0"
        )
    return found


# -- GO-M8010-6 ---------------------------------------------------------------------------------------------------


def _read_reply(ser: SerialPort, fd: int | None, deadline: float) -> bytes | None:
    """The first 16-byte reply frame (FD EE …) before ``deadline``, skipping an echo of our own command."""
    from g1stack.hw_drivers.codecs import gom8010 as go

    buf = bytearray()
    while True:
        start = buf.find(go.REPLY_HEAD)
        if start >= 0 and len(buf) - start >= go.REPLY_SIZE:
            return bytes(buf[start : start + go.REPLY_SIZE])
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        if fd is not None:
            select.select([fd], [], [], left)
        chunk = ser.read(ser.in_waiting or 1)
        buf += chunk
        if not chunk and fd is None:
            time.sleep(0.0002)


def scan_gom8010(
    port: str,
    ids: Iterable[int] = range(15),
    *,
    baudrate: int = 4_000_000,
    timeout_s: float = 0.01,
    progress: Progress = _quiet,
) -> list[FoundMotor]:
    """Send a BRAKE command to each id; every motor that answers with a valid reply."""
    import serial

    from g1stack.hw_drivers.codecs import gom8010 as go
    from g1stack.hw_drivers.codecs.frames import FrameError

    ids = tuple(ids)
    bad = [i for i in ids if not 0 <= i < go.BROADCAST_ID]
    if bad:
        raise HardwareError(f"gom8010: ids {bad} outside 0–14 (15 is the broadcast id, which no motor answers)")
    if not os.path.exists(port):
        raise HardwareError(f"gom8010: port {port} does not exist (see `g1stack hw find-port`)")
    try:
        ser = serial.Serial(port, baudrate=baudrate, timeout=0)
    except (serial.SerialException, ValueError) as exc:
        raise HardwareError(f"gom8010: cannot open {port}: {exc}") from None
    found, corrupt = [], 0
    try:
        fd = ser.fileno() if hasattr(ser, "fileno") else None
        for k, motor_id in enumerate(ids, 1):
            progress(f"[{k}/{len(ids)}] {port}: id {motor_id} …")
            ser.reset_input_buffer()
            brake = go.encode_command(motor_id, go.GoMode.BRAKE, q=0.0, dq=0.0, tau=0.0, kp=0.0, kd=0.0)
            ser.write(brake.frame)
            frame = _read_reply(ser, fd, time.monotonic() + timeout_s)
            if frame is None:
                continue
            try:
                reply = go.decode_reply(frame)
            except FrameError:
                corrupt += 1
                continue
            detail = f"mode {go.GoMode(reply.mode).name if reply.mode < 3 else reply.mode}, {reply.temperature} °C"
            detail += f", {reply.error_name}" if reply.error else ""
            if reply.motor_id != motor_id:
                detail += f" (answered as id {reply.motor_id})"
            found.append(FoundMotor(motor_id, "GO-M8010-6", baudrate, detail))
        progress(f"{port}: {len(found)} motor(s) answered of ids {ids[0]}–{ids[-1]}")
    finally:
        ser.close()
    if not found:
        hint = f" ({corrupt} reply(s) had a bad CRC: check termination and wiring)" if corrupt else ""
        raise HardwareError(
            f"gom8010: no motor answered on {port} (ids {ids[0]}–{ids[-1]}, {baudrate} baud){hint}. Check the motors' "
            "power, the RS-485 A/B wiring and that the adapter is the one on this bus"
        )
    return found


# -- CAN (MIT) ----------------------------------------------------------------------------------------------------


def scan_can(
    channel: str,
    ids: Iterable[int] = range(1, 33),
    *,
    interface: str = "socketcan",
    bitrate: int | None = None,
    timeout_s: float = 0.01,
    progress: Progress = _quiet,
) -> list[FoundMotor]:
    """Send *exit motor mode* to each arbitration id; every id whose motor answers (reply id byte = its id)."""
    import can

    from g1stack.hw_drivers.codecs import mit_can as mit

    ids = tuple(ids)
    bad = [i for i in ids if not 0 <= i <= 0x7FF]
    if bad:
        raise HardwareError(f"can: ids {bad} are not standard 11-bit ids (0–0x7FF)")
    kwargs: dict[str, Any] = {"bitrate": bitrate} if bitrate else {}  # can.Bus's **config
    try:
        bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False, **kwargs)
    except Exception as exc:
        raise HardwareError(f"can: cannot open {interface} channel {channel!r}: {exc}") from None
    found = []
    try:
        for k, can_id in enumerate(ids, 1):
            progress(f"[{k}/{len(ids)}] {channel}: id {can_id} …")
            while bus.recv(timeout=0.0) is not None:  # drop what came before this probe
                pass
            bus.send(
                can.Message(arbitration_id=can_id, data=mit.MitSpecial.EXIT_MOTOR_MODE.value, is_extended_id=False)
            )
            deadline = time.monotonic() + timeout_s
            while (left := deadline - time.monotonic()) > 0:
                msg = bus.recv(timeout=left)
                if msg is None:
                    break
                data = bytes(msg.data)
                if msg.is_error_frame or not mit.REPLY_MIN_SIZE <= len(data) <= mit.REPLY_MAX_SIZE:
                    continue
                if data[0] == can_id & 0xFF:
                    family = "MIT, 6-byte reply" if len(data) == 6 else f"MIT, {len(data)}-byte reply (AK / Damiao)"
                elif data[0] & 0x0F == can_id & 0x0F and len(data) == 8:
                    family = "Damiao (ERR|ID byte)"
                else:
                    continue
                found.append(FoundMotor(can_id, family, None, f"replies on id 0x{msg.arbitration_id:03X}"))
                break
        progress(f"{channel}: {len(found)} motor(s) answered of ids {ids[0]}–{ids[-1]}")
    finally:
        bus.shutdown()
    if not found:
        raise HardwareError(
            f"can: no motor answered on {interface} channel {channel!r} (ids {ids[0]}–{ids[-1]}). Check the motors' "
            "power, the bitrate (`ip -details link show`), the 120 Ω termination and CAN-H/CAN-L wiring"
        )
    return found


def parse_ids(text: str) -> tuple[int, ...]:
    """``"1-7,11,0x20"`` → (1, …, 7, 11, 32); HardwareError on anything else."""
    ids: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x, 0) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                ids.extend(range(lo, hi + 1))
            elif part:
                ids.append(int(part, 0))
    except ValueError:
        raise HardwareError(f"--ids {text!r}: expected ids and ranges like 1-7,11,0x20") from None
    if not ids:
        raise HardwareError("--ids: no ids given")
    return tuple(dict.fromkeys(ids))
