"""Dynamixel Protocol 2.0 packets, for the DEVICE side of the bus (the simulated servos).

The host side of a Dynamixel bus is always the unmodified ROBOTIS ``dynamixel_sdk`` (the backend never uses this
module's encoders); this module is what the simulated servo bus needs to understand the SDK's instruction packets
and to answer with byte-exact status packets. Sources: shared/reference/protocols.md §4, the e-Manual
(emanual.robotis.com/docs/en/dxl/protocol2/ and /docs/en/dxl/crc/) and the SDK's ``protocol2_packet_handler.py``.

Packet layout (multi-byte fields little-endian)::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | params… | CRC_L CRC_H
    header        0–252, FE=bcast   LEN = len(INST + stuffed params + CRC)

A status packet is the same with INST = 0x55 and the first parameter the error byte (bits 0–6 an error number,
bit 7 the hardware *alert*). Byte stuffing: inside INST + params, every ``FF FF FD`` is sent as ``FF FF FD FD``
so that the header cannot appear in a body; LEN counts the stuffed bytes and the CRC covers the stuffed packet
(the SDK stuffs first, then computes the CRC; on receive it checks the CRC, then unstuffs).

CRC: CRC-16/BUYPASS — polynomial 0x8005, init 0, MSB first, no reflection, no final XOR, over header through the
last parameter, stored low byte first. "123456789" → 0xFEE8; a Ping to ID 1 is ``FF FF FD 00 01 03 00 01 19 4E``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault

PROTOCOL = "Dynamixel 2.0"
HEADER = b"\xff\xff\xfd\x00"
"""FF FF FD and the reserved byte 00."""
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
"""Largest servo ID (252)."""
MAX_PACKET = 1024
"""The SDK's TXPACKET_MAX_LEN / RXPACKET_MAX_LEN: no packet is longer, header and CRC included."""
MIN_LENGTH = 3
"""LEN of a packet without parameters (INST + CRC)."""

CRC16_POLY = 0x8005


class Instruction(IntEnum):
    """Instruction codes (SDK ``robotis_def.py``)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    BACKUP = 0x20
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class StatusError(IntEnum):
    """Error numbers in bits 0–6 of a status packet's error byte."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


