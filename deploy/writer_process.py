"""The command writer in its own process: the 500 Hz write/read cycle outside the policy process's interpreter lock.

With ``loop.writer_process: true`` the daemon forks a child once the backend is built (not configured) and the
policy is loaded. The child configures and activates the backend, locks its memory, takes SCHED_FIFO where
permitted and runs the same ``CommandWriter`` cycle as the thread version. The two processes share one anonymous
``MAP_SHARED`` mapping (inherited by the fork, nothing to name or unlink):

=================  ===========================================================================================
section            what, written by
=================  ===========================================================================================
``ctl`` int64      versions, flags (shutdown, stop, acknowledge count), the writer's counters — both
``f64``            heartbeat, the command's publication time, the state's scalars — both
``cmd``            the latest command (5, n) q, dq, kp, kd, τ — the policy process
``sent``           the command last handed to ``backend.write`` (5, n) — the writer
``state``          the latest state, a ``PackedState`` buffer — the writer
``text``           the watchdog's reason, the realtime note, the backend's lifecycle and health (JSON) — the writer
``ring``           the writer's timing ring (``WriterLog`` columns and its row count) — the writer
=================  ===========================================================================================

Each direction has a process-shared lock (a POSIX semaphore, a full memory barrier on every architecture). The
writer process never waits on one: it tries to take it and, when the policy process holds it (a thread of the
policy process may be holding its interpreter lock for 50 ms in the middle of a publication), it re-sends the
command it already has and publishes the state at its next cycle. A stalled, busy or dead policy process therefore
changes nothing in the writer's timing: no new command for K periods and the watchdog decays to damping, as in
the thread version; the parent process gone (SIGKILL, OOM) and the writer damps for ``ORPHAN_DAMPING_S``, closes
the backend (its deactivate sends damping again) and exits.

Fault injection on a simulated device lives in the child after the fork: tests that flip ``device.faults`` from
the parent use the thread version (the default).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import logging
import math
import mmap
import multiprocessing
import os
import signal
import time
from typing import Any

import numpy as np

from g1stack.deploy.config import LoopConfig, RealtimeConfig
from g1stack.deploy.loop import (
    CommandMailbox,
    CommandWriter,
    PackedState,
    Periodic,
    StateMailbox,
    copy_command,
    copy_state,
)
from g1stack.deploy.telemetry import CommandKind, WriterLog
from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.types import JointCommand, RobotState

log = logging.getLogger(__name__)

ORPHAN_DAMPING_S = 2.0
"""How long the writer keeps damping after the policy process vanished, before it closes the backend and exits, s."""

# ctl (int64) slots
_STATE_VERSION, _CMD_VERSION, _SHUTDOWN, _STOP, _ACK, _CYCLES, _OVERRUNS, _REBASES = range(8)
_TRIPS, _WRITE_FAILURES, _CONSECUTIVE, _TRIPPED, _LAST_KIND, _CMD_KIND, _CMD_TICK, _RING_COUNT = range(8, 16)
_ALIVE, _PROBE, _PARENT, _SKIPPED_STATE, _SKIPPED_CMD, _READY, _HEALTH_VERSION = range(16, 23)
_CTL = 24
# f64 slots
_HEARTBEAT, _PUBLISHED, _S_TIME, _S_SEQ, _S_TICK, _S_HEALTHY, _FIRST_DAMP, _S_HAS_IMU = range(8)
_F64 = 8
_TEXT_REASON, _TEXT_NOTE, _TEXT_LIFECYCLE, _TEXT_HEALTH = (0, 256), (256, 512), (512, 544), (544, 4096)


def lock_memory() -> str:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)`` for the calling process: a page fault never stalls the writer. Returns
    one line saying what happened (needs CAP_IPC_LOCK or a memlock limit; docs/deploy/robot_setup.md)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError as exc:
        return f"mlockall unavailable ({exc})"
    mcl_current, mcl_future = 1, 2  # <sys/mman.h> on Linux
    if libc.mlockall(mcl_current | mcl_future) == 0:
        return "memory locked (mlockall)"
    err = ctypes.get_errno()
    return f"mlockall NOT permitted ({os.strerror(err)}; needs CAP_IPC_LOCK or a memlock limit): memory not locked"


class SharedBlock:
    """The mapping and its numpy views (layout in the module docstring), for ``n`` joints and a ring of ``rows``."""

    def __init__(self, n: int, rows: int) -> None:
        self.n, self.rows = n, rows
        sizes = [
            ("ctl", _CTL * 8), ("f64", _F64 * 8), ("cmd", 5 * n * 8), ("sent", 5 * n * 8),
            ("state", PackedState.nbytes(n)), ("text", _TEXT_HEALTH[1]),
            ("w_t", rows * 8), ("w_tick", rows * 8), ("w_late", rows * 4), ("w_read", rows * 4),
            ("w_write", rows * 4), ("w_kind", rows),
        ]  # fmt: skip
        offsets, total = {}, 0
        for name, size in sizes:
            offsets[name] = total
            total += (size + 7) // 8 * 8  # every section 8-byte aligned
        self.map = mmap.mmap(-1, total)  # anonymous, MAP_SHARED: the forked child sees the same pages
        raw = np.frombuffer(self.map, dtype=np.uint8)

        def view(name: str, dtype: type[np.generic], shape: tuple[int, ...]) -> np.ndarray:
            count = int(np.prod(shape))
            section = raw[offsets[name] : offsets[name] + count * np.dtype(dtype).itemsize]
            return section.view(dtype).reshape(shape)

        self.ctl = view("ctl", np.int64, (_CTL,))
        self.f64 = view("f64", np.float64, (_F64,))
        self.cmd = view("cmd", np.float64, (5, n))
        self.sent = view("sent", np.float64, (5, n))
        self.state = view("state", np.uint8, (PackedState.nbytes(n),))
        self.text = view("text", np.uint8, (_TEXT_HEALTH[1],))
        self.ring = {
            "w_t": view("w_t", np.float64, (rows,)), "w_tick": view("w_tick", np.int64, (rows,)),
            "w_late": view("w_late", np.float32, (rows,)), "w_read": view("w_read", np.float32, (rows,)),
            "w_write": view("w_write", np.float32, (rows,)), "w_kind": view("w_kind", np.int8, (rows,)),
        }  # fmt: skip
        self.f64[_HEARTBEAT] = -math.inf
        self.f64[_PUBLISHED] = -math.inf
        self.f64[_FIRST_DAMP] = math.inf
        self.ctl[_LAST_KIND] = self.ctl[_CMD_KIND] = int(CommandKind.NONE)
        ctx = multiprocessing.get_context("fork")
        self.state_lock = ctx.Lock()
        self.cmd_lock = ctx.Lock()

    def put_text(self, where: tuple[int, int], text: str) -> None:
        data = text.encode("utf-8", "replace")[: where[1] - where[0] - 1]
        self.text[where[0] : where[0] + len(data)] = np.frombuffer(data, dtype=np.uint8)
        self.text[where[0] + len(data)] = 0

    def get_text(self, where: tuple[int, int]) -> str:
        chunk = self.text[where[0] : where[1]].tobytes()
        return chunk.split(b"\0", 1)[0].decode("utf-8", "replace")


# -- mailboxes over the shared block -------------------------------------------------------------------------------


class SharedStateMailbox(StateMailbox):
    """``StateMailbox`` whose latest state lives in the shared block: the writer process publishes (never waiting:
    a busy lock skips this cycle's state), the policy process reads."""

    def __init__(self, block: SharedBlock, joint_names: tuple[str, ...], *, has_imu: bool) -> None:
        super().__init__(joint_names, has_imu=has_imu)
        self._block = block
        self._packed = PackedState(joint_names, has_imu=has_imu, buffer=block.state)
        self._state = self._packed.state
        # A process-shared lock and flag where StateMailbox (deploy.loop) declares threading's: the same methods.
        self._lock = block.state_lock  # type: ignore[assignment]
        self.fresh = _SharedFlag(block, _READY)  # type: ignore[assignment]

    @property
    def version(self) -> int:
        return int(self._block.ctl[_STATE_VERSION])

    @version.setter
    def version(self, value: int) -> None:  # StateMailbox.__init__ sets it to 0
        if hasattr(self, "_block"):
            self._block.ctl[_STATE_VERSION] = value

    def publish(self, state: RobotState, data_time: float) -> None:
        block = self._block
        if not self._lock.acquire(False):
            block.ctl[_SKIPPED_STATE] += 1
            return
        try:
            copy_state(self._state, state)
            f = block.f64
            f[_S_TIME], f[_S_SEQ], f[_S_TICK] = data_time, state.seq, state.device_tick
            f[_S_HEALTHY], f[_S_HAS_IMU] = float(state.healthy), float(state.has_imu)
            block.ctl[_STATE_VERSION] += 1
        finally:
            self._lock.release()
        if state.healthy:
            block.ctl[_READY] = 1

    def read_into(self, out: RobotState) -> int:
        reader, block = self._reader, self._block
        if not self._lock.acquire(True, 0.05):
            return int(block.ctl[_STATE_VERSION])  # out keeps the previous state: the stale trigger's to judge
        try:
            version = int(block.ctl[_STATE_VERSION])
            if version:
                f = block.f64
                if reader is not None and out is reader.state and reader.intact():
                    reader.buffer[...] = self._packed.buffer
                    self.read_packed = True
                else:
                    copy_state(out, self._state)
                    self.read_packed = False
                out.timestamp, out.seq, out.device_tick = float(f[_S_TIME]), int(f[_S_SEQ]), int(f[_S_TICK])
                out.healthy, out.has_imu = bool(f[_S_HEALTHY]), bool(f[_S_HAS_IMU])
            return version
        finally:
            self._lock.release()


class SharedCommandMailbox(CommandMailbox):
    """``CommandMailbox`` in the shared block: the policy process publishes, the writer process reads without ever
    waiting (a busy lock: the command it already has, re-sent)."""

    def __init__(self, block: SharedBlock, joint_names: tuple[str, ...]) -> None:
        super().__init__(joint_names)
        self._shared = block
        self._block = block.cmd
        self._cmd = JointCommand(tuple(joint_names), *self._block)
        self._lock = block.cmd_lock  # type: ignore[assignment]
        self._last = (CommandKind.NONE, -1, -math.inf)

    def publish(self, cmd: JointCommand, kind: CommandKind, tick: int, now: float) -> None:
        block = self._rows(cmd)
        shared = self._shared
        with self._lock:
            if block is not None:
                self._block[...] = block
            else:
                copy_command(self._cmd, cmd)
            shared.ctl[_CMD_KIND], shared.ctl[_CMD_TICK] = int(kind), tick
            shared.f64[_PUBLISHED] = now
            shared.ctl[_CMD_VERSION] += 1

    def read_into(self, out: JointCommand) -> tuple[CommandKind, int, float]:
        if not self._lock.acquire(False):
            self._shared.ctl[_SKIPPED_CMD] += 1
            return self._last  # ``out`` still holds the command read last time
        try:
            copy_command(out, self._cmd)
            shared = self._shared
            self._last = (CommandKind(int(shared.ctl[_CMD_KIND])), int(shared.ctl[_CMD_TICK]),
                          float(shared.f64[_PUBLISHED]))  # fmt: skip
        finally:
            self._lock.release()
        return self._last

    @property
    def published_at(self) -> float:
        return float(self._shared.f64[_PUBLISHED]) if hasattr(self, "_shared") else -math.inf

    @published_at.setter
    def published_at(self, value: float) -> None:
        pass  # CommandMailbox.__init__ sets it; the shared value is the truth


class SharedWriterLog(WriterLog):
    """``WriterLog`` whose columns and row count live in the shared block (written by the writer process, read by
    status, dumps and the journal in the policy process)."""

    def __init__(self, block: SharedBlock) -> None:
        self._shared = block
        super().__init__(block.rows)
        for name, array in block.ring.items():
            array[...] = self._arrays[name]  # the initial fill values
            self._view(name, array)

    @property
    def count(self) -> int:
        return int(self._shared.ctl[_RING_COUNT])

    @count.setter
    def count(self, value: int) -> None:
        self._shared.ctl[_RING_COUNT] = value


class _SharedFlag:
    """``threading.Event``'s ``is_set``/``wait`` over a shared int64 slot (polled: waited on at start only)."""

    def __init__(self, block: SharedBlock, slot: int) -> None:
        self._block, self._slot = block, slot

    def is_set(self) -> bool:
        return bool(self._block.ctl[self._slot])

    def set(self) -> None:
        self._block.ctl[self._slot] = 1

    def wait(self, timeout: float | None = None) -> bool:
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        while not self.is_set():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
        return True


# -- the parent's view of the writer -------------------------------------------------------------------------------


class WriterProxy:
    """What the policy tick and the daemon use of a ``CommandWriter``, read from (and written to) the shared block."""

    WRITE_FAILURES_TO_REPORT = CommandWriter.WRITE_FAILURES_TO_REPORT

    def __init__(self, block: SharedBlock, commands: SharedCommandMailbox, joint_names: tuple[str, ...]) -> None:
        self._block = block
        self.commands = commands
        self._sent = JointCommand(tuple(joint_names), *block.sent)

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self._block.ctl[_TRIPPED])

    @property
    def watchdog_trips(self) -> int:
        return int(self._block.ctl[_TRIPS])

    @property
    def write_failures(self) -> int:
        return int(self._block.ctl[_WRITE_FAILURES])

    @property
    def consecutive_write_failures(self) -> int:
        return int(self._block.ctl[_CONSECUTIVE])

    @property
    def heartbeat(self) -> float:
        return float(self._block.f64[_HEARTBEAT])

    @property
    def first_damping_time(self) -> float:
        return float(self._block.f64[_FIRST_DAMP])

    @property
    def skipped_states(self) -> int:
        return int(self._block.ctl[_SKIPPED_STATE])

    @property
    def skipped_commands(self) -> int:
        return int(self._block.ctl[_SKIPPED_CMD])

    @property
    def watchdog_reason(self) -> str:
        return self._block.get_text(_TEXT_REASON)

    @property
    def write_failing(self) -> bool:
        return self.consecutive_write_failures >= self.WRITE_FAILURES_TO_REPORT

    @property
    def last_kind(self) -> CommandKind:
        return CommandKind(int(self._block.ctl[_LAST_KIND]))

    @property
    def last_sent(self) -> JointCommand:
        return self._sent.copy()

    @property
    def shutdown(self) -> bool:
        return bool(self._block.ctl[_SHUTDOWN])

    @shutdown.setter
    def shutdown(self, value: bool) -> None:
        self._block.ctl[_SHUTDOWN] = int(bool(value))

    def acknowledge(self) -> None:
        self._block.ctl[_ACK] += 1

    def arm_damping_probe(self) -> None:
        self._block.f64[_FIRST_DAMP] = math.inf
        self._block.ctl[_PROBE] = 1

    def send_damping_once(self) -> bool:
        """The backend is in the writer process: ask it for damping (False: it is not running to do so)."""
        self.shutdown = True
        return bool(self._block.ctl[_ALIVE])

    def health(self) -> dict[str, Any]:
        text = self._block.get_text(_TEXT_HEALTH)
        try:
            return json.loads(text) if text else {}
        except json.JSONDecodeError:
            return {}

    @property
    def lifecycle(self) -> str:
        return self._block.get_text(_TEXT_LIFECYCLE)


