"""Dynamixel Protocol 2.0 codec (the simulated servos' side): byte vectors, stuffing, CRC, stream splitting.

The independent references are a bit-by-bit CRC written from the definition, the e-Manual's example packets, and
the unmodified dynamixel_sdk itself: its packet builder (``txPacket``) and parser (``rxPacket``) run here on a
capture port object, so every packet this codec builds is checked against what the SDK sends and accepts.
"""

from __future__ import annotations

import itertools
import struct

import pytest
from dynamixel_sdk import COMM_SUCCESS
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from g1stack.hw_drivers.codecs import dynamixel as dx
from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault

from .crc_reference import crc_msb_first

H = bytes.fromhex


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/BUYPASS from its definition: poly 0x8005, init 0, MSB first, no reflection, no xorout."""
    return crc_msb_first(data, width=16, poly=0x8005, init=0)


class CapturePort:
    """Just enough of PortHandler for the SDK to build a packet (txPacket) or parse one (rxPacket)."""

    def __init__(self, incoming: bytes = b"") -> None:
        self.is_using = False
        self.sent: list[bytes] = []
        self._incoming = bytearray(incoming)

    def clearPort(self) -> None:  # the SDK's method names
        pass

    def writePort(self, packet: list[int]) -> int:
        self.sent.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> bytes:
        out = bytes(self._incoming[:length])
        del self._incoming[:length]
        return out

    def isPacketTimeout(self) -> bool:
        return not self._incoming


SDK = Protocol2PacketHandler()


def sdk_sent(build) -> bytes:
    port = CapturePort()
    build(port)
    assert len(port.sent) == 1
    return port.sent[0]


def sdk_parse(frame: bytes) -> list[int]:
    """The SDK's rxPacket over ``frame``: the unstuffed packet (its LEN field rewritten), or an assertion."""
    rx, result = SDK.rxPacket(CapturePort(frame), False)
    assert result == COMM_SUCCESS, SDK.getTxRxResult(result)
    return rx


# -- CRC ------------------------------------------------------------------------------------------------------


def test_crc_check_value() -> None:
    assert dx.crc16(b"123456789") == 0xFEE8 == crc16_bitwise(b"123456789")


@given(st.binary(max_size=300))
def test_crc_matches_the_definition_and_the_sdk_table(data: bytes) -> None:
    assert dx.crc16(data) == crc16_bitwise(data) == SDK.updateCRC(0, list(data), len(data))


# -- reference packets ----------------------------------------------------------------------------------------


def test_ping_vector() -> None:
    # FF FF FD 00 | id 01 | LEN 03 00 (INST + CRC) | 01 Ping | CRC 0x4E19 low byte first
    assert dx.encode_instruction(1, dx.Instruction.PING) == H("FFFFFD0001030001194E")
    # SDK.ping builds exactly this list before txRxPacket; txPacket adds header and CRC.
    assert sdk_sent(lambda port: SDK.txPacket(port, [0, 0, 0, 0, 1, 3, 0, dx.Instruction.PING, 0, 0])) == H(
        "FFFFFD0001030001194E"
    )


def test_ping_status_vector_of_the_emanual() -> None:
    # e-Manual Protocol 2.0, Ping: ID 1 answers model 1030 (06 04) firmware 38 (26): LEN 07 = 55 ERR + 3 + CRC.
    frame = dx.encode_status(1, 0, bytes([0x06, 0x04, 0x26]))
    assert frame == H("FFFFFD00010700550006042665 5D".replace(" ", ""))
    packet = dx.decode_packet(frame)
    assert (packet.id, packet.is_status, packet.error, packet.data) == (1, True, 0, b"\x06\x04\x26")


def test_sync_write_vector_of_the_emanual() -> None:
    # e-Manual Protocol 2.0, Sync Write: Goal_Position (116 = 0x74, 4 bytes) ← 150 on ID 1 and 170 on ID 2.
    params = dx.sync_write_params(116, 4, [(1, struct.pack("<I", 150)), (2, struct.pack("<I", 170))])
    frame = dx.encode_instruction(dx.BROADCAST_ID, dx.Instruction.SYNC_WRITE, params)
    expected = "FFFFFD00 FE 1100 83 7400 0400 01 96000000 02 AA000000 8287"
    assert frame == H(expected.replace(" ", ""))


