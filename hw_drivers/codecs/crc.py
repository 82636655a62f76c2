"""The two checksums of the Unitree buses, computed in C by the standard library.

``crc32_unitree``: the CRC-32 the Unitree SDK (``crc32_core``) puts in the last word of LowCmd_/LowState_:
polynomial 0x04C11DB7, init 0xFFFFFFFF, MSB-first, no reflection, no final XOR, fed one little-endian u32 word at a
time (equivalently CRC-32/MPEG-2 over each word's big-endian bytes). Source: shared/reference/g1_interface.md.

``crc16_kermit``: the Linux-kernel ``crc_ccitt(0, …)`` the GO-M8010-6 RS-485 frames carry: reflected polynomial
0x8408 (= 0x1021 reflected), init 0, reflected in/out, no final XOR; "123456789" → 0x2189.
Source: shared/reference/protocols.md §2 (unitree_actuator_sdk ``crc_ccitt.h``).

Why not a Python table loop: a 256-entry table walked in Python costs ≈140 µs for the 1000-byte LowCmd_ (measured
here), above the 50 µs budget. Both CRCs are bit-reflected twins of CRCs the standard library computes in C
(``zlib.crc32`` is reflected CRC-32 with poly 0x04C11DB7; ``binascii.crc_hqx`` is non-reflected CRC-16 with poly
0x1021). A CRC run over bit-reversed input bytes with the mirrored polynomial yields the bit-reversed register, so

    crc32_unitree(words) = rev32(~zlib.crc32(rev8 of each byte, words byte-swapped to big-endian))
    crc16_kermit(data)   = rev16(binascii.crc_hqx(rev8 of each byte, 0))

where zlib's init 0xFFFFFFFF is its own reflection and its final XOR is undone by ``~``. This costs ≈2 µs per
LowCmd_, holds no shared scratch (thread-safe) and is cross-checked against the bit-by-bit SDK algorithm in the tests.
"""

from __future__ import annotations

import binascii
import zlib
from array import array

_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Byte → the same byte with its 8 bits in reverse order (a ``bytes.translate`` table)."""

if array("I").itemsize != 4:  # pragma: no cover - every platform CPython supports today has a 32-bit C unsigned int
    raise ImportError("crc32_unitree needs array('I') to hold 32-bit words")

CRC32_UNITREE_POLY = 0x04C11DB7
CRC32_UNITREE_INIT = 0xFFFFFFFF
CRC16_KERMIT_POLY_REFLECTED = 0x8408


def _as_bytes(data: bytes | bytearray | memoryview) -> bytes | bytearray:
    # bytes.translate exists on bytes/bytearray only; other buffers (memoryview, numpy arrays) are copied once.
    return data if isinstance(data, (bytes, bytearray)) else bytes(data)


def crc32_unitree(data: bytes | bytearray | memoryview, nbytes: int | None = None) -> int:
    """CRC-32 of the Unitree SDK over the first ``nbytes`` bytes of ``data`` (all of it by default).

    ``data`` holds little-endian u32 words; ``nbytes`` must be a multiple of 4 and at most ``len(data)``. For a whole
    LowCmd_/LowState_ buffer pass ``nbytes = size − 4`` so the trailing crc word is excluded. Returns a u32.
    """
    buf = _as_bytes(data)
    n = len(buf) if nbytes is None else nbytes
    if n % 4 or not 0 <= n <= len(buf):
        raise ValueError(f"crc32_unitree hashes whole u32 words: nbytes={n} with {len(buf)} bytes of data")
    words = array("I")
    words.frombytes(memoryview(buf.translate(_REV8))[:n])
    words.byteswap()  # each little-endian word's bytes, most significant first, as the SDK feeds its bits
    reg = zlib.crc32(words) ^ 0xFFFFFFFF  # undo zlib's final XOR: the SDK has none
    return int.from_bytes(reg.to_bytes(4, "little").translate(_REV8), "big")


def crc16_kermit(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/KERMIT (Linux ``crc_ccitt`` with init 0) of ``data``. Returns a u16; store it little-endian."""
    reg = binascii.crc_hqx(_as_bytes(data).translate(_REV8), 0)
    return int.from_bytes(reg.to_bytes(2, "little").translate(_REV8), "big")
