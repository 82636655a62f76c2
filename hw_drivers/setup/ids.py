"""``g1stack hw set-id`` / ``hw set-baud``: change a motor's bus ID or baud rate over its own protocol.

**Dynamixel** (Protocol 2.0, through the unmodified dynamixel_sdk). ID (address 7) and Baud_Rate (address 8) are
EEPROM items, writable only while Torque_Enable (64) is 0. Each change is:

1. ping the servo at its ID and rate (nothing answers: refused, nothing written);
2. for ``set-id``: ping the new ID (something answers: the ID is taken, refused, nothing written);
3. Torque_Enable = 0, then the Write of the EEPROM item (the status packet comes back from the old ID, at the
   old rate);
4. ping the servo at its new ID / rate to confirm it took the change.

**GO-M8010-6** (:func:`gom8010_set_id`): the id is changed in the motor's bootloader, as Unitree's motor tool does
it (unitree_actuator_sdk ``motor_tools``, ``changeid PORT OLD NEW``; the frames are in ``codecs/gom8010.py``):

1. scan ids 0–14 (the BRAKE probe of ``hw scan``): the old id must answer and the new one must not (otherwise
   refused, no bootloader frame sent);
2. enter the bootloader: one command with mode 7 to id 15 (every motor on the bus enters it), then wait 2 s;
3. ``FB 01 (new << 4 | old) BB``: the motor with the old id takes the new one and echoes the 4 bytes (no echo
   within ~20 ms: it failed);
4. leave the bootloader: ``FB 04 id BB`` then ``FB 03 id BB`` (``swmotor``) to each id 0–14, ~300 µs apart; sent
   whenever step 2 was, whatever step 3 did, so that no motor is left in its bootloader;
5. scan again: the new id answers and the old id does not.

Old id 15 would give every motor on the bus the new id; it is refused. The link rate is fixed at 4 Mbaud: no frame
changes it, so ``set-baud`` is refused (:func:`gom8010_unsupported`).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from g1stack.hw_drivers.setup.scan import (
    BAUD_CODE,
    FoundMotor,
    Progress,
    SerialPort,
    dynamixel_model_name,
    open_dynamixel,
    scan_gom8010,
)
from g1stack.hw_drivers.types import HardwareError

_Packets = Any
"""dynamixel_sdk's PacketHandler (Protocol 2.0); the SDK ships no annotations."""
_Port = Any
"""dynamixel_sdk's PortHandler."""

ADDR_ID = 7
ADDR_BAUD_RATE = 8
ADDR_TORQUE_ENABLE = 64
MAX_ID = 252


@dataclass(frozen=True)
class Change:
    """What was changed, for the report."""

    port: str
    servo: str
    """e.g. "xl330-m288"."""
    before: str
    after: str
    confirmed_by: str = "ping"

    def line(self) -> str:
        return f"{self.port}: {self.servo} {self.before} → {self.after} (confirmed by {self.confirmed_by})"


def _ping(packets: _Packets, handler: _Port, servo_id: int) -> int | None:
    """The Model_Number of the servo answering at ``servo_id``, or None if none does."""
    from dynamixel_sdk import COMM_SUCCESS

    number, comm, _error = packets.ping(handler, servo_id)
    return number if comm == COMM_SUCCESS else None


def _write1(packets: _Packets, handler: _Port, servo_id: int, address: int, value: int, what: str) -> None:
    from dynamixel_sdk import COMM_SUCCESS

    comm, error = packets.write1ByteTxRx(handler, servo_id, address, value)
    if comm != COMM_SUCCESS or error:
        reason = packets.getTxRxResult(comm) if comm != COMM_SUCCESS else packets.getRxPacketError(error)
        raise HardwareError(f"dynamixel: writing {what} to servo {servo_id} failed: {reason}")


@contextlib.contextmanager
def _dynamixel_bus(port: str, baudrate: int) -> Iterator[tuple[_Packets, _Port]]:
    """The SDK's (packet handler, port handler) on ``port`` at ``baudrate``; the port is closed on leaving."""
    handler, packets = open_dynamixel(port, baudrate)
    try:
        yield packets, handler
    finally:
        handler.closePort()


def _present(packets: _Packets, handler: _Port, port: str, servo_id: int, baudrate: int) -> int:
    number = _ping(packets, handler, servo_id)
    if number is None:
        raise HardwareError(
            f"dynamixel: no servo answers at id {servo_id} on {port} at {baudrate} baud; nothing was written "
            "(`g1stack hw scan --bus dynamixel` lists the ids and rates that answer)"
        )
    return number


