"""The two realtime threads of the daemon: the policy loop and the command writer, and what passes between them.

::

               ┌──────────────── command writer (500 Hz, the only thread that touches the backend) ─────────┐
   backend ◀── │ write(latest safe command)  →  read()  →  StateMailbox (fresh data, or a fault)         │
               └──────────────────▲──────────────────────────────────────────────┬───────────────────────┘
                                  │ CommandMailbox                               │ latest state
               ┌──────────────────┴──────── policy loop (the spec's rate, 50 Hz) ▼───────────────────────┐
               │ state → requests/remote → policy (RUN) → safety check → mode command → safety filter     │
               │ → publish → blackbox row                                                                 │
               └──────────────────────────────────────────────────────────────────────────────────────────┘

Why one I/O thread: a backend is driven from one thread (the DDS backend's codecs, a request/response bus), the
robot expects commands at its own rate whatever the policy does, and a hung or slow policy cannot stop the commands:
the writer re-sends the latest command every cycle, and when no new command arrived for K policy periods
(``missed_deadlines_to_damp``) it blends that command into the damping command over ``decay_s`` by itself, latched
until the policy loop has seen it (``acknowledge``). If the policy thread has died it sends damping at once.

Both loops run on absolute deadlines, ``deadline_k = start + k·period`` (no drift: the tick's duration is not
added to the sleep). A tick that ends after the next deadline is an overrun (counted); the next tick then starts
at once, but a loop ``rebase_after_periods`` or more behind re-bases (``start`` moves so the next deadline is now)
rather than running the missed ticks back to back.

The policy tick (``PolicyTick``) and the writer cycle allocate nothing in steady state: every array is allocated
at construction, requests from the control API (rare) are handled at the start of a tick, and the blackbox row
is written into preallocated arrays (file writes happen on the telemetry thread). In RUN after the hand-over with
no trigger on, the safety check and the filter of the policy's command are one compiled call
(``SafetyLayer.check_and_filter``: the state machine would pass that command through unchanged) and the blackbox
row another (``kernels.blackbox_row``); every other tick takes the step-by-step path, with the same results.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from g1stack.deploy import kernels
from g1stack.deploy.config import RealtimeConfig
from g1stack.deploy.inputs import RemoteChords
from g1stack.deploy.monitors import LoopMonitors
from g1stack.deploy.safety import TRIGGERS, SafetyAction, SafetyLayer, Trigger, command_block
from g1stack.deploy.state_machine import Mode, StateMachine, Transition, TransitionRefused
from g1stack.deploy.telemetry import Blackbox, CommandKind, WriterLog
from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.types import JointCommand, RobotState

log = logging.getLogger(__name__)

_TRIGGER_CODE = {t: i + 1 for i, t in enumerate(TRIGGERS)}
_TRIGGER_CODE[Trigger.NONE] = 0
_NO_TRIGGER = Trigger.NONE
_INT = tuple(range(8))
"""_INT[e]: the plain int of a small IntEnum member e (a tuple index, the cheapest conversion there is)."""
_KIND_OF_MODE = tuple(CommandKind(int(m)) for m in sorted(Mode))
"""CommandKind of each Mode, indexed by the mode's value (CommandKind(int(mode)) costs ~0.5 µs per tick)."""


# -- realtime ------------------------------------------------------------------------------------------------------


def apply_realtime(label: str, config: RealtimeConfig, priority: int) -> str:
    """Give the calling thread SCHED_FIFO ``priority`` and pin it to ``config.cpus`` where permitted.

    Returns one line saying what was applied or why not (also logged: INFO when applied, WARNING when refused).
    Linux applies both to the calling thread only (pid 0), so call it first thing in the thread.
    """
    notes = []
    if config.enabled:
        if not hasattr(os, "sched_setscheduler"):
            notes.append("SCHED_FIFO unavailable on this OS")
        else:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
                notes.append(f"SCHED_FIFO priority {priority}")
            except PermissionError:
                notes.append(
                    f"SCHED_FIFO priority {priority} NOT permitted (needs root or CAP_SYS_NICE, or an rtprio limit; "
                    "docs/deploy/robot_setup.md): running at normal priority"
                )
            except OSError as exc:
                notes.append(f"SCHED_FIFO priority {priority} refused ({exc}): running at normal priority")
    else:
        notes.append("normal priority (realtime.enabled is false)")
    if config.cpus:
        if not hasattr(os, "sched_setaffinity"):
            notes.append("CPU pinning unavailable on this OS")
        else:
            try:
                os.sched_setaffinity(0, set(config.cpus))
                notes.append(f"pinned to CPUs {sorted(config.cpus)}")
            except (OSError, ValueError) as exc:
                notes.append(f"pinning to CPUs {sorted(config.cpus)} refused ({exc})")
    note = f"{label}: " + "; ".join(notes)
    refused = any(("NOT" in n or "refused" in n or "unavailable" in n) for n in notes)
    log.log(logging.WARNING if refused else logging.INFO, "%s", note)
    return note