class WriterProcess:
    """The forked writer: ``start()`` it after the backend is built; ``stop()`` ends it (the backend closed there).

    Exposes the ``Periodic`` attributes the daemon reads (``ticks``, ``overruns``, ``rebases``, ``is_alive``,
    ``realtime_note``, ``stop``).
    """

    def __init__(
        self,
        backend: HardwareBackend,
        *,
        damping: JointCommand,
        policy_period_s: float,
        loop: LoopConfig,
        realtime: RealtimeConfig,
        log_rows: int,
    ) -> None:
        names = backend.joint_names
        self.block = SharedBlock(len(names), log_rows)
        self.states = SharedStateMailbox(self.block, names, has_imu=backend.state.has_imu)
        self.commands = SharedCommandMailbox(self.block, names)
        self.writer_log = SharedWriterLog(self.block)
        self.proxy = WriterProxy(self.block, self.commands, names)
        self._backend = backend
        self._damping = damping.copy()
        self._period_s = float(policy_period_s)
        self._loop = loop
        self._realtime = realtime
        self._process: multiprocessing.process.BaseProcess | None = None

    # Periodic's interface
    ticks = property(lambda self: int(self.block.ctl[_CYCLES]))
    overruns = property(lambda self: int(self.block.ctl[_OVERRUNS]))
    rebases = property(lambda self: int(self.block.ctl[_REBASES]))

    @property
    def realtime_note(self) -> str:
        return self.block.get_text(_TEXT_NOTE)

    def is_alive(self) -> bool:
        return self._process is not None and self._process.is_alive() and bool(self.block.ctl[_ALIVE])

    def start(self) -> WriterProcess:
        self.block.ctl[_PARENT] = os.getpid()
        ctx = multiprocessing.get_context("fork")
        self._process = ctx.Process(target=self._child, name="deploy-writer", daemon=True)
        self._process.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self.block.ctl[_STOP] = 1
        process = self._process
        if process is not None and process.pid != os.getpid():
            process.join(timeout + 3.0)  # the child damps and closes the backend first
            if process.is_alive():
                log.error("the writer process did not stop in time: killing it")
                process.kill()
                process.join(1.0)

    # -- the child -----------------------------------------------------------------------------------------------

    def _child(self) -> None:
        block = self.block
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it tells us to stop
        signal.signal(signal.SIGTERM, lambda *_: block.ctl.__setitem__(_STOP, 1))
        # The parent's logging threads did not come with the fork: log to stderr, never to its queue.
        logging.getLogger("g1stack").handlers.clear()
        notes = [lock_memory() if self._realtime.enabled else "memory not locked (realtime.enabled is false)"]
        backend = self._backend
        code = 0
        loop = None
        try:
            backend.configure()
            backend.activate()
            block.put_text(_TEXT_LIFECYCLE, backend.lifecycle.value)
            writer = CommandWriter(
                backend, self.commands, self.states, damping=self._damping, policy_period_s=self._period_s,
                missed_deadlines=self._loop.missed_deadlines_to_damp, decay_s=self._loop.decay_s,
                log_ring=self.writer_log, policy_alive=self._parent_alive,
            )  # fmt: skip
            exporter = _Exporter(block, writer, backend)
            loop = Periodic(
                "deploy-writer", 1.0 / self._loop.writer_rate_hz, exporter,
                rebase_after_periods=self._loop.rebase_after_periods, realtime=self._realtime,
                priority=self._realtime.writer_priority,
            )  # fmt: skip
            exporter.loop = loop
            block.ctl[_ALIVE] = 1
            loop.start()
            while not loop.realtime_note and loop.is_alive():
                time.sleep(0.001)
            block.put_text(_TEXT_NOTE, f"{loop.realtime_note}; {notes[0]}; own process (pid {os.getpid()})")
            orphaned_at = math.inf
            while loop.is_alive() and not block.ctl[_STOP]:
                if not self._parent_alive():
                    orphaned_at = min(orphaned_at, time.monotonic())
                    if time.monotonic() - orphaned_at > ORPHAN_DAMPING_S:
                        break
                time.sleep(0.02)
            if loop.error is not None:
                code = 1
            writer.shutdown = True  # damping until the backend is closed
            time.sleep(3.0 / self._loop.writer_rate_hz)
        except BaseException as exc:
            code = 1
            with contextlib.suppress(Exception):
                os.write(2, f"deploy-writer process failed: {type(exc).__name__}: {exc}\n".encode())
        finally:
            if loop is not None:
                loop.stop()
            block.ctl[_ALIVE] = 0
            with contextlib.suppress(Exception):
                backend.close()  # deactivate sends damping once more
            block.put_text(_TEXT_LIFECYCLE, backend.lifecycle.value)
            os._exit(code)

    def _parent_alive(self) -> bool:
        return os.getppid() == int(self.block.ctl[_PARENT])