def test_sync_write_hand_worked() -> None:
    # Goal_Position 2048 (centre, 0 rad) on ID 1 and 3072 (+π/2) on ID 2:
    #   header FF FF FD 00, id FE (broadcast), LEN = 1 INST + 4 (addr, len) + 2·(1 id + 4 data) + 2 CRC = 17 = 11 00
    #   83 | 74 00 | 04 00 | 01 00 08 00 00 | 02 00 0C 00 00 | CRC over everything before it
    body = H("FFFFFD00FE1100837400040001000800000200 0C0000".replace(" ", ""))
    crc = crc16_bitwise(body)
    params = dx.sync_write_params(116, 4, [(1, struct.pack("<i", 2048)), (2, struct.pack("<i", 3072))])
    frame = dx.encode_instruction(dx.BROADCAST_ID, dx.Instruction.SYNC_WRITE, params)
    assert frame == body + struct.pack("<H", crc)
    # … and it is what the SDK's GroupSyncWrite sends.
    from dynamixel_sdk import GroupSyncWrite

    port = CapturePort()
    group = GroupSyncWrite(port, SDK, 116, 4)
    group.addParam(1, [0x00, 0x08, 0x00, 0x00])
    group.addParam(2, [0x00, 0x0C, 0x00, 0x00])
    group.txPacket()
    assert port.sent == [frame]
    assert dx.parse_sync_write(dx.decode_packet(frame).params) == (116, 4, [(1, H("00080000")), (2, H("000C0000"))])


def test_sync_read_vector_of_the_emanual() -> None:
    # Sync Read of Present_Position (132 = 0x84, 4 bytes) from IDs 1 and 2.
    frame = dx.encode_instruction(dx.BROADCAST_ID, dx.Instruction.SYNC_READ, dx.sync_read_params(132, 4, [1, 2]))
    assert frame == H("FFFFFD00FE0900828400040001 02CEFA".replace(" ", ""))
    assert dx.parse_sync_read(dx.decode_packet(frame).params) == (132, 4, b"\x01\x02")


# -- byte stuffing --------------------------------------------------------------------------------------------


def test_stuffing_of_ff_ff_fd_in_the_parameters() -> None:
    # Write 0x00FDFFFF at address 116: data bytes FF FF FD 00 must travel as FF FF FD FD 00, and LEN counts the
    # stuffed byte: 1 INST + 2 addr + 5 data + 2 CRC = 10.
    frame = dx.encode_instruction(1, dx.Instruction.WRITE, H("7400") + H("FFFFFD00"))
    assert frame[:15] == H("FFFFFD00010A0003 7400 FFFFFDFD00".replace(" ", ""))
    assert struct.unpack("<H", frame[-2:])[0] == crc16_bitwise(frame[:-2])  # the CRC covers the stuffed bytes
    assert dx.decode_packet(frame).params == H("7400FFFFFD00")


def test_the_sdk_sends_instructions_unstuffed() -> None:
    """dynamixel_sdk 4.1.0: txPacket calls addStuffing but drops its result when a byte was added (addStuffing
    builds a new list), so the packet goes out unstuffed with the unstuffed LEN. The simulated servos decode
    that the way a servo must (LEN first, then unstuff only FF FF FD FD), so the data arrives intact. This
    backend's own traffic never contains FF FF FD (goal ticks ≤ 4095 are xx 0x 00 00; ids ≤ 252).
    If this test fails, the SDK was fixed: update docs/hw/dynamixel.md."""
    sent = sdk_sent(lambda port: SDK.writeTxOnly(port, 1, 116, 4, [0xFF, 0xFF, 0xFD, 0x00]))
    assert sent == H("FFFFFD0001090003 7400 FFFFFD00 C907".replace(" ", ""))
    assert dx.decode_packet(sent).params == H("7400FFFFFD00")