# -- mailboxes -----------------------------------------------------------------------------------------------------


def copy_state(dst: RobotState, src: RobotState) -> None:
    """``dst.copy_from(src)`` spelled out: a third of the cost of its getattr loop (the tick does this every period)."""
    copyto = np.copyto
    copyto(dst.q, src.q)
    copyto(dst.dq, src.dq)
    copyto(dst.tau_est, src.tau_est)
    copyto(dst.temperature, src.temperature)
    copyto(dst.motor_error, src.motor_error)
    copyto(dst.joint_fault, src.joint_fault)
    copyto(dst.joint_stamp, src.joint_stamp)
    copyto(dst.imu_quat, src.imu_quat)
    copyto(dst.imu_gyro, src.imu_gyro)
    copyto(dst.imu_accel, src.imu_accel)
    copyto(dst.wireless_remote, src.wireless_remote)
    dst.has_imu, dst.timestamp, dst.seq = src.has_imu, src.timestamp, src.seq
    dst.device_tick, dst.healthy = src.device_tick, src.healthy


def copy_command(dst: JointCommand, src: JointCommand) -> None:
    """``dst.copy_from(src)`` spelled out."""
    copyto = np.copyto
    copyto(dst.q, src.q)
    copyto(dst.dq, src.dq)
    copyto(dst.kp, src.kp)
    copyto(dst.kd, src.kd)
    copyto(dst.tau, src.tau)


class PackedState:
    """A RobotState whose arrays are views of one buffer, so that copying it into another is one memcpy.

    float64 block: q n | dq n | imu_quat 4 | imu_gyro 3 | tau_est n | temperature n | joint_stamp n | imu_accel 3
    (``f64``, its first 2n + 7 values are the blackbox's state columns), then motor_error (u32 n), joint_fault
    (u8 n) and wireless_remote (u8 40). Initial values are ``RobotState.allocate``'s.
    """

    def __init__(self, joint_names: tuple[str, ...], *, has_imu: bool, buffer: np.ndarray | None = None) -> None:
        n = len(joint_names)
        m = 5 * n + 10
        size = self.nbytes(n)
        if buffer is None:
            buffer = np.zeros(size, dtype=np.uint8)
        elif buffer.dtype != np.uint8 or buffer.shape != (size,):
            raise ValueError(f"a PackedState buffer is ({size},) uint8, got {buffer.shape} {buffer.dtype}")
        self.buffer = buffer
        """Every array of the state (its own, or a view of shared memory: ``writer_process``). Shape:
        (8·(5n + 10) + 5n + 40,), uint8."""
        f = self.buffer[: 8 * m].view(np.float64)
        self.f64 = f
        """The float64 fields (layout above). Shape: (5n + 10,)."""
        self.state_columns = f[: 2 * n + 7]
        """q | dq | imu_quat | imu_gyro, the Blackbox.state_rows layout. Shape: (2n + 7,)."""
        o = 2 * n + 7
        u32 = self.buffer[8 * m : 8 * m + 4 * n].view(np.uint32)
        u8 = self.buffer[8 * m + 4 * n :]
        self.state = RobotState(
            joint_names=tuple(joint_names),
            q=f[:n],
            dq=f[n : 2 * n],
            imu_quat=f[2 * n : 2 * n + 4],
            imu_gyro=f[2 * n + 4 : o],
            tau_est=f[o : o + n],
            temperature=f[o + n : o + 2 * n],
            joint_stamp=f[o + 2 * n : o + 3 * n],
            imu_accel=f[o + 3 * n : o + 3 * n + 3],
            motor_error=u32,
            joint_fault=u8[:n],
            wireless_remote=u8[n:],
            has_imu=has_imu,
        )
        s = self.state
        s.imu_quat[0] = 1.0
        s.temperature.fill(np.nan)
        s.joint_stamp.fill(-np.inf)
        self._fields = self._current()

    @staticmethod
    def nbytes(num_joints: int) -> int:
        """Size of the buffer for ``num_joints`` joints, bytes (a multiple of 8 plus 5n + 40)."""
        return 8 * (5 * num_joints + 10) + 5 * num_joints + 40

    def _current(self) -> tuple[np.ndarray, ...]:
        s = self.state
        return (s.q, s.dq, s.tau_est, s.temperature, s.motor_error, s.joint_fault, s.joint_stamp, s.imu_quat,
                s.imu_gyro, s.imu_accel, s.wireless_remote)  # fmt: skip

    def intact(self) -> bool:
        """True while every field of ``state`` is still the view it was built with (nobody assigned a new array)."""
        s, f = self.state, self._fields
        return (
            s.q is f[0]
            and s.dq is f[1]
            and s.tau_est is f[2]
            and s.temperature is f[3]
            and s.motor_error is f[4]
            and s.joint_fault is f[5]
            and s.joint_stamp is f[6]
            and s.imu_quat is f[7]
            and s.imu_gyro is f[8]
            and s.imu_accel is f[9]
            and s.wireless_remote is f[10]
        )


