"""``Periodic``: a thread that calls ``fn(now, lateness)`` on absolute deadlines, counting overruns and re-basing.

The schedule is ``deadline_k = start + k·period`` (no drift); the package docstring (``g1stack.deploy.loop``) says
what an overrun and a re-base are.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from collections.abc import Callable
from typing import Protocol

from g1stack.deploy.config import RealtimeConfig
from g1stack.deploy.loop.realtime import apply_realtime

log = logging.getLogger("g1stack.deploy.loop")  # the package's name, as before it was a package (session logs)


class PeriodicLike(Protocol):
    """What the daemon reads of a running loop: a ``Periodic``, or ``writer_process.WriterProcess`` for the writer
    in its own process (the same counters, read from shared memory)."""

    @property
    def ticks(self) -> int:
        """Calls of the loop's function so far."""

    @property
    def overruns(self) -> int:
        """Calls that ended after the next deadline."""

    @property
    def rebases(self) -> int:
        """Times the schedule was re-based after a big overrun."""

    @property
    def realtime_note(self) -> str:
        """What ``apply_realtime`` applied, or why not."""

    def is_alive(self) -> bool: ...

    def stop(self, timeout: float = 2.0) -> None: ...


class Periodic:
    """Runs ``fn(now, lateness)`` every ``period_s`` on absolute deadlines in its own thread (package docstring).

    ``on_error(exc)`` is called (on this thread) if ``fn`` raises; the thread then ends.
    """

    def __init__(
        self,
        name: str,
        period_s: float,
        fn: Callable[[float, float], None],
        *,
        rebase_after_periods: float = 1.0,
        realtime: RealtimeConfig | None = None,
        priority: int = 50,
        on_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        self.name = name
        self.period_s = float(period_s)
        self.fn = fn
        self.rebase_after_periods = float(rebase_after_periods)
        self.realtime = realtime or RealtimeConfig()
        self.priority = priority
        self.on_error = on_error
        self.ticks = 0
        """Calls of fn so far."""
        self.overruns = 0
        """Calls that ended after the next deadline."""
        self.missed_deadlines = 0
        """Deadlines that passed without a call starting by them (an overrun of 2.5 periods misses 3)."""
        self.rebases = 0
        """Times the schedule was re-based after a big overrun."""
        self.realtime_note = ""
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> Periodic:
        self._thread.start()
        return self

    def is_alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def thread(self) -> threading.Thread:
        return self._thread

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        self.realtime_note = apply_realtime(self.name, self.realtime, self.priority)
        period, stop, clock = self.period_s, self._stop, time.monotonic
        rebase = self.rebase_after_periods * period
        start = clock()
        k = 0
        try:
            while not stop.is_set():
                deadline = start + k * period
                remaining = deadline - clock()
                while remaining > 0.0:
                    time.sleep(remaining)
                    remaining = deadline - clock()
                now = clock()
                self.fn(now, now - deadline)
                self.ticks += 1
                k += 1
                end = clock()
                late = end - (start + k * period)
                if late > 0.0:
                    self.overruns += 1
                    self.missed_deadlines += int(late // period) + 1
                    if late >= rebase:
                        start = end - k * period  # the next deadline is now; the rest follow every period
                        self.rebases += 1
        except BaseException as exc:
            self.error = exc
            log.error("%s thread failed: %s", self.name, "".join(traceback.format_exception(exc)).rstrip())
            if self.on_error is not None:
                self.on_error(exc)
