"""Operator inputs besides the control API: the G1 wireless remote (in every RobotState) and the terminal keyboard.

Remote (default chords, ``RemoteConfig``; edge-triggered: a chord acts once when it becomes fully held, holding it
does nothing more, and it must be released before it acts again):

=============  ===========  =========================================================================
chord          request      note
=============  ===========  =========================================================================
``L2+B``       damp         DAMP from PASSIVE, STAND, RUN
``L2+A``       stand        STAND from PASSIVE, DAMP, RUN
``R1+A``       run          RUN from a completed STAND
``select``     estop        one key, easy to hit; latched
``L2+R2``      estop        Unitree's debug-mode chord: pressed while the daemon drives, it must not
                            leave the robot to two controllers
``L2+start``   reset        ESTOP → DAMP
=============  ===========  =========================================================================

When several chords complete in the same tick the most protective wins: estop, damp, stand, run, reset.

Keyboard (``--keyboard``, a raw-mode terminal thread): ``d`` damp, ``s`` stand, ``r`` run, space estop, ``x`` reset,
``q`` quit (DAMP, then stop the daemon).
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import sys
import threading
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from g1stack.deploy.config import RemoteConfig
from g1stack.hw_drivers.codecs.wireless_remote import key_mask

log = logging.getLogger(__name__)

PRIORITY: tuple[str, ...] = ("estop", "damp", "stand", "run", "reset")
"""Order in which chords completing in the same tick are considered; the first one wins."""

KEYS: dict[str, str] = {"d": "damp", "s": "stand", "r": "run", " ": "estop", "x": "reset", "q": "quit"}
"""Keyboard key → request (``quit``: DAMP, then stop the daemon)."""


class RemoteChords:
    """Turns the keys word of ``RobotState.wireless_remote`` into edge-triggered requests. Allocation-free per call.

    ``update(remote_bytes)`` returns the request of a chord that became fully held this call, else None.
    """

    def __init__(self, config: RemoteConfig) -> None:
        self.enabled = config.enabled
        masks: list[tuple[int, str]] = []
        for op in PRIORITY:
            for chord in getattr(config, op):
                masks.append((key_mask(*chord.split("+")), op))
        self._masks = tuple(masks)
        self._previous = 0
        self._remote: np.ndarray | None = None  # the remote array last seen, and its keys word as a '<u2' view
        self._keys: np.ndarray | None = None

    @staticmethod
    def keys_of(remote: np.ndarray) -> int:
        """The u16 keys word (bytes 2–3, little-endian) of the 40 remote bytes."""
        return int(remote[2]) | (int(remote[3]) << 8)

    def update(self, remote: np.ndarray) -> str | None:
        if remote is not self._remote:
            self._bind(remote)
        view = self._keys
        # The keys word through a little-endian u16 view of bytes 2–3 (the tick passes the same array every time):
        # one .item() instead of two indexings, two int() and a shift.
        keys = view.item() if view is not None else int(remote[2]) | (int(remote[3]) << 8)
        previous, self._previous = self._previous, keys
        if keys == previous or not keys or not self.enabled:  # the common tick: nothing pressed, nothing changed
            return None
        for mask, op in self._masks:
            if keys & mask == mask and previous & mask != mask:
                return op
        return None

    def _bind(self, remote: np.ndarray) -> None:
        self._remote = remote
        self._keys = None
        if isinstance(remote, np.ndarray) and remote.dtype == np.uint8 and remote.ndim == 1 and remote.size >= 4:
            pair = remote[2:4]
            if pair.flags.c_contiguous:
                self._keys = pair.view("<u2")


class KeyboardInput:
    """A thread reading single keys from the terminal (cbreak mode, no echo) and calling ``on_request(op)``.

    Does nothing (and says so) when stdin is not a terminal. The terminal settings are restored on ``stop``.
    """

    def __init__(self, on_request: Callable[[str], None], *, stream: TextIO | None = None) -> None:
        self.on_request = on_request
        self.stream = stream if stream is not None else sys.stdin
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved: list[Any] | None = None  # termios.tcgetattr's [iflag, oflag, cflag, lflag, speeds, cc]

    def start(self) -> bool:
        """Start reading; False (with a logged note) when stdin is not a terminal."""
        try:
            fd = self.stream.fileno()
        except (AttributeError, OSError, ValueError):
            fd = -1
        if fd < 0 or not os.isatty(fd):
            log.warning("keyboard: stdin is not a terminal; keyboard control is off (use `g1stack ctl`)")
            return False
        import termios
        import tty

        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._thread = threading.Thread(target=self._run, args=(fd,), name="deploy-keyboard", daemon=True)
        self._thread.start()
        log.info("keyboard: d DAMP, s STAND, r RUN, space ESTOP, x reset, q quit")
        return True

    def _run(self, fd: int) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            try:
                data = os.read(fd, 16)
            except OSError:
                return
            if not data:
                return
            for ch in data.decode(errors="ignore").lower():
                op = KEYS.get(ch)
                if op is not None:
                    self.on_request(op)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._saved is not None:
            import termios

            with contextlib.suppress(OSError, ValueError):
                termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None
