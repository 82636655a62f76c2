"""One RS-485 port's worker thread: the half-duplex exchanges of its motors (command out, reply in), one cycle per
request, with the port's counters and cycle timing (:class:`PortStats`).

The worker reads the command rows and stores the replies through its backend (:mod:`.backend`), which owns the
buffers and their locks; a port that fails is closed and reopened every ``reopen_interval_s``.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import select
import termios
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.hw_drivers.backends.serial_gom8010.config import PortConfig
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault
from g1stack.hw_drivers.types import HardwareError, JointFault

if TYPE_CHECKING:
    from g1stack.hw_drivers.backends.serial_gom8010.backend import GoM8010Backend

try:  # pyserial is the optional extra "serial"; the registry reports it missing before importing this module
    import serial
except ImportError:  # pragma: no cover - exercised only without the extra
    serial = None


def require_pyserial() -> None:
    """HardwareError naming the extra when pyserial is not installed (the registry checks first)."""
    if serial is None:  # pragma: no cover - the registry checks first
        raise HardwareError("serial backend needs pyserial: pip install 'g1stack[serial]'")


_OK, _TIMEOUT, _CRC, _MALFORMED, _DISCONNECTED = (
    int(JointFault.OK), int(JointFault.TIMEOUT), int(JointFault.CRC), int(JointFault.MALFORMED),
    int(JointFault.DISCONNECTED),
)  # fmt: skip


@dataclass
class PortStats:
    """Counters of one port's worker (``GoM8010Backend.port_stats()``; copies)."""

    device: str
    motors: int
    cycles: int
    """Cycles run (every motor of the port exchanged once)."""
    cycle_median_s: float
    """Median duration of the recent cycles (up to the last 4096), s; NaN before the first."""
    cycle_p99_s: float
    """99th percentile of the same, s."""
    cycle_cpu_median_s: float
    """Median CPU time the worker thread itself spent in a cycle (encode, syscalls, decode), s: the host's share
    of a cycle, which on real hardware adds to the wire time."""
    timeouts: int
    """Exchanges that ended without a reply within reply_timeout_s."""
    crc_errors: int
    malformed_frames: int
    stray_replies: int
    """Valid replies from another id (a late reply to an earlier command), discarded."""
    echoes_skipped: int
    """Echoes of our own command frames (half-duplex adapters) skipped before the reply."""
    codec_clamps: int
    """Commands in which the codec clamped a field, counted once per distinct command (0 unless the fitted limits
    failed to cover the codec's bounds)."""
    reconnects: int
    """Times the port was reopened after failing."""
    connected: bool
    low_latency: bool
    """Whether ASYNC_LOW_LATENCY could be set."""
    last_error: str