ALERT_BIT = 0x80
"""Bit 7 of the status error byte: the servo has a hardware error (see Hardware_Error_Status, address 70)."""


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC16_POLY) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/BUYPASS of ``data`` (a table walk: a status packet of 27 bytes costs ≈3 µs). Returns a u16."""
    crc, table = 0, _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def stuff(body: bytes | bytearray) -> bytes:
    """Byte-stuff INST + params: each ``FF FF FD`` becomes ``FF FF FD FD``.

    Occurrences of ``FF FF FD`` cannot overlap (that would need FD == FF), so one non-overlapping replace is the
    SDK's byte-by-byte ``addStuffing``. (The SDK also looks back into LEN_L LEN_H for the first body byte; both
    being FF would need LEN ≥ 65535, beyond the 1024-byte packet limit.)
    """
    return bytes(body).replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def unstuff(body: bytes | bytearray) -> bytes:
    """Undo :func:`stuff` (the SDK's ``removeStuffing``): each ``FF FF FD FD`` becomes ``FF FF FD``."""
    return bytes(body).replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def _frame(packet_id: int, body: bytes, *, corrupt_crc: bool = False) -> bytes:
    if not 0 <= packet_id <= BROADCAST_ID:
        raise ValueError(f"{PROTOCOL}: packet id {packet_id} outside 0..{BROADCAST_ID}")
    stuffed = stuff(body)
    length = len(stuffed) + 2
    if length + 7 > MAX_PACKET:
        raise ValueError(f"{PROTOCOL}: packet of {length + 7} bytes exceeds {MAX_PACKET}")
    head = HEADER + struct.pack("<BH", packet_id, length) + stuffed
    crc = crc16(head)
    if corrupt_crc:
        crc ^= 0xFFFF  # every bit wrong: no single- or multi-bit coincidence can make it pass
    return head + struct.pack("<H", crc)


def encode_instruction(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet (what the SDK sends; used here for tests and for symmetry)."""
    return _frame(packet_id, bytes([instruction]) + bytes(params))


def encode_status(packet_id: int, error: int, params: bytes = b"", *, corrupt_crc: bool = False) -> bytes:
    """A status packet from servo ``packet_id``: error byte ``error`` (StatusError | ALERT_BIT), then ``params``.

    ``corrupt_crc`` inverts the CRC (fault injection: the SDK must report COMM_RX_CORRUPT).
    """
    if not 0 <= packet_id <= MAX_ID:
        raise ValueError(f"{PROTOCOL}: status from id {packet_id} outside 0..{MAX_ID}")
    return _frame(packet_id, bytes([Instruction.STATUS, error & 0xFF]) + bytes(params), corrupt_crc=corrupt_crc)


@dataclass(frozen=True)
class Packet:
    """A decoded packet: ``params`` unstuffed. For a status packet ``error`` and ``data`` split the parameters."""

    id: int
    instruction: int
    params: bytes

    @property
    def is_status(self) -> bool:
        return self.instruction == Instruction.STATUS

    @property
    def error(self) -> int:
        """The status error byte (0 for an instruction packet)."""
        return self.params[0] if self.is_status and self.params else 0

    @property
    def data(self) -> bytes:
        """A status packet's data (its parameters after the error byte)."""
        return self.params[1:] if self.is_status else self.params


def decode_packet(frame: bytes | bytearray) -> Packet:
    """Decode exactly one complete packet; FrameError (HEADER, LENGTH or CRC) if it is not one."""
    if len(frame) < 10:
        raise FrameError(PROTOCOL, FrameFault.LENGTH, f"{len(frame)} bytes, a packet has at least 10")
    if frame[:4] != HEADER:
        raise FrameError(PROTOCOL, FrameFault.HEADER, f"starts {bytes(frame[:4]).hex(' ')}, expected ff ff fd 00")
    length = frame[5] | frame[6] << 8
    if length < MIN_LENGTH or length + 7 != len(frame):
        raise FrameError(PROTOCOL, FrameFault.LENGTH, f"LEN {length} does not match a frame of {len(frame)} bytes")
    crc = frame[-2] | frame[-1] << 8
    computed = crc16(memoryview(frame)[:-2])
    if crc != computed:
        raise FrameError(PROTOCOL, FrameFault.CRC, f"CRC {crc:#06x}, computed {computed:#06x} (id {frame[4]})")
    body = unstuff(frame[7:-2])
    return Packet(id=frame[4], instruction=body[0], params=body[1:])


class PacketReader:
    """Splits a byte stream (a serial port) into packets, resynchronising on garbage.

    ``feed`` bytes as they arrive; ``next_packet`` returns a Packet, a FrameError for a frame that was complete
    but bad (its bytes are consumed), or None while more bytes are needed.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.discarded = 0
        """Bytes skipped while looking for a header (line noise, a partial packet, a stray reply)."""

    def feed(self, data: bytes) -> None:
        self._buf += data

    def next_packet(self) -> Packet | FrameError | None:
        buf = self._buf
        start = buf.find(HEADER)
        if start < 0:
            keep = 3 if buf.endswith(b"\xff\xff\xfd") else 2 if buf.endswith(b"\xff\xff") else int(buf[-1:] == b"\xff")
            self.discarded += len(buf) - keep
            del buf[: len(buf) - keep]
            return None
        if start:
            self.discarded += start
            del buf[:start]
        if len(buf) < 7:
            return None
        length = buf[5] | buf[6] << 8
        if length < MIN_LENGTH or length + 7 > MAX_PACKET:
            del buf[:1]  # not a real header after all: skip it and look again
            self.discarded += 1
            return FrameError(PROTOCOL, FrameFault.LENGTH, f"LEN {length} outside {MIN_LENGTH}..{MAX_PACKET - 7}")
        total = length + 7
        if len(buf) < total:
            return None
        frame = bytes(buf[:total])
        del buf[:total]
        try:
            return decode_packet(frame)
        except FrameError as exc:
            return exc


# -- instruction parameters -----------------------------------------------------------------------------------


def _length_error(what: str, params: bytes) -> FrameError:
    return FrameError(PROTOCOL, FrameFault.LENGTH, f"{what} with {len(params)} parameter bytes")


def parse_read(params: bytes) -> tuple[int, int]:
    """Read: (address, length)."""
    if len(params) != 4:
        raise _length_error("Read", params)
    return struct.unpack("<HH", params)


def parse_write(params: bytes) -> tuple[int, bytes]:
    """Write: (address, data)."""
    if len(params) < 3:
        raise _length_error("Write", params)
    return params[0] | params[1] << 8, params[2:]


def parse_sync_read(params: bytes) -> tuple[int, int, bytes]:
    """Sync Read: (address, length, ids) — each listed servo answers with its own status packet, in list order."""
    if len(params) < 5:
        raise _length_error("Sync Read", params)
    address, length = struct.unpack_from("<HH", params)
    return address, length, params[4:]


def parse_sync_write(params: bytes) -> tuple[int, int, list[tuple[int, bytes]]]:
    """Sync Write: (address, length, [(id, data), …]) — no servo answers."""
    if len(params) < 4:
        raise _length_error("Sync Write", params)
    address, length = struct.unpack_from("<HH", params)
    rest = params[4:]
    if length == 0 or len(rest) % (length + 1):
        raise FrameError(PROTOCOL, FrameFault.LENGTH, f"Sync Write of {length} bytes with {len(rest)} bytes of data")
    step = length + 1
    return address, length, [(rest[i], rest[i + 1 : i + step]) for i in range(0, len(rest), step)]


def sync_read_params(address: int, length: int, ids: bytes | list[int]) -> bytes:
    """Sync Read parameters (for tests)."""
    return struct.pack("<HH", address, length) + bytes(ids)


def sync_write_params(address: int, length: int, items: list[tuple[int, bytes]]) -> bytes:
    """Sync Write parameters (for tests): each item's data must be ``length`` bytes."""
    if any(len(data) != length for _, data in items):
        raise ValueError(f"{PROTOCOL}: every Sync Write item needs {length} data bytes")
    return struct.pack("<HH", address, length) + b"".join(bytes([i]) + bytes(d) for i, d in items)
