"""Which reply belongs to which motor: each motor's reply layout, the id it puts in byte 0, and the table of
(reply arbitration id, byte 0) keys the backend looks replies up in (a clash between two motors is an error)."""

from __future__ import annotations

from g1stack.hw_drivers.backends.can_mit.config import MotorConfig
from g1stack.hw_drivers.codecs import mit_can as mit
from g1stack.hw_drivers.types import HardwareError


def resolve_layout(motor: MotorConfig, ranges: mit.MotorRanges) -> str:
    """The reply layout of ``motor`` ("plain", "ak" or "damiao"), ``"auto"`` resolved from its model."""
    if motor.reply_layout != "auto":
        return motor.reply_layout
    if ranges.err_in_id_byte:
        return "damiao"
    return "ak" if ranges.name == "ak10-9-v1.1" else "plain"


def reply_id_byte(motor: MotorConfig, ranges: mit.MotorRanges) -> int:
    """The id the motor puts in reply byte 0 (Damiao: its low nibble, under ERR in the high one)."""
    return motor.can_id & (0x0F if ranges.err_in_id_byte else 0xFF)


def reply_keys(motors: tuple[MotorConfig, ...], host_id: int) -> dict[int, int]:
    """(reply arbitration id << 8 | byte 0) → motor index, for every byte 0 a motor's reply can carry.

    Raises HardwareError when two motors' replies could not be told apart, naming both entries.
    """
    keys: dict[int, int] = {}
    for i, motor in enumerate(motors):
        ranges = mit.motor_ranges(motor.model)
        arb = host_id if motor.reply_id is None else motor.reply_id
        ident = reply_id_byte(motor, ranges)
        heads = [err << 4 | ident for err in range(16)] if ranges.err_in_id_byte else [ident]
        for head in heads:
            key = arb << 8 | head
            if key in keys:
                other = motors[keys[key]]
                raise HardwareError(
                    f"motors[{keys[key]}] ({other.joint}, can_id {other.can_id}) and motors[{i}] ({motor.joint}, "
                    f"can_id {motor.can_id}) both reply on id 0x{arb:X} with byte 0 = 0x{head:02X}: give one its own "
                    "reply_id (Damiao MST_ID) or ids that differ in the bits the reply carries"
                )
            keys[key] = i
    return keys
