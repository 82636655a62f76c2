"""SamplerThread: a daemon thread that takes a sample every period until stopped (a leaf: the stdlib only).

The sim2sim pelvis monitor (deploy), the DDS G1's pelvis recorder (hw_drivers) and the live view's daemon feed (sim)
are each one: what they share is the thread, its stop event and the wait, written here once.
"""

from __future__ import annotations

import threading
import time
from typing import Self


class SamplerThread:
    """Calls :meth:`sample` every ``period_s`` seconds on a daemon thread named ``name``, the first call one period
    after :meth:`start`, until :meth:`stop` or until :meth:`sample` returns False (its source went away). The wait
    after a sample is the period less the sample's own time, so the rate holds when sampling takes a while."""

    def __init__(self, period_s: float, name: str) -> None:
        if not period_s > 0.0:
            raise ValueError(f"a sampler's period must be > 0 s, got {period_s!r}")
        self.period = float(period_s)
        """Seconds between samples."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> Self:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        """Ask the thread to stop and wait up to ``timeout_s`` for it. Idempotent."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)

    def sample(self) -> bool:
        """Take one sample; False ends the thread."""
        raise NotImplementedError

    def _run(self) -> None:
        delay = self.period
        while not self._stop.wait(delay):
            started = time.monotonic()
            if not self.sample():
                return
            delay = max(0.0, self.period - (time.monotonic() - started))