class _PortWorker:
    """Runs the half-duplex exchanges of one port on its own thread, one cycle per request."""

    _RING = 4096  # cycle durations kept for the statistics

    def __init__(self, backend: GoM8010Backend, index: int, port: PortConfig, bus_start: int, joints: list[int]):
        self.backend = backend
        self.index = index
        self.port = port
        self.device = port.device
        self.bus_start, self.bus_stop = bus_start, bus_start + len(port.motors)
        self.ids = [m.id for m in port.motors]
        self.joints = joints  # joint index of each motor, exchange order
        self.names = [m.joint for m in port.motors]
        self.timeout = backend.options.reply_timeout_s
        self.ser: Any = None
        self.fd = -1
        self._poll: select.poll | None = None
        self._rx = bytearray(256)
        self._mv = memoryview(self._rx)
        n = len(port.motors)
        self._cache_rows: list[list[float] | None] = [None] * n  # last command row encoded per motor …
        self._cache_frames: list[bytes] = [b""] * n  # … and its frame (a re-sent command is not re-encoded)
        # Requests and completion. Generations are global (one per requested cycle, shared by every port).
        self.cond = threading.Condition()
        self.requested = 0
        self.started = 0
        self.done = 0
        self._stop = False
        self.thread: threading.Thread | None = None
        # Statistics (written by the worker thread only; read as plain ints by the backend).
        self.cycles = 0
        self.durations = np.full(self._RING, np.nan)
        self.cpu = np.full(self._RING, np.nan)
        self.last_start = self.last_end = float("nan")
        self.timeouts = self.crc_errors = self.malformed = self.stray = self.echoes = 0
        self.codec_clamps = self.reconnects = 0
        self.low_latency = False
        self.last_error = ""
        self._retry_at = 0.0
        self._flush = True
        self.silent = False
        """No motor of the port answered in its last cycle (the next cycle probes one motor only)."""
        self._probe = 0

    # -- port handling (the first open happens in configure, on the caller's thread, to raise clearly) ---------

    def open(self) -> None:
        """Open the port; HardwareError naming it when it does not exist or cannot be opened."""
        path = self.device
        if not os.path.exists(path):
            raise HardwareError(
                f"serial: port {path} does not exist (its {len(self.names)} motor(s): {self.names[0]} … "
                f"{self.names[-1]}); check the adapter is plugged in and the path (ls /dev/serial/by-id/)"
            )
        try:
            ser = serial.Serial(
                port=path, baudrate=self.port.baudrate, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE, timeout=0, exclusive=True,
            )  # fmt: skip
        except (serial.SerialException, OSError, ValueError) as exc:
            raise HardwareError(f"serial: cannot open port {path} at {self.port.baudrate} baud: {exc}") from None
        self.low_latency = False
        if self.backend.options.low_latency:
            try:
                ser.set_low_latency_mode(True)
                self.low_latency = True
            except (ValueError, OSError, AttributeError, NotImplementedError):
                pass  # a pseudo-terminal or an adapter without the ioctl: nothing to gain, nothing lost
        self.ser, self.fd = ser, ser.fileno()
        self._flush = True
        self._poll = select.poll()
        self._poll.register(self.fd, select.POLLIN)

    def close_port(self) -> None:
        ser, self.ser, self.fd, self._poll = self.ser, None, -1, None
        if ser is not None:
            with contextlib.suppress(Exception):  # closing a port that already failed: nothing to report
                ser.close()

    def _lose(self, exc: BaseException) -> None:
        self.last_error = f"{self.device}: {exc!r}"
        self.close_port()
        self._retry_at = time.monotonic() + self.backend.options.reopen_interval_s

    def _reopen(self, now: float) -> bool:
        if now < self._retry_at:
            return False
        self._retry_at = now + self.backend.options.reopen_interval_s
        try:
            self.open()
        except HardwareError as exc:
            self.last_error = str(exc)
            return False
        self.reconnects += 1
        self._cache_rows = [None] * len(self.ids)
        return True

    # -- thread ----------------------------------------------------------------------------------------------

    def start(self) -> None:
        self._stop = False
        self.thread = threading.Thread(target=self._run, name=f"gom8010-port{self.index}", daemon=True)
        self.thread.start()

    def stop(self) -> None:
        with self.cond:
            self._stop = True
            self.cond.notify_all()
        if self.thread is not None:
            self.thread.join(timeout=2.0)
            self.thread = None

    def request(self, gen: int) -> None:
        with self.cond:
            self.requested = gen
            self.cond.notify_all()

    def wait_done(self, gen: int, deadline: float) -> bool:
        """Wait until the cycle of generation ``gen`` (or a later one) completed; False at ``deadline``."""
        with self.cond:
            while self.done < gen and not self._stop:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self.cond.wait(remaining)
            return self.done >= gen

    def _run(self) -> None:
        while True:
            with self.cond:
                while self.requested <= self.started and not self._stop:
                    self.cond.wait()
                if self._stop:
                    return
                gen = self.started = self.requested
            if not self.backend.options.parallel_ports and self.index > 0:  # ports one after the other
                self.backend._workers[self.index - 1].wait_done(gen, time.monotonic() + self.backend._sync_timeout)
            try:
                self._cycle()
            except Exception as exc:  # never let the worker die: a bug here shows as DISCONNECTED, with the cause
                self.last_error = f"{self.device}: cycle failed: {exc!r}"
                self.backend._store_port(self, _DISCONNECTED)
            with self.cond:
                self.done = gen
                self.cond.notify_all()

    # -- one cycle -------------------------------------------------------------------------------------------

    def _cycle(self) -> None:
        t0, c0 = time.monotonic(), time.thread_time()
        backend = self.backend
        if self.ser is None and not self._reopen(t0):
            backend._store_port(self, _DISCONNECTED)
            return
        rows = backend._command_rows(self.bus_start, self.bus_stop)
        cache_rows, cache_frames = self._cache_rows, self._cache_frames
        n = len(rows)
        if self.silent:
            # Nobody answered in the last cycle: probe one motor (in turn), so that a cut cable costs one reply
            # timeout per cycle rather than one per motor; the others did not answer either.
            backend._store_port(self, _TIMEOUT)
            probe = self._probe % n
            self._probe += 1
            order: Any = (probe,)
        else:
            order = range(n)
        answered = False
        for k in order:
            row = rows[k]
            if row != cache_rows[k]:
                encoded = go.encode_command(
                    self.ids[k], int(row[0]), q=row[1], dq=row[2], tau=row[3], kp=row[4], kd=row[5]
                )
                if encoded.clamped:
                    self.codec_clamps += 1
                cache_rows[k], cache_frames[k] = row, encoded.frame
            try:
                status, reply = self._exchange(cache_frames[k], self.ids[k])
            except (OSError, termios.error) as exc:  # tcflush raises termios.error on a dead port
                self._lose(exc)
                backend._store_port(self, _DISCONNECTED, first=k)
                answered = True  # not silent: gone (DISCONNECTED, reopened by the worker)
                break
            backend._store(self.joints[k], status, reply, time.monotonic())
            answered |= status != _TIMEOUT
        self.silent = not answered
        t1 = time.monotonic()
        self.durations[self.cycles % self._RING] = t1 - t0
        self.cpu[self.cycles % self._RING] = time.thread_time() - c0
        self.last_start, self.last_end = t0, t1
        self.cycles += 1

    def _send(self, frame: bytes, deadline: float) -> bool:
        """Write the whole frame (the fd is non-blocking); False if the port would not take it before deadline."""
        sent = 0
        while sent < len(frame):
            try:
                sent += os.write(self.fd, frame[sent:] if sent else frame)
            except BlockingIOError:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or not select.select([], [self.fd], [], remaining)[1]:
                    return False
        return True

    def _exchange(self, frame: bytes, motor_id: int) -> tuple[int, go.GoReply | None]:
        """Send one command frame and wait for its reply. Returns (status, reply); raises OSError if the port fails."""
        fd, rx, mv, poll = self.fd, self._rx, self._mv, self._poll
        assert poll is not None  # the port is open: _cycle reopens it first
        if self._flush:  # the last exchange left bytes behind or may get a late reply: drop what has arrived
            termios.tcflush(fd, termios.TCIFLUSH)
        self._flush = True  # until this exchange ends with exactly one clean reply
        deadline = time.monotonic() + self.timeout
        if not self._send(frame, deadline):
            self.timeouts += 1
            return _TIMEOUT, None
        fill = pos = 0
        dirty = False  # bytes that were neither a reply nor the echo of our command were discarded
        while True:
            while fill - pos >= 2:
                if rx[pos] == 0xFD and rx[pos + 1] == 0xEE:  # a reply header
                    if fill - pos < go.REPLY_SIZE:
                        break
                    try:
                        reply = go.decode_reply(mv[pos : pos + go.REPLY_SIZE])
                    except FrameError as exc:
                        if exc.reason is FrameFault.CRC:
                            self.crc_errors += 1
                            return _CRC, None
                        self.malformed += 1  # pragma: no cover - length and header were checked above
                        return _MALFORMED, None
                    pos += go.REPLY_SIZE
                    if reply.motor_id == motor_id:
                        if dirty:
                            self.malformed += 1
                        self._flush = dirty or pos < fill
                        return _OK, reply
                    self.stray += 1  # another motor's late reply
                elif rx[pos] == 0xFE and rx[pos + 1] == 0xEE:  # a command header: the adapter's echo?
                    if fill - pos < go.COMMAND_SIZE:
                        break
                    if mv[pos : pos + go.COMMAND_SIZE] == frame:
                        self.echoes += 1
                    else:
                        dirty = True
                    pos += go.COMMAND_SIZE
                else:  # resynchronise on the next header
                    pos += 1
                    dirty = True
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            if fill == len(rx):  # keep the unparsed tail, drop what was consumed
                tail = fill - pos
                rx[:tail] = rx[pos:fill]
                fill, pos = tail, 0
            if not poll.poll(remaining * 1000.0):
                continue
            n = os.readv(fd, [mv[fill:]])
            if n == 0:
                raise OSError(errno.EIO, "port returned no data")
            fill += n
        if dirty or pos < fill:  # junk, or a reply cut short
            self.malformed += 1
            return _MALFORMED, None
        self.timeouts += 1
        return _TIMEOUT, None

    def stats(self) -> PortStats:
        recent = self.durations[np.isfinite(self.durations)]
        return PortStats(
            device=self.device,
            motors=len(self.ids),
            cycles=self.cycles,
            cycle_median_s=float(np.median(recent)) if recent.size else math.nan,
            cycle_p99_s=float(np.percentile(recent, 99)) if recent.size else math.nan,
            cycle_cpu_median_s=float(np.nanmedian(self.cpu)) if recent.size else math.nan,
            timeouts=self.timeouts,
            crc_errors=self.crc_errors,
            malformed_frames=self.malformed,
            stray_replies=self.stray,
            echoes_skipped=self.echoes,
            codec_clamps=self.codec_clamps,
            reconnects=self.reconnects,
            connected=self.ser is not None,
            low_latency=self.low_latency,
            last_error=self.last_error,
        )
