"""``g1stack hw set-id`` / ``hw set-baud``: change a motor's bus ID or baud rate over its own protocol.

**Dynamixel** (Protocol 2.0, through the unmodified dynamixel_sdk). ID (address 7) and Baud_Rate (address 8) are
EEPROM items, writable only while Torque_Enable (64) is 0. Each change is:

1. ping the servo at its ID and rate (nothing answers: refused, nothing written);
2. for ``set-id``: ping the new ID (something answers: the ID is taken, refused, nothing written);
3. Torque_Enable = 0, then the Write of the EEPROM item (the status packet comes back from the old ID, at the
   old rate);
4. ping the servo at its new ID / rate to confirm it took the change.

**GO-M8010-6**: its RS-485 protocol (protocols.md §2, unitree_actuator_sdk) is the 17-byte command frame (id, mode,
setpoints, gains) and the 16-byte reply; no frame of it changes the motor's ID or its 4 Mbaud link rate. Unitree
changes the ID with its own motor tool, one motor on the bus at a time. This tool does not invent a frame for it;
it refuses with that explanation (:func:`gom8010_unsupported`).
"""

from __future__ import annotations

from dataclasses import dataclass

from g1stack.hw_drivers.setup.scan import BAUD_CODE, dynamixel_model_name, open_dynamixel
from g1stack.hw_drivers.types import HardwareError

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

    def line(self) -> str:
        return f"{self.port}: {self.servo} {self.before} → {self.after} (confirmed by ping)"


def _ping(packets, handler, servo_id: int) -> int | None:
    """The Model_Number of the servo answering at ``servo_id``, or None if none does."""
    from dynamixel_sdk import COMM_SUCCESS

    number, comm, _error = packets.ping(handler, servo_id)
    return number if comm == COMM_SUCCESS else None


def _write1(packets, handler, servo_id: int, address: int, value: int, what: str) -> None:
    from dynamixel_sdk import COMM_SUCCESS

    comm, error = packets.write1ByteTxRx(handler, servo_id, address, value)
    if comm != COMM_SUCCESS or error:
        reason = packets.getTxRxResult(comm) if comm != COMM_SUCCESS else packets.getRxPacketError(error)
        raise HardwareError(f"dynamixel: writing {what} to servo {servo_id} failed: {reason}")


def _present(packets, handler, port: str, servo_id: int, baudrate: int) -> int:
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
    handler, packets = open_dynamixel(port, baudrate)
    try:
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
    finally:
        handler.closePort()
    return Change(port, dynamixel_model_name(number), f"id {servo_id}", f"id {new_id}")


def dynamixel_set_baud(port: str, baudrate: int, servo_id: int, new_baudrate: int) -> Change:
    """Set the Baud_Rate register of the servo at ``servo_id`` so it talks at ``new_baudrate`` from then on."""
    if new_baudrate not in BAUD_CODE:
        rates = ", ".join(str(r) for r in sorted(BAUD_CODE))
        raise HardwareError(f"dynamixel: {new_baudrate} baud has no Baud_Rate code; X-series rates: {rates}")
    if new_baudrate == baudrate:
        raise HardwareError(f"dynamixel: the servo already talks at {baudrate} baud; nothing to do")
    handler, packets = open_dynamixel(port, baudrate)
    try:
        number = _present(packets, handler, port, servo_id, baudrate)
        _write1(packets, handler, servo_id, ADDR_TORQUE_ENABLE, 0, "Torque_Enable = 0")
        code = BAUD_CODE[new_baudrate]
        _write1(packets, handler, servo_id, ADDR_BAUD_RATE, code, f"Baud_Rate = {code} ({new_baudrate} baud)")
    finally:
        handler.closePort()
    handler, packets = open_dynamixel(port, new_baudrate)
    try:
        if _ping(packets, handler, servo_id) != number:
            raise HardwareError(
                f"dynamixel: wrote Baud_Rate = {code} to servo {servo_id}, but it does not answer at {new_baudrate} "
                "baud; scan every rate to find it (`g1stack hw scan --bus dynamixel`)"
            )
    finally:
        handler.closePort()
    return Change(port, dynamixel_model_name(number), f"{baudrate} baud", f"{new_baudrate} baud")


def gom8010_unsupported(what: str) -> HardwareError:
    """The refusal for ``set-id`` / ``set-baud`` on a GO-M8010-6 bus (see the module docstring)."""
    if what == "baud":
        detail = "its link runs at a fixed 4,000,000 baud (8N1) and no frame of its protocol changes that"
    else:
        detail = (
            "its RS-485 protocol (17-byte command: id, mode, setpoints, gains; 16-byte reply) has no frame that "
            "changes the id. Set it with Unitree's own motor tool (unitree_actuator_sdk), one motor on the bus at a "
            "time, then check it with `g1stack hw scan --bus gom8010`"
        )
    return HardwareError(f"gom8010: set-{what} cannot be done over the bus: {detail}; nothing was sent")
