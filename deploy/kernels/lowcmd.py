"""The compiled LowCmd_ encode: the Unitree CRC-32 (slicing-by-8) and the whole 1004-byte frame in one call, byte for
byte what ``hw_drivers.codecs.unitree_hg.LowCmdCodec`` writes with numpy (tests/deploy/test_kernels.py).

The codec stays numpy + stdlib; :func:`install_codec_kernel` gives it this kernel. Nothing installs it at import:
the daemon calls it at start-up (``deploy.daemon.Daemon``), before its writer encodes the first frame.
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.deploy.kernels.jit import AVAILABLE, kernel
from g1stack.hw_drivers.codecs.unitree_hg import install_encode_kernel


def crc32_table() -> np.ndarray:
    """Slicing-by-8 tables of the Unitree CRC-32 (poly 0x04C11DB7, MSB first). Shape: (8, 256), int64 (< 2³²).

    T[0][b]: the register after shifting byte b (in the top byte) through 8 bits; T[k][b]: the same followed by k
    zero bytes. Two u32 words advance the register at once: with x = crc ^ w₀ and y = w₁ (bytes x₃ … x₀, most
    significant first), crc' = T[7][x₃] ^ T[6][x₂] ^ T[5][x₁] ^ T[4][x₀] ^ T[3][y₃] ^ T[2][y₂] ^ T[1][y₁] ^ T[0][y₀]
    (each byte has as many bytes still to pass through as its table's index).
    """
    table = np.zeros((8, 256), dtype=np.int64)
    for b in range(256):
        reg = b << 24
        for _ in range(8):
            reg = ((reg << 1) ^ 0x04C11DB7) if reg & 0x80000000 else (reg << 1)
            reg &= 0xFFFFFFFF
        table[0, b] = reg
    for k in range(1, 8):
        for b in range(256):
            prev = int(table[k - 1, b])
            table[k, b] = ((prev << 8) & 0xFFFFFFFF) ^ int(table[0, prev >> 24])
    return table


CRC32_TABLE = crc32_table()
"""crc32_table(), built once at import."""


@kernel
def crc32_words(words: np.ndarray, count: int, table: np.ndarray) -> int:
    """crc32_unitree of the first ``count`` little-endian u32 words (init 0xFFFFFFFF, MSB first, no final XOR)."""
    crc = np.int64(0xFFFFFFFF)
    k = 0
    while k + 1 < count:  # two words per step (slicing-by-8)
        x = crc ^ np.int64(words[k])
        y = np.int64(words[k + 1])
        crc = (
            table[7, x >> 24]
            ^ table[6, (x >> 16) & 0xFF]
            ^ table[5, (x >> 8) & 0xFF]
            ^ table[4, x & 0xFF]
            ^ table[3, y >> 24]
            ^ table[2, (y >> 16) & 0xFF]
            ^ table[1, (y >> 8) & 0xFF]
            ^ table[0, y & 0xFF]
        )
        k += 2
    if k < count:
        x = crc ^ np.int64(words[k])
        crc = table[3, x >> 24] ^ table[2, (x >> 16) & 0xFF] ^ table[1, (x >> 8) & 0xFF] ^ table[0, x & 0xFF]
    return int(crc)


@kernel
def lowcmd_encode(
    q: np.ndarray,
    dq: np.ndarray,
    tau: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    slots: np.ndarray,
    mode: int,
    head: int,
    words: np.ndarray,
    floats: np.ndarray,
    table: np.ndarray,
) -> bool:
    """Write a LowCmd_ into its 1004-byte buffer and its CRC; False (CRC not written) if any float is not finite.

    q … kd (n,) float64, stored as float32; slots (n,): motor slot of each entry. words (251,) u32 and floats
    (251,) f32: two views of the buffer. Motor s: mode is the low byte of word 1 + 7s (its padding bytes are kept),
    q, dq, tau, kp, kd are words 2 + 7s … 6 + 7s. head: mode_pr | mode_machine << 8 (low half of word 0).
    Finiteness covers all 35 slots, as the reference's check does.
    """
    words[0] = (words[0] & 0xFFFF0000) | head
    for i in range(slots.shape[0]):
        base = 1 + 7 * slots[i]
        words[base] = (words[base] & 0xFFFFFF00) | mode
        floats[base + 1] = np.float32(q[i])
        floats[base + 2] = np.float32(dq[i])
        floats[base + 3] = np.float32(tau[i])
        floats[base + 4] = np.float32(kp[i])
        floats[base + 5] = np.float32(kd[i])
    for s in range(35):
        for f in range(5):
            if not math.isfinite(floats[2 + 7 * s + f]):
                return False
    words[250] = crc32_words(words, 250, table)
    return True


def warm_up_encode() -> None:
    """Compile (or load from the cache) :func:`lowcmd_encode` for the argument types ``LowCmdCodec`` passes."""
    if not AVAILABLE:
        return
    n = 2
    raw = bytearray(1004)
    words, floats = np.frombuffer(raw, np.uint32), np.frombuffer(raw, np.float32)
    z = np.zeros(n)
    lowcmd_encode(z, z, z, z, z, np.zeros(n, dtype=np.int64), 1, 0, words, floats, CRC32_TABLE)


def install_codec_kernel() -> bool:
    """Give every ``hw_drivers.codecs.unitree_hg.LowCmdCodec`` the compiled encode (:func:`lowcmd_encode`, compiled
    or loaded here, so no encode compiles); returns True when installed, False where numba is missing (the codec
    then stays on its numpy path). Call once at start-up, before the command writer starts (the daemon does)."""
    if not AVAILABLE:
        return False
    warm_up_encode()
    install_encode_kernel(lowcmd_encode, CRC32_TABLE)
    return True
