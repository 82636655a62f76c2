"""The 40-byte wireless_remote payload: offsets placed by hand, key bits, round trip."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from g1stack.hw_drivers.codecs.unitree_hg import LowState, LowStateCodec
from g1stack.hw_drivers.codecs.wireless_remote import (
    KEY_NAMES,
    WirelessRemote,
    encode_wireless_remote,
    key_mask,
    parse_wireless_remote,
)


def test_offsets_placed_by_hand() -> None:
    raw = bytearray(40)
    raw[0:2] = b"\xaa\xbb"  # head
    raw[2:4] = (0x0030).to_bytes(2, "little")  # bits 4 (R2) and 5 (L2): the debug-mode chord
    for offset, value in ((4, 0.25), (8, -0.5), (12, 0.75), (16, 1.0), (20, -1.0)):  # lx, rx, ry, L2, ly
        struct.pack_into("<f", raw, offset, value)
    raw[24:40] = b"\xff" * 16  # idle bytes are ignored
    r = parse_wireless_remote(raw)
    assert r.head == b"\xaa\xbb"
    assert (r.lx, r.rx, r.ry, r.l2, r.ly) == (0.25, -0.5, 0.75, 1.0, -1.0)
    assert r.pressed == ("R2", "L2")
    assert r.is_pressed("L2", "R2")
    assert not r.is_pressed("L2", "A")


def test_key_bit_numbers() -> None:
    assert KEY_NAMES[0] == "R1"
    assert KEY_NAMES[8] == "A"
    assert KEY_NAMES[15] == "left"
    assert key_mask("R1") == 0x0001
    assert key_mask("start", "select") == 0x000C
    assert key_mask("left") == 0x8000
    assert len(set(KEY_NAMES)) == 16


def test_unknown_key_is_a_clear_error() -> None:
    with pytest.raises(KeyError, match="unknown remote key 'Z'"):
        key_mask("Z")


def test_roundtrip_and_from_lowstate_array() -> None:
    remote = WirelessRemote(keys=key_mask("A", "up"), lx=0.5, rx=0.0, ry=-0.25, l2=0.0, ly=1.0)
    state = LowState.zeros()
    state.wireless_remote[:] = np.frombuffer(encode_wireless_remote(remote), np.uint8)
    decoded = LowStateCodec().decode(bytes(LowStateCodec().encode(state)))
    assert parse_wireless_remote(decoded.wireless_remote) == remote


def test_wrong_length() -> None:
    with pytest.raises(ValueError, match="40 bytes"):
        parse_wireless_remote(bytes(39))
