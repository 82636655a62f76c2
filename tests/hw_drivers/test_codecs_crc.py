"""CRC-32 (Unitree LowCmd_/LowState_) and CRC-16/KERMIT (GO-M8010-6): fast versions against bit-by-bit references."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from g1stack.hw_drivers.codecs.crc import (
    CRC16_KERMIT_POLY_REFLECTED,
    CRC32_UNITREE_INIT,
    CRC32_UNITREE_POLY,
    crc16_kermit,
    crc32_unitree,
)

from .crc_reference import crc_msb_first

# -- slow references, written from the algorithm descriptions ----------------------------------------------------


def sdk_crc32_core(words: tuple[int, ...]) -> int:
    """The Unitree SDK's ``crc32_core`` transcribed bit for bit: one u32 word at a time, MSB first."""
    crc = CRC32_UNITREE_INIT
    for data in words:
        xbit = 1 << 31
        for _ in range(32):
            crc = ((crc << 1) & 0xFFFFFFFF) ^ CRC32_UNITREE_POLY if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
            if data & xbit:
                crc ^= CRC32_UNITREE_POLY
            xbit >>= 1
    return crc


def crc32_mpeg2_bitwise(data: bytes) -> int:
    """CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, no xorout) over bytes, bit by bit."""
    return crc_msb_first(data, width=32, poly=0x04C11DB7, init=0xFFFFFFFF)


def crc16_kermit_bitwise(data: bytes) -> int:
    """CRC-16/KERMIT: reflected poly 0x8408, init 0, LSB first, no xorout."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ CRC16_KERMIT_POLY_REFLECTED if crc & 1 else crc >> 1
    return crc


def words_of(data: bytes) -> tuple[int, ...]:
    return struct.unpack(f"<{len(data) // 4}I", data)


# -- CRC-32 -------------------------------------------------------------------------------------------------------


def test_mpeg2_reference_has_the_standard_check_value() -> None:
    # Validates the byte-wise reference used below (catalogue check value of CRC-32/MPEG-2).
    assert crc32_mpeg2_bitwise(b"123456789") == 0x0376E6E7


@pytest.mark.parametrize(
    ("nbytes", "expected"),
    [(1000, 0xFE172F9F), (2088, 0xD64BB04A)],  # g1_interface.md: all-zero LowCmd_ (250 words), LowState_ (522)
    ids=["LowCmd_", "LowState_"],
)
def test_all_zero_message_vectors(nbytes: int, expected: int) -> None:
    assert crc32_unitree(bytes(nbytes)) == expected
    assert crc32_unitree(bytes(nbytes + 4), nbytes) == expected  # the trailing crc word is excluded
    assert sdk_crc32_core((0,) * (nbytes // 4)) == expected


def test_hand_worked_single_words() -> None:
    # Per word the SDK loop is "register ^= word, then 32 MSB-first shift steps (XOR poly when a 1 falls out)".
    # Word 0xFFFFFFFF cancels the init value: register 0, and 32 steps of 0 stay 0.
    assert crc32_unitree(struct.pack("<I", 0xFFFFFFFF)) == 0
    # Word 0xFFFFFFFE leaves register 0x00000001: 31 steps walk the 1 up to bit 31 (nothing falls out), the 32nd
    # shifts it out, leaving 0 ^ poly = 0x04C11DB7.
    assert crc32_unitree(struct.pack("<I", 0xFFFFFFFE)) == 0x04C11DB7
    # Little-endian words: the same word given as the bytes FE FF FF FF, not FF FF FF FE.
    assert crc32_unitree(b"\xfe\xff\xff\xff") == 0x04C11DB7


@given(st.binary(max_size=256).map(lambda b: b[: len(b) - len(b) % 4]))
def test_crc32_matches_the_sdk_bitwise_loop(data: bytes) -> None:
    assert crc32_unitree(data) == sdk_crc32_core(words_of(data))


@given(st.binary(max_size=256).map(lambda b: b[: len(b) - len(b) % 4]))
def test_crc32_is_mpeg2_over_big_endian_words(data: bytes) -> None:
    big_endian = struct.pack(f">{len(data) // 4}I", *words_of(data))
    assert crc32_unitree(data) == crc32_mpeg2_bitwise(big_endian)


@given(st.binary(min_size=8, max_size=64), st.integers(0, 16))
def test_crc32_nbytes_hashes_a_prefix(data: bytes, words: int) -> None:
    n = min(4 * words, len(data) - len(data) % 4)
    assert crc32_unitree(data, n) == sdk_crc32_core(words_of(data[:n]))


def test_crc32_accepts_any_buffer() -> None:
    data = bytes(range(200))
    expected = crc32_unitree(data)
    assert crc32_unitree(bytearray(data)) == expected
    assert crc32_unitree(memoryview(data)) == expected
    assert crc32_unitree(np.frombuffer(data, np.uint8)) == expected


@pytest.mark.parametrize(("size", "nbytes"), [(7, None), (8, 6), (8, 12), (8, -4)])
def test_crc32_refuses_partial_words(size: int, nbytes: int | None) -> None:
    with pytest.raises(ValueError, match="whole u32 words"):
        crc32_unitree(bytes(size), nbytes)


# -- CRC-16/KERMIT ------------------------------------------------------------------------------------------------


def test_kermit_check_value() -> None:
    assert crc16_kermit(b"123456789") == 0x2189
    assert crc16_kermit_bitwise(b"123456789") == 0x2189
    assert crc16_kermit(b"") == 0


def test_kermit_of_the_reference_go_command() -> None:
    # protocols.md §2: the command ends in EF 4C, i.e. CRC 0x4CEF little-endian over bytes 0–14.
    body = bytes.fromhex("FE EE 13 80 00 51 00 5F 14 00 00 80 00 19 00")
    assert crc16_kermit(body) == 0x4CEF


@given(st.binary(max_size=64))
def test_kermit_matches_the_bitwise_reference(data: bytes) -> None:
    assert crc16_kermit(data) == crc16_kermit_bitwise(data)