class CommandRows:
    """The (5, n) float64 block whose rows are a command's q, dq, kp, kd, tau, or None (remembered by identity for
    the latest command object, so a tick pays five ``is`` tests). ``safety.command_block`` decides."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self._shape = shape
        self._known: tuple[tuple[np.ndarray, ...], np.ndarray | None] = ((), None)  # (fields, block), one reference

    def __call__(self, cmd: JointCommand) -> np.ndarray | None:
        f, block = self._known
        if f and cmd.q is f[0] and cmd.dq is f[1] and cmd.kp is f[2] and cmd.kd is f[3] and cmd.tau is f[4]:
            return block
        fields = (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
        block = command_block(fields, self._shape)
        self._known = (fields, block)
        return block


class StateMailbox:
    """The latest RobotState, from the writer (I/O) thread to the policy thread. Copies under a lock, no allocation.

    ``timestamp`` of a published state is the time of its *data*: a faulted read that brought nothing new keeps the
    time of the last fresh data, so the safety layer's age check sees how old the numbers really are.
    """

    def __init__(self, joint_names: tuple[str, ...], *, has_imu: bool) -> None:
        self._packed = PackedState(joint_names, has_imu=has_imu)
        self._state = self._packed.state
        self._reader: PackedState | None = None
        self.read_packed = False
        """True when the latest ``read_into`` filled ``reader_state()``'s PackedState (intact) in one copy."""
        self._lock = threading.Lock()
        self.version = 0
        """Number of states published."""
        self.fresh = threading.Event()
        """Set once a state with fresh data was published."""

    def publish(self, state: RobotState, data_time: float) -> None:
        with self._lock:
            copy_state(self._state, state)
            self._state.timestamp = data_time
            self.version += 1
        if state.healthy and not self.fresh.is_set():
            self.fresh.set()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._state.joint_names

    @property
    def reader(self) -> PackedState | None:
        """The PackedState ``reader_state`` made (None before)."""
        return self._reader

    def reader_state(self, *, has_imu: bool) -> RobotState:
        """A state for the reader (the policy tick) that ``read_into`` fills with one copy: a PackedState's."""
        self._reader = PackedState(self._state.joint_names, has_imu=has_imu)
        return self._reader.state

    def read_into(self, out: RobotState) -> int:
        """Copy the latest state into ``out``; returns ``version`` (0: nothing published yet, ``out`` untouched)."""
        reader = self._reader
        with self._lock:
            if self.version:
                src = self._state
                if reader is not None and out is reader.state and reader.intact():
                    reader.buffer[...] = self._packed.buffer  # every array in one copy
                    out.has_imu, out.timestamp, out.seq = src.has_imu, src.timestamp, src.seq
                    out.device_tick, out.healthy = src.device_tick, src.healthy
                    self.read_packed = True
                else:
                    copy_state(out, src)
                    self.read_packed = False
            return self.version