def dynamixel_set_id(port: str, baudrate: int, servo_id: int, new_id: int) -> Change:
    """Give the servo at ``servo_id`` the ID ``new_id`` (refused, with nothing written, if that ID answers)."""
    if not 0 <= new_id <= MAX_ID:
        raise HardwareError(f"dynamixel: id {new_id} outside 0–{MAX_ID} (253–255 are reserved; 254 is broadcast)")
    if new_id == servo_id:
        raise HardwareError(f"dynamixel: the servo already has id {new_id}; nothing to do")
    with _dynamixel_bus(port, baudrate) as (packets, handler):
        number = _present(packets, handler, port, servo_id, baudrate)
        taken = _ping(packets, handler, new_id)
        if taken is not None:
            raise HardwareError(
                f"dynamixel: id {new_id} is already taken on {port} by a {dynamixel_model_name(taken)}; nothing was "
                "written (two servos with one id garble each other's replies: choose a free id)"
            )
        _write1(packets, handler, servo_id, ADDR_TORQUE_ENABLE, 0, "Torque_Enable = 0")
        _write1(packets, handler, servo_id, ADDR_ID, new_id, f"ID = {new_id}")
        if _ping(packets, handler, new_id) != number:
            raise HardwareError(f"dynamixel: wrote ID = {new_id} to servo {servo_id}, but nothing answers at {new_id}")
    return Change(port, dynamixel_model_name(number), f"id {servo_id}", f"id {new_id}")


def dynamixel_set_baud(port: str, baudrate: int, servo_id: int, new_baudrate: int) -> Change:
    """Set the Baud_Rate register of the servo at ``servo_id`` so it talks at ``new_baudrate`` from then on."""
    if new_baudrate not in BAUD_CODE:
        rates = ", ".join(str(r) for r in sorted(BAUD_CODE))
        raise HardwareError(f"dynamixel: {new_baudrate} baud has no Baud_Rate code; X-series rates: {rates}")
    if new_baudrate == baudrate:
        raise HardwareError(f"dynamixel: the servo already talks at {baudrate} baud; nothing to do")
    with _dynamixel_bus(port, baudrate) as (packets, handler):
        number = _present(packets, handler, port, servo_id, baudrate)
        _write1(packets, handler, servo_id, ADDR_TORQUE_ENABLE, 0, "Torque_Enable = 0")
        code = BAUD_CODE[new_baudrate]
        _write1(packets, handler, servo_id, ADDR_BAUD_RATE, code, f"Baud_Rate = {code} ({new_baudrate} baud)")
    with _dynamixel_bus(port, new_baudrate) as (packets, handler):
        if _ping(packets, handler, servo_id) != number:
            raise HardwareError(
                f"dynamixel: wrote Baud_Rate = {code} to servo {servo_id}, but it does not answer at {new_baudrate} "
                "baud; scan every rate to find it (`g1stack hw scan --bus dynamixel`)"
            )
    return Change(port, dynamixel_model_name(number), f"{baudrate} baud", f"{new_baudrate} baud")


# -- GO-M8010-6 ---------------------------------------------------------------------------------------------------

GOM8010_BOOT_WAIT_S = 2.0
"""How long the motor tool waits after the enter-bootloader command, s."""
GOM8010_ECHO_TIMEOUT_S = 0.02
"""How long the motor tool waits for the 4-byte echo of the id change, s."""
GOM8010_LEAVE_GAP_S = 0.0003
"""Gap between two leave-bootloader frames, s (the tool's are ~200–500 µs apart)."""
GOM8010_CONFIRM_S = 1.0
"""How long the confirming scan is retried while the motors restart after leaving the bootloader, s."""


def _gom8010_ids(found: Iterable[FoundMotor]) -> list[int]:
    return [f.id for f in found]


def _read_until(ser: SerialPort, want: bytes, count: int, timeout_s: float) -> bool:
    """Whether ``want`` arrives ``count`` times before the timeout."""
    buf = bytearray()
    deadline = time.monotonic() + timeout_s
    while buf.count(want) < count:
        if time.monotonic() >= deadline:
            return False
        chunk = ser.read(ser.in_waiting or 1)
        if chunk:
            buf += chunk
        else:
            time.sleep(0.0002)
    return True


def _leave_boot(ser: SerialPort) -> None:
    """``swmotor`` to every id 0–14: FB 04 id BB, FB 03 id BB."""
    from g1stack.hw_drivers.codecs import gom8010 as go

    for motor_id in range(go.BROADCAST_ID):
        for frame in go.encode_leave_boot(motor_id):
            ser.write(frame)
            ser.flush()
            time.sleep(GOM8010_LEAVE_GAP_S)


