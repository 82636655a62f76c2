"""Operator inputs: remote chords are edge-triggered with a priority; the keyboard stays off without a terminal."""

from __future__ import annotations

import io

import numpy as np

from g1stack.deploy.config import RemoteConfig
from g1stack.deploy.inputs import KEYS, KeyboardInput, RemoteChords
from g1stack.hw_drivers.codecs.wireless_remote import WirelessRemote, encode_wireless_remote, key_mask


def remote(*keys: str) -> np.ndarray:
    raw = encode_wireless_remote(WirelessRemote(keys=key_mask(*keys) if keys else 0, lx=0.5, rx=0.0, ry=0.0,
                                                l2=1.0, ly=0.0))  # fmt: skip
    return np.frombuffer(raw, dtype=np.uint8).copy()


def test_chords_fire_once_per_press() -> None:
    chords = RemoteChords(RemoteConfig())
    assert chords.update(remote("L2")) is None
    assert chords.update(remote("L2", "A")) == "stand"  # completes on A
    assert chords.update(remote("L2", "A")) is None  # held
    assert chords.update(remote("L2")) is None
    assert chords.update(remote("L2", "A")) == "stand"  # pressed again
    assert chords.update(remote()) is None
    assert chords.update(remote("R1", "A")) == "run"
    assert chords.update(remote("L2", "B")) == "damp"


def test_the_most_protective_chord_wins() -> None:
    chords = RemoteChords(RemoteConfig())
    # L2+A (stand) and select (estop) complete in the same sample: estop.
    assert chords.update(remote("L2", "A", "select")) == "estop"
    chords = RemoteChords(RemoteConfig())
    assert chords.update(remote("L2", "R2", "B")) == "estop"


def test_disabled_remote_and_custom_chords() -> None:
    assert RemoteChords(RemoteConfig(enabled=False)).update(remote("select")) is None
    chords = RemoteChords(RemoteConfig(estop=("X+Y",)))
    assert chords.update(remote("select")) is None
    assert chords.update(remote("X", "Y")) == "estop"


def test_keys_word_is_little_endian_bytes_2_and_3() -> None:
    assert RemoteChords.keys_of(remote("L2", "R2")) == key_mask("L2", "R2")


def test_keyboard_needs_a_terminal() -> None:
    seen: list[str] = []
    keyboard = KeyboardInput(seen.append, stream=io.StringIO())
    assert keyboard.start() is False
    keyboard.stop()
    assert set(KEYS.values()) == {"damp", "stand", "run", "estop", "reset", "quit"}


def test_keyboard_reads_single_keys_from_a_terminal_and_restores_it() -> None:
    import os
    import pty
    import termios
    import time

    master, slave = pty.openpty()
    stream = os.fdopen(slave, "rb", buffering=0)
    before = termios.tcgetattr(slave)
    seen: list[str] = []
    keyboard = KeyboardInput(seen.append, stream=stream)
    try:
        assert keyboard.start() is True
        assert termios.tcgetattr(slave)[3] & termios.ICANON == 0  # cbreak: no line buffering
        os.write(master, b"s r zd x q")
        deadline = time.monotonic() + 2.0
        while len(seen) < 9 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        keyboard.stop()
        restored = termios.tcgetattr(slave)
        stream.close()
        os.close(master)
    # "z" is no key; spaces are estop.
    assert seen == ["stand", "estop", "run", "estop", "damp", "estop", "reset", "estop", "quit"]
    assert restored[3] == before[3]


def test_the_same_array_changed_in_place_is_read_through_its_keys_view() -> None:
    # The tick passes one remote array every time; update() reads its bytes 2–3 through a cached '<u2' view.
    chords = RemoteChords(RemoteConfig())
    raw = remote()
    assert chords.update(raw) is None
    raw[:] = remote("L2", "A")
    assert chords.update(raw) == "stand"
    assert chords.update(raw) is None  # held
    raw[:] = remote("select")
    assert chords.update(raw) == "estop"
    # A strided array has no view: the same answers from the two byte reads.
    strided = np.zeros(80, dtype=np.uint8)[::2]
    strided[:] = remote("R1", "A")
    assert chords.update(strided) == "run"
    assert chords.update(strided) is None
