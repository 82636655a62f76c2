"""A bit-by-bit CRC written from the definition (Williams' model), the slow reference the fast codecs are held to."""

from __future__ import annotations


def crc_msb_first(data: bytes, *, width: int, poly: int, init: int) -> int:
    """A ``width``-bit CRC over bytes, MSB first: no input or output reflection, no xorout.

    CRC-32/MPEG-2 is (32, 0x04C11DB7, 0xFFFFFFFF); CRC-16/BUYPASS (Dynamixel 2.0) is (16, 0x8005, 0).
    """
    mask, top = (1 << width) - 1, 1 << (width - 1)
    crc = init
    for byte in data:
        crc ^= byte << (width - 8)
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & mask if crc & top else (crc << 1) & mask
    return crc