class CommandMailbox:
    """The latest command from the policy loop to the writer, with its kind, policy tick and publication time."""

    def __init__(self, joint_names: tuple[str, ...]) -> None:
        self._block = np.zeros((5, len(joint_names)))
        self._cmd = JointCommand(tuple(joint_names), *self._block)
        self._rows = CommandRows(self._block.shape)
        self._lock = threading.Lock()
        self.kind = CommandKind.NONE
        self.tick = -1
        self.published_at = -math.inf
        """time.monotonic() of the latest publication, s."""

    def publish(self, cmd: JointCommand, kind: CommandKind, tick: int, now: float) -> None:
        block = self._rows(cmd)
        with self._lock:
            if block is not None:
                self._block[...] = block  # the safety filter's output: one copy
            else:
                copy_command(self._cmd, cmd)
            self.kind, self.tick, self.published_at = kind, tick, now

    def read_into(self, out: JointCommand) -> tuple[CommandKind, int, float]:
        with self._lock:
            copy_command(out, self._cmd)
            return self.kind, self.tick, self.published_at


# -- periodic threads ----------------------------------------------------------------------------------------------


class Periodic:
    """Runs ``fn(now, lateness)`` every ``period_s`` on absolute deadlines in its own thread (module docstring).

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


# -- the command writer --------------------------------------------------------------------------------------------


class CommandWriter:
    """The I/O cycle at the backend's rate: write the latest command (or the watchdog's), read, publish the state.

    Args:
        backend: an ACTIVE backend; this cycle is the only caller of its read() and write().
        commands, states: the mailboxes shared with the policy loop.
        damping: the damping command (kp = 0, kd = damping_kd).
        policy_period_s: the policy loop's period, s.
        missed_deadlines: K (see the module docstring).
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


# -- the policy tick -----------------------------------------------------------------------------------------------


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