def gom8010_set_id(
    port: str,
    old_id: int,
    new_id: int,
    *,
    boot_wait_s: float = GOM8010_BOOT_WAIT_S,
    echo_timeout_s: float = GOM8010_ECHO_TIMEOUT_S,
    scan_timeout_s: float = 0.01,
    confirm_s: float = GOM8010_CONFIRM_S,
    progress: Progress = lambda _: None,
) -> Change:
    """Give the GO-M8010-6 at ``old_id`` the id ``new_id`` through its bootloader (see the module docstring)."""
    import serial

    from g1stack.hw_drivers.codecs import gom8010 as go

    for name, value in (("id", old_id), ("new id", new_id)):
        if value == go.BROADCAST_ID:
            raise HardwareError(
                f"gom8010: {name} 15 is the broadcast id: a change from 15 would give every motor on the bus the new "
                "id (Unitree's tool warns: use with caution); connect the one motor and give its id; nothing was sent"
            )
        if not 0 <= value < go.BROADCAST_ID:
            raise HardwareError(f"gom8010: {name} {value} outside 0–14 (15 is the broadcast id); nothing was sent")
    if new_id == old_id:
        raise HardwareError(f"gom8010: the motor already has id {new_id}; nothing to do")
    if not os.path.exists(port):
        raise HardwareError(f"gom8010: port {port} does not exist (see `g1stack hw find-port`)")

    progress(f"[1/5] {port}: scan ids 0–14 …")
    before = _gom8010_ids(scan_gom8010(port, timeout_s=scan_timeout_s))
    if old_id not in before:
        raise HardwareError(
            f"gom8010: no motor answers at id {old_id} on {port} (ids that answer: {before}); no bootloader frame was "
            "sent (`g1stack hw scan --bus gom8010` lists the ids that answer)"
        )
    if new_id in before:
        raise HardwareError(
            f"gom8010: id {new_id} is already taken on {port}; no bootloader frame was sent (two motors with one id "
            "garble each other's replies: choose a free id)"
        )

    try:
        ser = serial.Serial(port, baudrate=go.BAUD_RATE, timeout=0)
    except (serial.SerialException, ValueError) as exc:
        raise HardwareError(f"gom8010: cannot open {port}: {exc}") from None
    failure = left = None
    step = "2/5 (enter the bootloader)"
    try:
        progress(f"[2/5] {port}: enter the bootloader (mode 7 to id 15), wait {boot_wait_s:g} s …")
        ser.reset_input_buffer()
        enter = go.encode_enter_boot()
        ser.write(enter)
        time.sleep(boot_wait_s)
        # An adapter that hears its own transmitter hands back every frame it sends: count its copy of the echo.
        heard_self = enter in ser.read(ser.in_waiting or 0)
        step = "3/5 (change id)"
        progress(f"[3/5] {port}: change id {old_id} → {new_id} …")
        ser.reset_input_buffer()
        change = go.encode_change_id(old_id, new_id)
        ser.write(change)
        if not _read_until(ser, change, 2 if heard_self else 1, echo_timeout_s):
            failure = (
                f"step {step}: the motor at id {old_id} did not echo {change.hex(' ')} within "
                f"{echo_timeout_s * 1000:g} ms (no motor in its bootloader has that id)"
            )
    except (serial.SerialException, OSError) as exc:
        failure = f"step {step}: {exc}"
    finally:
        try:
            progress(f"[4/5] {port}: leave the bootloader (FB 04/03 id BB to ids 0–14) …")
            _leave_boot(ser)
        except (serial.SerialException, OSError) as exc:
            left = f"step 4/5 (leave the bootloader): {exc}"
        finally:
            ser.close()
    if left:
        raise HardwareError(
            f"gom8010: set-id {old_id} → {new_id} on {port} failed at {failure + '; then at ' if failure else ''}"
            f"{left}; motors may still be in their bootloader: power-cycle them, then check with `g1stack hw scan "
            "--bus gom8010`"
        )
    if failure:
        raise HardwareError(
            f"gom8010: set-id {old_id} → {new_id} on {port} failed at {failure}; the leave-bootloader frames were "
            "sent to ids 0–14 (`g1stack hw scan --bus gom8010` shows the ids now)"
        )

    progress(f"[5/5] {port}: scan ids 0–14 to confirm …")
    deadline = time.monotonic() + confirm_s
    while True:
        try:
            after = _gom8010_ids(scan_gom8010(port, timeout_s=scan_timeout_s))
        except HardwareError:
            after = []
        if (new_id in after and old_id not in after) or time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    if new_id not in after or old_id in after:
        raise HardwareError(
            f"gom8010: step 5/5 (confirm): motor {old_id} echoed the change to id {new_id}, but a scan finds ids "
            f"{after} (id {new_id} {'answers' if new_id in after else 'silent'}, id {old_id} "
            f"{'still answers' if old_id in after else 'silent'}); check with `g1stack hw scan --bus gom8010`"
        )
    return Change(port, "GO-M8010-6", f"id {old_id}", f"id {new_id}", confirmed_by="scan")


def gom8010_unsupported(what: str = "baud") -> HardwareError:
    """The refusal for ``set-baud`` on a GO-M8010-6 bus (its link rate is fixed; see the module docstring)."""
    if what != "baud":
        raise ValueError(f"gom8010: only set-baud is refused (set-{what} is gom8010_set_id)")
    detail = "its link runs at a fixed 4,000,000 baud (8N1) and no frame of its protocol changes that"
    return HardwareError(f"gom8010: set-{what} cannot be done over the bus: {detail}; nothing was sent")
