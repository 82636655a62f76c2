"""The 40-byte ``wireless_remote`` payload of LowState_ (the G1's handheld remote), bytes ↔ keys and sticks.

Layout (shared/reference/g1_interface.md: "head[2], keys u16, lx f32, rx f32, ry f32, L2 f32, ly f32, idle[16]"),
little-endian, offsets inferred from that order and checked against 4-byte alignment (no padding is needed):

    bytes  0–1   head[2]
    bytes  2–3   keys, u16; bit i pressed ⇔ KEY_NAMES[i]
    bytes  4–7   lx, f32   left stick x
    bytes  8–11  rx, f32   right stick x
    bytes 12–15  ry, f32   right stick y
    bytes 16–19  L2, f32   analog left trigger
    bytes 20–23  ly, f32   left stick y
    bytes 24–39  idle[16]

This module only translates bytes; what a key does is deploy's business (no input-device logic in drivers).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

KEY_NAMES: tuple[str, ...] = (
    "R1",
    "L1",
    "start",
    "select",
    "R2",
    "L2",
    "F1",
    "F2",
    "A",
    "B",
    "X",
    "Y",
    "up",
    "right",
    "down",
    "left",
)
"""Key names by bit number 0–15 of the keys word."""

KEY_BITS: dict[str, int] = {name: 1 << bit for bit, name in enumerate(KEY_NAMES)}
"""Key name → its mask in the keys word."""

WIRELESS_REMOTE_SIZE = 40
_REMOTE = struct.Struct("<2sH5f16s")  # 2 + 2 + 5·4 + 16 = 40 bytes, no padding ("<" packs)


def key_mask(*names: str) -> int:
    """The keys word with exactly ``names`` pressed, e.g. ``key_mask("L2", "R2")``; KeyError for an unknown name."""
    mask = 0
    for name in names:
        try:
            mask |= KEY_BITS[name]
        except KeyError:
            raise KeyError(f"unknown remote key {name!r}; known: {', '.join(KEY_NAMES)}") from None
    return mask


@dataclass(frozen=True)
class WirelessRemote:
    """One remote sample. Stick and trigger axes are the raw f32 values (nominally −1…1, trigger 0…1)."""

    keys: int
    """Keys word, u16; see ``KEY_NAMES``."""
    lx: float
    rx: float
    ry: float
    l2: float
    """Analog L2 trigger (the L2 key bit is its digital twin)."""
    ly: float
    head: bytes = b"\x00\x00"

    def is_pressed(self, *names: str) -> bool:
        """True when every key in ``names`` is held (a chord such as ``"L2", "R2"``)."""
        mask = key_mask(*names)
        return self.keys & mask == mask

    @property
    def pressed(self) -> tuple[str, ...]:
        """Names of the keys held, in bit order."""
        return tuple(name for bit, name in enumerate(KEY_NAMES) if self.keys >> bit & 1)


def parse_wireless_remote(raw: bytes | bytearray | memoryview) -> WirelessRemote:
    """Decode the 40 bytes (a bytes-like or a uint8 array such as ``LowState.wireless_remote``)."""
    if len(raw) != WIRELESS_REMOTE_SIZE:
        raise ValueError(f"wireless_remote is {WIRELESS_REMOTE_SIZE} bytes, got {len(raw)}")
    head, keys, lx, rx, ry, l2, ly, _idle = _REMOTE.unpack_from(raw)
    return WirelessRemote(keys=keys, lx=lx, rx=rx, ry=ry, l2=l2, ly=ly, head=head)


def encode_wireless_remote(remote: WirelessRemote) -> bytes:
    """The 40 bytes of ``remote`` (idle bytes zero); the inverse of ``parse_wireless_remote`` up to float32."""
    return _REMOTE.pack(remote.head, remote.keys, remote.lx, remote.rx, remote.ry, remote.l2, remote.ly, bytes(16))