@dataclass
class SafetyEvent:
    """A safety trigger as recorded (rising edge of a non-ok verdict)."""

    time: float
    trigger: str
    action: str
    reason: str
    mode: str
    """Mode when it fired."""
    acted: str
    """What the daemon did: ``DAMP``, ``ESTOP`` or ``none`` (already damping)."""

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class PolicyTick:
    """One policy period: the daemon's control logic, called by a Periodic (``__call__(now, lateness)``).

    Args:
        runtime: a loaded PolicyRuntime (or None: no policy until one is loaded).
        safety: the SafetyLayer (backend joint order).
        machine: the StateMachine.
        states, commands: the mailboxes shared with the writer.
        writer: the CommandWriter (its watchdog flags are checked every tick).
        blackbox: the ring the tick writes.
        chords: wireless-remote chords (None: ignore the remote).
        on_event(kind, payload): called on transitions, safety events, watchdog trips and errors (rare; may
            allocate and log).
        startup: ``passive`` | ``damp`` | ``stand`` | ``run`` (the first tick's request).
        period_s: the policy period, s (telemetry marks ticks that woke more than a period late).
    """

    def __init__(
        self,
        *,
        runtime: Any | None,
        safety: SafetyLayer,
        machine: StateMachine,
        states: StateMailbox,
        commands: CommandMailbox,
        writer: CommandWriter | None,
        blackbox: Blackbox,
        chords: RemoteChords | None,
        on_event: Callable[[str, dict[str, Any]], None],
        startup: str = "passive",
        has_imu: bool = True,
        period_s: float = 0.02,
        monitors: LoopMonitors | None = None,
    ) -> None:
        self.runtime = runtime
        self.period_s = float(period_s)
        """The policy period, s."""
        self.safety = safety
        self.machine = machine
        self.states = states
        self.commands = commands
        self.writer = writer
        self.blackbox = blackbox
        self.chords = chords
        self.on_event = on_event
        if states.joint_names == tuple(machine.joint_names):
            self.state = states.reader_state(has_imu=has_imu)  # a PackedState's: read_into is one copy
        else:
            self.state = RobotState.allocate(machine.joint_names, has_imu=has_imu)
        """The tick's own copy of the latest state."""
        self._packed = states.reader if states.reader is not None and states.reader.state is self.state else None
        self._cmd_rows = CommandRows((5, len(machine.joint_names)))
        self.requests: queue.SimpleQueue[Request] = queue.SimpleQueue()
        self.velocity = np.zeros(3)
        """Commanded base velocity (vx m/s, vy m/s, yaw rate rad/s) given to policies that read velocity_command."""
        self.tick = 0
        self.safety_events: list[SafetyEvent] = []
        self.transitions: list[Transition] = []
        self._last_trigger = Trigger.NONE
        self._startup = startup
        self._auto_run = startup == "run"
        self.row_kernel = kernels.AVAILABLE
        """Write RUN rows of the blackbox with kernels.blackbox_row (False: numpy; the tests compare the two)."""
        self.expired_requests = 0
        """Requests dropped unrun: their sender had given up (timed out) before the tick reached them."""
        self.extra_handlers: dict[str, Callable[[Request, float], None]] = {}
        """Request ops handled by the daemon (load-policy swap, quit…): op → handler(request, now)."""
        self.monitors = monitors or LoopMonitors(safety.config, tuple(machine.joint_names), self.period_s)
        """The loop triggers (writer heartbeat, overrun rate, frozen encoder), checked every tick after the layer's."""

    # -- requests --------------------------------------------------------------------------------------------------

    def submit(self, request: Request) -> Request:
        """Queue a request for the next tick (thread-safe); wait on ``request.done``."""
        self.requests.put(request)
        return request

    def _transition(self, op: str, now: float, *, cause: str, reason: str = "") -> Transition | None:
        """Apply a transition request and its side effects. Raises TransitionRefused."""
        machine, state = self.machine, self.state
        source = machine.mode
        if op == "run" and self.runtime is None:
            raise TransitionRefused("run: no policy loaded (`ctl load-policy PATH` in DAMP)")
        machine.policy_ready = self.runtime is not None
        target = machine.check(op, now)
        if target is Mode.RUN and source is not Mode.RUN:
            # Warm the observation history with the current state before the first policy command counts.
            self.runtime.reset(state)
        transition = machine.request(op, now, state.q, cause=cause, reason=reason)
        if transition is not None:
            if target is Mode.STAND and source in (Mode.PASSIVE, Mode.DAMP):
                self.safety.reset(state)  # arming: the rate limit starts from the measured pose
                self.monitors.reset()
            self._record(transition)
        return transition

    def _force(self, target: Mode, now: float, *, op: str, cause: str, reason: str) -> Transition | None:
        transition = self.machine.force(target, now, op=op, cause=cause, reason=reason)
        if transition is not None:
            self._record(transition)
        return transition

    def _record(self, transition: Transition) -> None:
        self.transitions.append(transition)
        self.on_event("transition", transition.as_dict())

    def _handle_requests(self, now: float) -> None:
        while not self.requests.empty():
            try:
                request = self.requests.get_nowait()
            except queue.Empty:
                return
            if not request.take(time.monotonic()):
                self.expired_requests += 1
                continue
            try:
                handler = self.extra_handlers.get(request.op)
                if handler is not None:
                    handler(request, now)
                    continue
                if request.op == "set_velocity":
                    np.copyto(self.velocity, request.args["velocity"])
                    request.reply(ok=True, velocity=self.velocity.tolist())
                    continue
                reason = str(request.args.get("reason", ""))
                transition = self._transition(request.op, now, cause=request.cause, reason=reason)
                request.reply(ok=True, state=self.machine.mode.name, changed=transition is not None)
            except TransitionRefused as exc:
                request.reply(ok=False, error=str(exc), state=self.machine.mode.name)
            except Exception as exc:  # a bad request must not stop the loop
                request.reply(ok=False, error=f"{type(exc).__name__}: {exc}", state=self.machine.mode.name)

    # -- the tick --------------------------------------------------------------------------------------------------

    def __call__(self, now: float, lateness: float) -> None:
        clock = time.perf_counter
        t_start = clock()
        state, machine = self.state, self.machine
        states = self.states
        states.read_into(state)
        if not self.requests.empty():
            self._handle_requests(now)
        if self._startup is not None:
            self._startup_step(now)
        writer = self.writer
        if writer is not None:
            if writer.watchdog_tripped:
                self._force(Mode.DAMP, now, op="damp", cause="watchdog", reason=writer.watchdog_reason)
            elif writer.write_failing and machine.mode in (Mode.STAND, Mode.RUN):
                reason = f"the backend refused {writer.consecutive_write_failures} writes in a row"
                self._force(Mode.DAMP, now, op="damp", cause="watchdog", reason=reason)
                self.on_event("error", {"time": now, "reason": reason})
        chords = self.chords
        if chords is not None:
            op = chords.update(state.wireless_remote)
            if op is not None:
                self._remote(op, now)

        # Policy (RUN only): the observation history was warmed by runtime.reset when RUN was entered.
        runtime = self.runtime
        obs = action = policy_cmd = None
        t_obs = t_inf = 0.0
        if machine.mode is Mode.RUN:
            policy_cmd = runtime.step(state, self.velocity)
            obs, action = runtime.obs, runtime.raw_action
            timings = runtime.timings
            t_obs, t_inf = timings.obs_s, timings.inference_s + timings.decode_s
        t_policy = clock()

        # Safety: every tick, every mode; a trigger acts in this same tick. In RUN after the hand-over, with no
        # trigger on, the state machine will pass the policy's command through unchanged if nothing fires: the check
        # and the filter of that command are then one call (check_and_filter; its verdict is check()'s, and its
        # command filter()'s when the verdict is ok, None otherwise).
        safety = self.safety
        filtered = None
        if policy_cmd is not None and self._last_trigger is Trigger.NONE and machine.handed_over(now):
            packed = self._packed
            buffer = packed.buffer if packed is not None and states.read_packed else None
            verdict = safety.check_and_filter(state, obs, action, policy_cmd, now=now, packed=buffer)
            filtered = safety.filtered
        else:
            verdict = safety.check(state, obs, action, now=now)
        loop_verdict = self.monitors.check(state, now, writer.heartbeat if writer is not None else math.nan)
        if not loop_verdict.ok and (
            verdict.ok or loop_verdict.action > verdict.action or loop_verdict.trigger is Trigger.WRITER
        ):
            # A wedged writer explains the stale states that come with it: it is the reason reported.
            verdict, filtered = loop_verdict, None
        trigger = verdict.trigger
        if trigger is not self._last_trigger:
            self._last_trigger = trigger
            if not verdict.ok:
                self._safety_event(verdict, now)
        elif not verdict.ok and verdict.action is SafetyAction.ESTOP and machine.mode is not Mode.ESTOP:
            self._force(Mode.ESTOP, now, op="estop", cause="safety", reason=verdict.reason)
        elif not verdict.ok and machine.mode in (Mode.STAND, Mode.RUN):
            # A trigger that stays on (e.g. a fall) and someone re-armed meanwhile: damp again.
            self._force(Mode.DAMP, now, op="damp", cause="safety", reason=verdict.reason)

        mode = machine.mode
        if filtered is not None and mode is Mode.RUN:
            cmd = filtered  # what machine.command(now, policy_cmd) and safety.filter would have given
            machine.note_sent(cmd)
        else:
            if mode is not Mode.RUN:
                policy_cmd = None
            cmd = machine.command(now, policy_cmd)
            if mode is Mode.STAND or mode is Mode.RUN:
                cmd = safety.filter(cmd, state)
                machine.note_sent(cmd)
        t_safety = clock()

        self.commands.publish(cmd, _KIND_OF_MODE[mode], self.tick, now)
        self.monitors.note_command(cmd)
        if writer is not None and writer.watchdog_tripped and (mode is Mode.DAMP or mode is Mode.ESTOP):
            writer.acknowledge()  # the loop is back and sends damping itself

        bb = self.blackbox
        i = bb.next_row()
        block = self._cmd_rows(cmd)
        packed = self._packed
        ref_frame = runtime.tick - 1 if obs is not None and runtime.motion is not None else -1
        seq = state.seq
        if (
            self.row_kernel
            and obs is not None
            and block is not None
            and packed is not None
            and states.read_packed
            and type(seq) is int
            and type(now) is float
            and type(lateness) is float
            and bb.obs.shape[1] == obs.shape[1]
        ):
            # The whole row in one compiled call (RUN; the types it was compiled for). t_tick: the tick up to here.
            kernels.blackbox_row(bb.scalars, i, now, self.tick, _INT[mode], seq, now - state.timestamp,
                                 0 if trigger is _NO_TRIGGER else _TRIGGER_CODE[trigger], _INT[verdict.action],
                                 lateness, t_obs, t_inf, t_safety - t_policy, clock() - t_start,
                                 lateness > self.period_s, ref_frame, bb.wide, packed.buffer, block, bb.obs, obs,
                                 bb.action, action)  # fmt: skip
        else:
            self._record_arrays(i, cmd, block, obs, action)
            # The row's scalars in one write, in telemetry.SCALAR_FIELDS order. t_tick: the tick up to here.
            bb.scalars[i] = (
                now,
                self.tick,
                mode,
                seq,
                now - state.timestamp,
                0 if trigger is _NO_TRIGGER else _TRIGGER_CODE[trigger],  # (an Enum's hash is Python code)
                verdict.action,
                lateness,
                t_obs,
                t_inf,
                t_safety - t_policy,
                clock() - t_start,
                lateness > self.period_s,  # woke up after the next deadline had already passed
                ref_frame,
            )
        bb.commit()
        self.tick += 1
        # Overran: this tick ends after the next deadline (wake-up lateness + its own duration > one period).
        self.monitors.note_tick(lateness + (clock() - t_start) > self.period_s)

    def _record_arrays(
        self, i: int, cmd: JointCommand, block: np.ndarray | None, obs: np.ndarray | None, action: np.ndarray | None
    ) -> None:
        """Fill the array columns of blackbox row ``i`` (not committed); ``block``: ``cmd``'s (5, n) rows or None."""
        bb, state = self.blackbox, self.state
        packed = self._packed
        if packed is not None and self.states.read_packed:  # checked intact by this tick's read_into
            bb.state_rows[i] = packed.state_columns  # q, dq, imu_quat, imu_gyro in one copy
        else:
            np.copyto(bb.q[i], state.q)
            np.copyto(bb.dq[i], state.dq)
            np.copyto(bb.imu_quat[i], state.imu_quat)
            np.copyto(bb.imu_gyro[i], state.imu_gyro)
        if obs is not None and bb.obs.shape[1] == obs.shape[1]:
            bb.obs[i] = obs  # (1, D) into a (D,) row: numpy drops the leading 1
            bb.action[i] = action
        else:
            bb.obs[i].fill(np.nan)
            bb.action[i].fill(np.nan)
        if block is not None:
            bb.cmd_rows[i] = block  # the five command fields in one copy
        else:
            np.copyto(bb.cmd_q[i], cmd.q)
            np.copyto(bb.cmd_dq[i], cmd.dq)
            np.copyto(bb.cmd_kp[i], cmd.kp)
            np.copyto(bb.cmd_kd[i], cmd.kd)
            np.copyto(bb.cmd_tau[i], cmd.tau)

    def _safety_event(self, verdict, now: float) -> None:
        machine = self.machine
        mode = machine.mode
        acted = "none"
        if verdict.action is SafetyAction.ESTOP:
            if self._force(Mode.ESTOP, now, op="estop", cause="safety", reason=verdict.reason) is not None:
                acted = "ESTOP"
        elif (
            mode in (Mode.STAND, Mode.RUN)
            and self._force(Mode.DAMP, now, op="damp", cause="safety", reason=verdict.reason) is not None
        ):
            acted = "DAMP"
        event = SafetyEvent(now, verdict.trigger.value, verdict.action.name, verdict.reason, mode.name, acted)
        self.safety_events.append(event)
        self.on_event("safety", event.as_dict())

    def _remote(self, op: str, now: float) -> None:
        try:
            self._transition(op, now, cause="remote")
        except TransitionRefused as exc:
            self.on_event("refused", {"time": now, "cause": "remote", "op": op, "reason": str(exc)})

    def _startup_step(self, now: float) -> None:
        """The startup sequence: the first tick asks for the configured mode; ``run`` waits for STAND to finish."""
        machine = self.machine
        if self._startup == "passive":
            self._startup = None
            return
        if self._startup in ("damp", "stand"):
            op, self._startup = self._startup, None
            self._try(op, now, "startup")
            return
        # run: stand first, then run as soon as the blend is complete (only while nobody changed the mode).
        if machine.mode is Mode.PASSIVE or machine.mode is Mode.DAMP:
            if self._auto_run and self.tick == 0:
                self._try("stand", now, "startup")
            else:
                self._startup = None  # someone (or a safety trigger) took the robot out of the sequence
        elif machine.mode is Mode.STAND and machine.stand_complete(now):
            self._startup = None
            self._try("run", now, "startup")
        elif machine.mode is not Mode.STAND:
            self._startup = None

    def _try(self, op: str, now: float, cause: str) -> None:
        try:
            self._transition(op, now, cause=cause)
        except TransitionRefused as exc:
            self.on_event("refused", {"time": now, "cause": cause, "op": op, "reason": str(exc)})
