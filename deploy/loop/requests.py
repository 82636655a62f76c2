"""``Request``: a request to the policy tick (control API, keyboard, tests) and its hand-over between threads.

The sender queues it (``PolicyTick.submit``) and waits on ``done``; the tick ``take``s it at the start of a tick
and ``reply``s; a sender that gives up ``cancel``s it, and a request cancelled or expired is never acted on.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any


@dataclass(eq=False)
class Request:
    """A request from the control API, the keyboard or a test, handled at the start of a policy tick."""

    op: str
    args: dict[str, Any] = field(default_factory=dict)
    cause: str = "api"
    done: threading.Event = field(default_factory=threading.Event)
    result: dict[str, Any] = field(default_factory=dict)
    expires_at: float = math.inf
    """time.monotonic() after which the request is dropped unrun: its sender has given up waiting, s."""
    _state: int = 0  # 0 queued, 1 taken by the tick, 2 cancelled; changed under _lock
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def reply(self, **result: Any) -> None:
        self.result = result
        self.done.set()

    def take(self, now: float) -> bool:
        """The tick takes the request to act on it: False (and never acted on) when it was cancelled or expired."""
        with self._lock:
            if self._state == 0 and now <= self.expires_at:
                self._state = 1
                return True
            cancelled = self._state == 2
            self._state = 2
        if not cancelled:
            self.reply(ok=False, error=f"{self.op!r} expired unrun: its sender gave up waiting")
        return False

    def cancel(self) -> bool:
        """The sender gives up: True when the request will never be acted on, False when the tick already took it."""
        with self._lock:
            if self._state == 1:
                return False
            self._state = 2
            return True