def test_the_sdk_unstuffs_some_status_data_wrongly() -> None:
    """dynamixel_sdk 4.1.0: removeStuffing compacts the packet in place but looks back at bytes it has already
    overwritten, so after one stuffed FF FF FD a literal FF FD FD loses its first FD. The codec (and a servo)
    are right; the SDK is not. If this test fails, the SDK was fixed: update docs/hw/dynamixel.md."""
    data = H("FFFFFDFFFDFD")
    frame = dx.encode_status(1, 0, data)
    assert frame[9:-2] == H("FFFFFDFD FFFDFD".replace(" ", ""))  # correctly stuffed
    assert dx.decode_packet(frame).data == data
    rx = sdk_parse(frame)
    length = rx[5] | rx[6] << 8
    assert bytes(rx[9 : 9 + length - 4]) == H("FFFFFDFFFD")  # one FD short


def test_stuffing_edge_cases() -> None:
    assert dx.stuff(H("FFFFFD")) == H("FFFFFDFD")
    assert dx.stuff(H("FFFFFFFD")) == H("FFFFFFFDFD")  # the last two FF before FD count
    assert dx.stuff(H("FFFFFDFD")) == H("FFFFFDFDFD")  # only the first FD follows FF FF
    assert dx.stuff(H("FFFDFFFD")) == H("FFFDFFFD")
    assert dx.unstuff(H("FFFFFDFDFD")) == H("FFFFFDFD")


@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55]), max_size=40).map(bytes))
def test_stuffing_round_trips_and_hides_the_header(body: bytes) -> None:
    stuffed = dx.stuff(body)
    assert dx.unstuff(stuffed) == body
    # No header can appear inside a stuffed body: every FF FF FD is followed by the stuffed FD.
    for i in range(len(stuffed) - 2):
        if stuffed[i : i + 3] == H("FFFFFD"):
            assert stuffed[i + 3 : i + 4] == b"\xfd"


@given(
    packet_id=st.integers(0, dx.MAX_ID),
    address=st.integers(0, 0xFFFF),
    data=st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x01]), min_size=1, max_size=24),
)
@settings(max_examples=200)
def test_instructions_are_byte_identical_to_the_sdk(packet_id: int, address: int, data: list[int]) -> None:
    # Only where no stuffing is needed: the SDK never stuffs (test_the_sdk_sends_instructions_unstuffed).
    assume(dx.stuff(struct.pack("<H", address) + bytes(data)) == struct.pack("<H", address) + bytes(data))
    mine = dx.encode_instruction(packet_id, dx.Instruction.WRITE, struct.pack("<H", address) + bytes(data))
    assert mine == sdk_sent(lambda port: SDK.writeTxOnly(port, packet_id, address, len(data), data))
    decoded = dx.decode_packet(mine)
    assert dx.parse_write(decoded.params) == (address, bytes(data))


@given(
    packet_id=st.integers(0, dx.MAX_ID),
    error=st.sampled_from([0, 1, 7, 0x80, 0x87]),
    data=st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55]), max_size=24).map(bytes),
)
@settings(max_examples=200)
def test_status_packets_parse_in_the_sdk(packet_id: int, error: int, data: bytes) -> None:
    # Where the SDK's in-place unstuffing is right: no FF FD FD after a stuffed sequence (the known SDK bug).
    stuffed_at = dx.stuff(bytes([0x55, error]) + data).find(H("FFFFFDFD"))
    assume(stuffed_at < 0 or H("FFFDFD") not in (bytes([0x55, error]) + data)[stuffed_at + 1 :])
    frame = dx.encode_status(packet_id, error, data)
    rx = sdk_parse(frame)
    length = rx[5] | rx[6] << 8  # the SDK rewrites LEN after unstuffing
    assert (rx[4], rx[7], rx[8]) == (packet_id, 0x55, error)
    assert bytes(rx[9 : 9 + length - 4]) == data
    assert dx.decode_packet(frame).data == data