class _Exporter:
    """The child's Periodic callable: one writer cycle, then its figures into the shared block (~3 µs)."""

    def __init__(self, block: SharedBlock, writer: CommandWriter, backend: HardwareBackend) -> None:
        self.block, self.writer, self.backend = block, writer, backend
        self.loop: Periodic | None = None
        self._ack = 0
        self._reason = ""
        self._cycle = 0

    def __call__(self, now: float, lateness: float) -> None:
        block, writer = self.block, self.writer
        ctl = block.ctl
        if ctl[_SHUTDOWN]:
            writer.shutdown = True
        if ctl[_ACK] != self._ack:
            self._ack = int(ctl[_ACK])
            writer.acknowledge()
        if ctl[_PROBE]:
            ctl[_PROBE] = 0
            writer.arm_damping_probe()
        writer.cycle(now, lateness)
        loop = self.loop
        ctl[_CYCLES] = loop.ticks + 1 if loop is not None else 0
        if loop is not None:
            ctl[_OVERRUNS], ctl[_REBASES] = loop.overruns, loop.rebases
        ctl[_TRIPS], ctl[_WRITE_FAILURES] = writer.watchdog_trips, writer.write_failures
        ctl[_CONSECUTIVE], ctl[_TRIPPED] = writer.consecutive_write_failures, writer.watchdog_tripped
        ctl[_LAST_KIND] = writer.last_kind
        block.sent[0], block.sent[1], block.sent[2] = writer.last_sent.q, writer.last_sent.dq, writer.last_sent.kp
        block.sent[3], block.sent[4] = writer.last_sent.kd, writer.last_sent.tau
        block.f64[_FIRST_DAMP] = writer.first_damping_time
        if writer.watchdog_reason is not self._reason:
            self._reason = writer.watchdog_reason
            block.put_text(_TEXT_REASON, self._reason)
        self._cycle += 1
        if self._cycle % 250 == 0:  # twice a second at 500 Hz: the health counters for status
            block.put_text(_TEXT_HEALTH, json.dumps(self.backend.health.as_dict(), default=str))
        block.f64[_HEARTBEAT] = writer.heartbeat  # last: the cycle is complete


def fork_safe(backend: HardwareBackend) -> bool:
    """True when ``backend`` can be driven from a forked child: it has not been configured (nothing open yet)."""
    return backend.lifecycle.value == "unconfigured"
