"""``CommandWriter``: the I/O cycle (the only caller of the backend) and its watchdog on the policy's commands.

Every cycle writes the latest command, reads the backend and publishes the state. When no command arrived for K
policy periods the watchdog blends the last command into damping over ``decay_s`` (latched until the tick
acknowledges it); a dead policy thread gets damping at once (the package docstring, ``g1stack.deploy.loop``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from g1stack.deploy.loop.mailboxes import CommandMailbox, StateMailbox, copy_command
from g1stack.deploy.telemetry import CommandKind, WriterLog
from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.types import JointCommand


class CommandWriterLike(Protocol):
    """What the policy tick and the daemon use of a command writer: a ``CommandWriter`` in this process, or
    ``writer_process.WriterProxy`` for one in its own process (the same names, read from shared memory)."""

    shutdown: bool
    """Set on stop: the writer sends the damping command (kind SHUTDOWN) whatever was published."""

    @property
    def commands(self) -> CommandMailbox:
        """The mailbox the policy loop publishes into."""

    @property
    def watchdog_tripped(self) -> bool:
        """Latched when the policy missed K deadlines (or died); cleared by ``acknowledge``."""

    @property
    def watchdog_reason(self) -> str: ...

    @property
    def watchdog_trips(self) -> int: ...

    @property
    def write_failing(self) -> bool:
        """The backend refused the last ``CommandWriter.WRITE_FAILURES_TO_REPORT`` writes in a row."""

    @property
    def consecutive_write_failures(self) -> int: ...

    @property
    def write_failures(self) -> int: ...

    @property
    def heartbeat(self) -> float:
        """time.monotonic() at the end of the last completed cycle, s."""

    @property
    def first_damping_time(self) -> float:
        """time.monotonic() of the first damping-kind write after ``arm_damping_probe``, s."""

    @property
    def last_kind(self) -> CommandKind: ...

    @property
    def last_sent(self) -> JointCommand: ...

    def acknowledge(self) -> None: ...

    def arm_damping_probe(self) -> None: ...

    def send_damping_once(self) -> bool: ...


class CommandWriter:
    """The I/O cycle at the backend's rate: write the latest command (or the watchdog's), read, publish the state.

    Args:
        backend: an ACTIVE backend; this cycle is the only caller of its read() and write().
        commands, states: the mailboxes shared with the policy loop.
        damping: the damping command (kp = 0, kd = damping_kd).
        policy_period_s: the policy loop's period, s.
        missed_deadlines: K (see the package docstring).
        decay_s: blend time from the last command into damping once K deadlines were missed, s.
        log_ring: the writer's timing ring.
        policy_alive: returns False once the policy thread is dead (→ damping at once).
    """

    WRITE_FAILURES_TO_REPORT = 25
    """Consecutive failed writes (50 ms at 500 Hz) after which ``write_failing`` is set for the policy loop."""

    def __init__(
        self,
        backend: HardwareBackend,
        commands: CommandMailbox,
        states: StateMailbox,
        *,
        damping: JointCommand,
        policy_period_s: float,
        missed_deadlines: int,
        decay_s: float,
        log_ring: WriterLog,
        policy_alive: Callable[[], bool] | None = None,
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        self.backend = backend
        self.commands = commands
        self.states = states
        self.damping = damping
        self.threshold_s = (missed_deadlines + 0.5) * policy_period_s
        """A command older than this trips the watchdog, s (K periods plus half a period of scheduling grace)."""
        self.decay_s = float(decay_s)
        self.ring = log_ring
        self.policy_alive = policy_alive
        self.on_event = on_event
        names = backend.joint_names
        self._cmd = JointCommand.zeros(names)  # the latest published command (copy)
        self._out = JointCommand.zeros(names)  # what this cycle sends
        self._from = JointCommand.zeros(names)  # decay start
        self._zero = JointCommand.zeros(names)
        self.last_sent = JointCommand.zeros(names)
        """Copy of the command the writer last handed to backend.write."""
        self.last_kind = CommandKind.NONE
        """Kind of the last command sent."""
        self.watchdog_tripped = False
        """Latched when the policy missed K deadlines (or died); cleared by ``acknowledge``."""
        self.watchdog_reason = ""
        self.watchdog_trips = 0
        self._tripped_at = math.inf
        self.shutdown = False
        """Set by the daemon on stop: send the damping command (kind SHUTDOWN) whatever was published."""
        self.write_failures = 0
        """backend.write calls that did not send (protocol error), total."""
        self.consecutive_write_failures = 0
        self._last_seq = -1
        self._last_fresh_time = -math.inf
        self._policy_dead_reported = False
        self.first_damping_time = math.inf
        """time.monotonic() of the first damping-kind write after ``arm_damping_probe`` (benchmarks), s."""
        self._probe_armed = False
        self.heartbeat = -math.inf
        """time.monotonic() at the end of the last completed cycle, s: the policy loop's ``writer`` trigger and
        ``status`` read its age (a writer wedged in ``backend.read`` stops it)."""

    @property
    def write_failing(self) -> bool:
        return self.consecutive_write_failures >= self.WRITE_FAILURES_TO_REPORT

    def acknowledge(self) -> None:
        """The policy loop has switched to DAMP and published damping: forward its commands again."""
        self.watchdog_tripped = False
        self.watchdog_reason = ""
        self._tripped_at = math.inf

    def arm_damping_probe(self) -> None:
        """Record the time of the next damping-kind write in ``first_damping_time`` (fault-to-damping benchmark)."""
        self.first_damping_time = math.inf
        self._probe_armed = True

    def _trip(self, now: float, reason: str) -> None:
        self.watchdog_tripped = True
        self.watchdog_reason = reason
        self.watchdog_trips += 1
        self._tripped_at = now
        self._from.copy_from(self._cmd)
        if self.on_event is not None:
            self.on_event("watchdog", reason)

    def cycle(self, now: float, lateness: float) -> None:
        """One writer period (called by a Periodic)."""
        kind, tick, published = self.commands.read_into(self._cmd)
        out = self._cmd
        if self.shutdown:
            out, kind = self.damping, CommandKind.SHUTDOWN
        elif self.policy_alive is not None and not self.policy_alive():
            if not self._policy_dead_reported:
                self._policy_dead_reported = True
                self._trip(now, "the policy thread is not running")
            out, kind = self.damping, CommandKind.WATCHDOG
        elif kind is CommandKind.NONE:
            out, kind = self._zero, CommandKind.PASSIVE  # nothing published yet: zero torque
        else:
            if not self.watchdog_tripped and now - published > self.threshold_s:
                age_ms = (now - published) * 1e3
                self._trip(
                    now, f"no command from the policy for {age_ms:.0f} ms (limit {self.threshold_s * 1e3:.0f} ms)"
                )
            if self.watchdog_tripped:
                a = (now - self._tripped_at) / self.decay_s if self.decay_s > 0.0 else 1.0
                if a >= 1.0:
                    out, kind = self.damping, CommandKind.WATCHDOG
                else:
                    out, kind = self._out, CommandKind.DECAY
                    src, damp = self._from, self.damping
                    keep = 1.0 - a
                    np.multiply(src.kp, keep, out=out.kp)
                    np.multiply(src.kd, keep, out=out.kd)
                    out.kd += a * damp.kd
                    np.copyto(out.q, src.q)
                    np.multiply(src.dq, keep, out=out.dq)
                    np.multiply(src.tau, keep, out=out.tau)
        backend = self.backend
        t0 = time.perf_counter()
        result = backend.write(out)
        t1 = time.perf_counter()
        state = backend.read()
        t2 = time.perf_counter()
        if result.sent:
            self.consecutive_write_failures = 0
        else:
            self.write_failures += 1
            self.consecutive_write_failures += 1
        copy_command(self.last_sent, out)
        self.last_kind = kind
        if self._probe_armed and (
            kind is CommandKind.DAMP or kind is CommandKind.ESTOP or kind is CommandKind.WATCHDOG
        ):
            self.first_damping_time = now
            self._probe_armed = False
        seq = state.seq
        if seq != self._last_seq:
            self._last_seq = seq
            self._last_fresh_time = state.timestamp
            self.states.publish(state, state.timestamp)
        elif state.joint_fault.any():
            # Nothing new, and something is wrong: pass the fault codes on, with the age of the data they hold.
            self.states.publish(state, self._last_fresh_time)
        ring = self.ring
        i = ring.next_row()
        ring.w_t[i] = now - lateness
        ring.w_late[i] = lateness
        ring.w_write[i] = t1 - t0
        ring.w_read[i] = t2 - t1
        ring.w_kind[i] = kind
        ring.w_tick[i] = tick
        ring.commit()
        self.heartbeat = time.monotonic()

    def send_damping_once(self) -> bool:
        """Best effort from an error path: one damping command now (False if the backend refused or raised)."""
        try:
            return bool(self.backend.write(self.damping).sent)
        except Exception:
            return False