@given(packet_id=st.integers(0, dx.MAX_ID), data=st.lists(st.sampled_from([0xFF, 0xFD, 0x00]), max_size=32).map(bytes))
def test_status_packets_round_trip_in_the_codec(packet_id: int, data: bytes) -> None:
    packet = dx.decode_packet(dx.encode_status(packet_id, dx.ALERT_BIT, data))
    assert (packet.id, packet.error, packet.data) == (packet_id, dx.ALERT_BIT, data)


def test_a_corrupted_status_is_refused_by_the_sdk_and_the_codec() -> None:
    frame = dx.encode_status(3, 0, H("0102"), corrupt_crc=True)
    assert frame[:-2] == dx.encode_status(3, 0, H("0102"))[:-2]
    _, result = SDK.rxPacket(CapturePort(frame), False)
    assert result != COMM_SUCCESS
    with pytest.raises(FrameError) as info:
        dx.decode_packet(frame)
    assert info.value.reason is FrameFault.CRC


# -- decoding errors and stream splitting ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (H("FFFFFD0001030001194F"), FrameFault.CRC),
        (H("FFFFFE0001030001194E"), FrameFault.HEADER),
        (H("FFFFFD0001040001194E"), FrameFault.LENGTH),
        (H("FFFFFD000103"), FrameFault.LENGTH),
    ],
)
def test_decode_refuses_bad_frames(frame: bytes, reason: FrameFault) -> None:
    with pytest.raises(FrameError) as info:
        dx.decode_packet(frame)
    assert info.value.reason is reason


def drain(reader: dx.PacketReader) -> list[dx.Packet | FrameError]:
    out = []
    while (item := reader.next_packet()) is not None:
        out.append(item)
    return out


@given(cuts=st.lists(st.integers(0, 60), max_size=6))
def test_reader_splits_a_chunked_stream_with_garbage(cuts: list[int]) -> None:
    ping = dx.encode_instruction(1, dx.Instruction.PING)
    write = dx.encode_instruction(2, dx.Instruction.WRITE, H("7400FFFFFD00"))
    stream = H("00FFFF13") + ping + H("FFFD") + write + ping
    reader, got = dx.PacketReader(), []
    edges = sorted({0, len(stream), *(min(c, len(stream)) for c in cuts)})
    for a, b in itertools.pairwise(edges):
        reader.feed(stream[a:b])
        got += drain(reader)
    assert [(p.id, p.instruction, p.params) for p in got] == [
        (1, dx.Instruction.PING, b""),
        (2, dx.Instruction.WRITE, H("7400FFFFFD00")),
        (1, dx.Instruction.PING, b""),
    ]
    assert reader.discarded == 6


def test_reader_reports_a_bad_crc_and_keeps_going() -> None:
    reader = dx.PacketReader()
    bad = bytearray(dx.encode_instruction(1, dx.Instruction.PING))
    bad[-1] ^= 0x01
    reader.feed(bytes(bad) + dx.encode_instruction(2, dx.Instruction.PING))
    first, second = drain(reader)
    assert isinstance(first, FrameError) and first.reason is FrameFault.CRC
    assert isinstance(second, dx.Packet) and second.id == 2


def test_reader_resynchronises_after_an_impossible_length() -> None:
    reader = dx.PacketReader()
    reader.feed(H("FFFFFD0001FFFF") + dx.encode_instruction(4, dx.Instruction.PING))
    first, second = drain(reader)
    assert isinstance(first, FrameError) and first.reason is FrameFault.LENGTH
    assert isinstance(second, dx.Packet) and second.id == 4


def test_instruction_parameter_errors() -> None:
    with pytest.raises(FrameError):
        dx.parse_sync_write(dx.sync_read_params(116, 4, [1]))  # 1 byte of items for 4-byte data
    with pytest.raises(FrameError):
        dx.parse_read(H("7400"))
    with pytest.raises(FrameError):
        dx.parse_sync_read(H("8400"))
    with pytest.raises(ValueError, match="outside"):
        dx.encode_status(dx.BROADCAST_ID, 0)
