"""The Daemon: it assembles, starts in order, watches and stops the backend, policy, safety, loops and telemetry.

Start-up order matters on a robot that is already standing (the simulator starts every run standing):

1. session folder, session log, resolved configuration (``config.yaml``);
2. the backend is *built* (not configured), so its joints and the inputs it provides are known;
3. the policy is loaded and checked against them, the safety layer and the state machine are built, a full
   garbage collection runs and ``gc.freeze()`` — everything slow happens before the motors are reachable;
4. the backend is configured and activated; the writer starts at once (zero torque until the policy loop publishes)
   and the policy loop starts as soon as the first fresh state arrived;
5. the control API and the keyboard start.

Every exit path ends in the damping command: ``stop()`` (signals SIGINT/SIGTERM, ``ctl``/keyboard quit, a duration)
forces DAMP, lets the writer send damping for ``shutdown_damping_s``, stops the loops and closes the backend, whose
deactivate sends damping once more (docs/hw/README.md). An exception in the policy loop forces damping from its
error handler and stops the daemon; a dead policy thread is caught by the writer (damping at once); an exception in
the writer sends one damping command from its error handler and stops the daemon; an exception in start-up closes
the backend (damping) before it propagates. Only SIGKILL and power loss escape — hence the robot's own behaviour on
a lost command stream matters (docs/deploy/robot_setup.md).
"""

from __future__ import annotations

import gc
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.contract.errors import ContractMismatch
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.deploy.admission import check_inference_time
from g1stack.deploy.config import DeployConfig
from g1stack.deploy.control_api import ControlServer, default_socket_path
from g1stack.deploy.daemon import ops, reports
from g1stack.deploy.daemon.building import build_backend, load_policy, timing_text
from g1stack.deploy.daemon.errors import DaemonError
from g1stack.deploy.daemon.session import default_session_dir, prepare_session_dir
from g1stack.deploy.daemon.standing import DEFAULT_CONTROL_DT, stand_pose
from g1stack.deploy.inputs import KeyboardInput, RemoteChords
from g1stack.deploy.journal import JOURNAL_DIR, BlackboxJournal
from g1stack.deploy.loop import (
    CommandMailbox,
    CommandWriter,
    CommandWriterLike,
    Periodic,
    PeriodicLike,
    PolicyTick,
    Request,
    StateMailbox,
)
from g1stack.deploy.safety import SafetyLayer
from g1stack.deploy.state_machine import Mode, StateMachine
from g1stack.deploy.telemetry import Blackbox, CommandKind, SessionLog, TelemetryWorker, WriterLog
from g1stack.deploy.writer_process import WriterProcess, fork_safe, lock_memory
from g1stack.hw_drivers.base import HardwareBackend, Lifecycle
from g1stack.hw_drivers.types import HardwareError

if TYPE_CHECKING:
    from g1stack.deploy.policy_runtime import PolicyRuntime
    from g1stack.hw_drivers.simulated.pair import SimPair

log = logging.getLogger("g1stack.deploy.daemon")  # the package's name, as before it was a package (session logs)

_SignalHandler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None
"""What ``signal.signal`` returns and takes back: the previous handler of a signal."""


class Daemon:
    """One run of the deploy daemon. ``start()``, then ``wait()`` (or ``run()`` for both), ``stop()``/``shutdown()``.

    Args:
        config: the resolved DeployConfig.
        session_dir: where the session outputs go (default: ``<telemetry.session_root>/<stamp>-<name>``).
        backend: a built (not configured) backend to drive instead of the one the config names (tests).
        runtime: a loaded policy runtime (or any object with its interface) instead of the config's policy.
        console_log: also print the session log on stderr.
    """

    def __init__(
        self,
        config: DeployConfig,
        *,
        session_dir: str | os.PathLike[str] | None = None,
        backend: HardwareBackend | None = None,
        runtime: PolicyRuntime | None = None,
        console_log: bool = True,
    ) -> None:
        self.config = config
        if session_dir is None:
            session_dir = default_session_dir(config)
        self.session_dir = Path(session_dir).resolve()
        self.console_log = console_log
        self.robot = g1_robot_spec(config.robot)
        self.backend: HardwareBackend | None = backend
        self.pair: SimPair | None = None
        self.runtime = runtime
        self.events: list[dict[str, Any]] = []
        self._events_lock = threading.Lock()
        self.stop_reason = ""
        self.started_at = math.nan
        self.exit_error: BaseException | None = None
        self._stop = threading.Event()
        self._shutdown_done = False
        self._shutdown_lock = threading.Lock()
        self._log: SessionLog | None = None
        self._server: ControlServer | None = None
        self._keyboard: KeyboardInput | None = None
        self._worker: TelemetryWorker | None = None
        self.policy_loop: Periodic | None = None
        self.writer_loop: PeriodicLike | None = None
        """The command writer's loop: a Periodic, or the WriterProcess (``loop.writer_process``)."""
        self.tick: PolicyTick | None = None
        self.writer: CommandWriterLike | None = None
        """The CommandWriter, or the WriterProcess's proxy of it."""
        self.machine: StateMachine | None = None
        self.safety: SafetyLayer | None = None
        self.blackbox: Blackbox | None = None
        self.writer_log: WriterLog | None = None
        self.period_s = DEFAULT_CONTROL_DT
        self.socket_path: Path | None = None
        self.final_dump: Path | None = None
        self.journal: BlackboxJournal | None = None
        self._writer_process: WriterProcess | None = None
        self._writer_trips_seen = 0
        self.memory_note = "memory not locked (realtime.enabled is false)"
        self._old_switch_interval: float | None = None

    # -- building ------------------------------------------------------------------------------------------------

    def _build_backend(self) -> HardwareBackend:
        """The backend the config names, built (not configured); a simulated one's pair goes to ``pair``."""
        backend, pair = build_backend(self.config)
        if pair is not None:
            self.pair = pair
        return backend

    def _load_policy(self, backend: HardwareBackend) -> PolicyRuntime | None:
        return load_policy(self.config, self.robot, backend, self.session_dir)

    def start(self) -> Daemon:
        """Build and start everything (the module docstring). Raises on any failure, with the backend closed."""
        cfg = self.config
        self.session_dir.mkdir(parents=True, exist_ok=True)
        self._log = SessionLog(self.session_dir / "session.log", level=cfg.telemetry.log_level,
                               console=self.console_log).start()  # fmt: skip
        try:
            self._start()
        except BaseException as exc:
            log.error("start failed: %s", exc)
            self.exit_error = exc
            self.shutdown(reason=f"start failed: {exc}")
            raise
        return self

    def _start(self) -> None:
        cfg = self.config
        free_mb = prepare_session_dir(self.session_dir, cfg)
        log.info("session folder: %.0f MiB free", free_mb)
        log.info("session %s: %s", cfg.name, self.session_dir)
        from g1stack.deploy.kernels import install_codec_kernel  # the writer's LowCmd_ encode, before any backend

        log.info("LowCmd_ encode: %s", "compiled" if install_codec_kernel() else "numpy (numba is not installed)")
        if self.backend is None:
            self.backend = self._build_backend()
        backend = self.backend
        if self.runtime is None:
            self.runtime = self._load_policy(backend)
        runtime = self.runtime
        if runtime is not None:
            self.period_s = float(runtime.spec.control_dt)
            log.info("policy: %s", runtime.summary())
            timing = check_inference_time(runtime, self.period_s, cfg.policy.max_warmup_fraction)
            log.info("policy inference at load: %s", timing_text(timing))
        elif cfg.loop.control_dt is not None:
            self.period_s = float(cfg.loop.control_dt)
        if cfg.loop.control_dt is not None and not math.isclose(cfg.loop.control_dt, self.period_s, rel_tol=1e-9):
            raise ContractMismatch(
                "control_dt", f"policy runs at {self.period_s} s, loop.control_dt is {cfg.loop.control_dt}"
            )

        names = backend.joint_names
        self.safety = safety = SafetyLayer(cfg.safety, backend.limits, self.robot)
        stand_kp, stand_kd = cfg.stand.gains(self.robot, names)
        self.machine = machine = StateMachine(
            names,
            default_q=stand_pose(self.robot, names, runtime),
            stand_kp=stand_kp,
            stand_kd=stand_kd,
            damping_kd=safety.damping_command().kd,
            stand_s=cfg.stand.duration_s,
            run_blend_s=cfg.run.blend_s,
        )
        rows = max(16, round(cfg.telemetry.blackbox_s / self.period_s))
        obs_dim = runtime.spec.obs.dim if runtime is not None else 0
        num_actions = runtime.spec.action.num_actions if runtime is not None else 0
        self.blackbox = blackbox = Blackbox(rows, len(names), obs_dim, num_actions)
        log_rows = max(16, round(cfg.telemetry.writer_log_s * cfg.loop.writer_rate_hz))
        has_imu = backend.state.has_imu
        if cfg.realtime.enabled:
            backend.io_thread_priority = cfg.realtime.writer_priority  # a bus reader thread at the writer's priority
            self.memory_note = lock_memory()
            log.info("policy process: %s", self.memory_note)
        writer_process: WriterProcess | None = None
        writer: CommandWriter | None = None  # the writer thread's, in this process
        states: StateMailbox
        commands: CommandMailbox
        writer_log: WriterLog
        if cfg.loop.writer_process:
            if not fork_safe(backend):
                raise DaemonError("loop.writer_process needs a backend that is built but not yet configured")
            self._writer_process = writer_process = WriterProcess(
                backend, damping=safety.damping_command(), policy_period_s=self.period_s, loop=cfg.loop,
                realtime=cfg.realtime, log_rows=log_rows,
            )  # fmt: skip
            states, commands = writer_process.states, writer_process.commands
            self.writer_log = writer_log = writer_process.writer_log
            self.writer = writer_process.proxy
        else:
            self.writer_log = writer_log = WriterLog(log_rows)
            states = StateMailbox(names, has_imu=has_imu)
            commands = CommandMailbox(names)
            self.writer = writer = CommandWriter(
                backend, commands, states,
                damping=safety.damping_command(), policy_period_s=self.period_s,
                missed_deadlines=cfg.loop.missed_deadlines_to_damp, decay_s=cfg.loop.decay_s,
                log_ring=writer_log, policy_alive=self._policy_alive, on_event=self._writer_event,
            )  # fmt: skip
        self.tick = tick = PolicyTick(
            runtime=runtime, safety=safety, machine=machine, states=states, commands=commands,
            writer=self.writer, blackbox=blackbox,
            chords=RemoteChords(cfg.remote) if cfg.remote.enabled else None,
            on_event=self._event, startup=cfg.startup.state, has_imu=has_imu, period_s=self.period_s,
        )  # fmt: skip
        tick.extra_handlers.update(
            swap_policy=partial(ops.swap_policy, self), quit=partial(ops.quit_daemon, self),
            restart_motion=partial(ops.restart_motion, self),
        )  # fmt: skip
        self._worker = TelemetryWorker(self.session_dir, self._collect, max_fault_dumps=cfg.telemetry.max_fault_dumps)
        self._worker.start()
        if cfg.telemetry.journal:
            keep = math.ceil(cfg.telemetry.blackbox_s / cfg.telemetry.journal_interval_s) + 1
            self.journal = BlackboxJournal(
                self.session_dir / JOURNAL_DIR, blackbox, writer_log, self._meta,
                interval_s=cfg.telemetry.journal_interval_s, keep=keep,
            ).start()  # fmt: skip

        if cfg.loop.gc_freeze:
            # Before the motors are reachable: a full collection of this heap (onnxruntime, the model) holds the GIL
            # for ~0.1 s, and once frozen, later collections no longer walk these objects.
            gc.collect()
            gc.freeze()
        if cfg.loop.gil_switch_interval_s is not None:
            self._old_switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(cfg.loop.gil_switch_interval_s)
        if writer_process is not None:
            # The child configures and activates the backend and runs the writer (deploy/writer_process.py).
            self.started_at = time.monotonic()
            self.writer_loop = writer_process.start()
            process = writer_process._process  # set by start()
            log.info("command writer in its own process (pid %s)", process.pid if process is not None else "?")
        else:
            assert writer is not None  # the writer thread's, built above
            if backend.lifecycle is Lifecycle.UNCONFIGURED:
                backend.configure()
            if backend.lifecycle is Lifecycle.INACTIVE:
                backend.activate()
            log.info(
                "backend %s active: %d joints, provides %s", backend.backend_name, len(names), sorted(backend.provides)
            )
            self.started_at = time.monotonic()
            self.writer_loop = Periodic(
                "deploy-writer", 1.0 / cfg.loop.writer_rate_hz, writer.cycle,
                rebase_after_periods=cfg.loop.rebase_after_periods, realtime=cfg.realtime,
                priority=cfg.realtime.writer_priority, on_error=self._writer_failed,
            ).start()  # fmt: skip
        if not states.fresh.wait(cfg.loop.first_state_timeout_s):
            raise DaemonError(
                f"no fresh state from backend {backend.backend_name} within {cfg.loop.first_state_timeout_s} s "
                f"(last fault: {backend.health.last_fault or 'none'})"
            )
        self.policy_loop = Periodic(
            "deploy-policy", self.period_s, tick,
            rebase_after_periods=cfg.loop.rebase_after_periods, realtime=cfg.realtime,
            priority=cfg.realtime.policy_priority, on_error=self._policy_failed,
        ).start()  # fmt: skip
        if cfg.control.enabled:
            self.socket_path = Path(cfg.control.socket).expanduser() if cfg.control.socket else default_socket_path()
            self._server = ControlServer(
                self.socket_path, self.handle, max_line_bytes=cfg.control.max_line_bytes,
                idle_timeout_s=cfg.control.idle_timeout_s,
            )  # fmt: skip
            self._server.start()
        if cfg.keyboard:

            def keyboard_request(op: str) -> None:
                self.request(op, cause="keyboard", wait=False)

            self._keyboard = KeyboardInput(keyboard_request)
            self._keyboard.start()
        log.info(
            "running: policy every %.1f ms, writer at %g Hz, startup %s", self.period_s * 1e3,
            cfg.loop.writer_rate_hz, cfg.startup.state,
        )  # fmt: skip

    def _policy_alive(self) -> bool:
        loop = self.policy_loop
        return loop is None or loop.is_alive()  # not started yet: nothing to watch

    # -- events --------------------------------------------------------------------------------------------------

    def _event(self, kind: str, payload: dict[str, Any]) -> None:
        """Called from the loops on rare events: record, log, and dump the blackbox for faults."""
        entry = {"kind": kind, **payload}
        entry.setdefault("time", time.monotonic())
        with self._events_lock:
            self.events.append(entry)
        if kind == "transition":
            log.info(
                "%s → %s (%s by %s)%s", payload["source"], payload["target"], payload["op"], payload["cause"],
                f": {payload['reason']}" if payload.get("reason") else "",
            )  # fmt: skip
        elif kind == "safety":
            log.warning("safety %s (%s) in %s → %s: %s", payload["trigger"], payload["action"], payload["mode"],
                        payload["acted"], payload["reason"])  # fmt: skip
        elif kind == "refused":
            log.info("%s %s refused: %s", payload.get("cause"), payload.get("op"), payload.get("reason"))
        else:
            log.warning("%s: %s", kind, payload.get("reason", payload))
        if kind in ("safety", "watchdog", "error") and self.config.telemetry.dump_on_fault and self._worker:
            self._worker.request_dump(f"{kind}-{payload.get('trigger', '')}-{payload.get('reason', '')}")

    def _writer_event(self, kind: str, reason: str) -> None:
        self._event(kind, {"time": time.monotonic(), "reason": reason})

    def _policy_failed(self, exc: BaseException) -> None:
        # On the dying policy thread: damping now (the writer re-sends it), then stop the daemon.
        if self.writer is not None and self.safety is not None:
            self.writer.commands.publish(self.safety.damping_command(), CommandKind.DAMP, -1, time.monotonic())
        self._event("error", {"reason": f"policy loop: {type(exc).__name__}: {exc}"})
        self.stop(f"policy loop failed: {type(exc).__name__}: {exc}")

    def _writer_failed(self, exc: BaseException) -> None:
        if self.writer is not None:
            self.writer.send_damping_once()
        self._event("error", {"reason": f"command writer: {type(exc).__name__}: {exc}"})
        self.stop(f"command writer failed: {type(exc).__name__}: {exc}")

    # -- requests ------------------------------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        return self.machine.mode if self.machine is not None else Mode.PASSIVE

    def request(
        self,
        op: str,
        *,
        cause: str = "api",
        wait: bool = True,
        timeout: float | None = None,
        expires_at: float = math.inf,
        **args: Any,
    ) -> dict[str, Any]:
        """Submit a transition (or ``set_velocity``, ``swap_policy``, ``quit``) to the policy loop; its reply.

        ``expires_at`` (time.monotonic(), s): the sender gives up then. A request not acted on within ``timeout``
        (default ``control.request_timeout_s``) or by ``expires_at`` is cancelled: it never runs later.
        """
        tick = self.tick
        if tick is None or self.policy_loop is None or not self.policy_loop.is_alive():
            return {"ok": False, "error": "the policy loop is not running"}
        limit = self.config.control.request_timeout_s if timeout is None else timeout
        if wait:
            expires_at = min(expires_at, time.monotonic() + limit)
        req = tick.submit(Request(op, dict(args), cause, expires_at=expires_at))
        if not wait:
            return {"ok": True, "queued": True}
        if not req.done.wait(max(0.0, expires_at - time.monotonic())) and req.cancel():
            return {"ok": False, "error": f"the policy loop did not act on {op!r} within {limit:g} s (dropped)"}
        if not req.done.wait(1.0):  # taken just in time: the tick is acting on it and replies within the tick
            return {"ok": False, "error": f"the policy loop took {op!r} but did not answer"}
        return dict(req.result)

    # The control API's ops (deploy/daemon/ops.py), on the caller's thread.

    def load_policy(self, path: str | os.PathLike[str], *, sha256: str | None = None) -> dict[str, Any]:
        """Load, check and swap in a policy; refused unless in DAMP or PASSIVE (``ops.load_policy``)."""
        return ops.load_policy(self, path, sha256=sha256)

    def set_velocity(self, velocity: Any) -> dict[str, Any]:
        """``set-command velocity [vx, vy, wz]`` (``ops.set_velocity``)."""
        return ops.set_velocity(self, velocity)

    def select_motion(self, name: Any) -> dict[str, Any]:
        """``set-command motion NAME`` (``ops.select_motion``)."""
        return ops.select_motion(self, name)

    def handle(self, req: dict[str, Any]) -> dict[str, Any]:
        """A control-API request (already envelope-checked) → its reply (``ops.handle``)."""
        return ops.handle(self, req)

    # -- reports -------------------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """Everything ``ctl status`` shows; safe to call from any thread (``reports.status``)."""
        return reports.status(self)

    def _collect(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, meta) of a blackbox dump (called on the telemetry thread or at shutdown)."""
        return reports.collect(self)

    def _meta(self) -> dict[str, Any]:
        """The metadata of a dump or a journal segment (no arrays)."""
        return reports.dump_meta(self)

    # -- running and stopping ------------------------------------------------------------------------------------

    def stop(self, reason: str = "stop requested") -> None:
        """Ask the daemon to stop (any thread, signal handlers included); ``wait`` returns and shuts down."""
        if not self._stop.is_set():
            self.stop_reason = reason
            self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def wait_until_stopped(self, duration_s: float | None = None) -> str:
        """Block until stopped, or until ``duration_s`` passed (then stop); returns the stop reason. No shutdown."""
        deadline = math.inf if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.stop(f"duration {duration_s:g} s elapsed")
                break
            self._watch_writer()
            self._stop.wait(min(remaining, 0.1))
        return self.stop_reason

    def writer_heartbeat_age(self, now: float | None = None) -> float:
        """Seconds since the command writer last completed a cycle (inf before its first; 0 without a writer)."""
        writer = self.writer
        if writer is None or self.writer_loop is None:
            return 0.0
        return max(0.0, (time.monotonic() if now is None else now) - writer.heartbeat)  # (a beat after ``now``: 0)

    def _watch_writer(self) -> None:
        """A writer wedged past ``loop.writer_wedged_exit_s`` will not recover in time: stop with an error (the
        shutdown sends damping from this thread: the backend's read/write take no lock the writer holds). A writer
        process reports its watchdog trips here (it has no callback into this process)."""
        writer_loop = self.writer_loop
        if self._writer_process is not None and self.writer is not None:
            trips = self.writer.watchdog_trips
            if trips > self._writer_trips_seen:
                self._writer_trips_seen = trips
                self._event("watchdog", {"reason": self.writer.watchdog_reason})
            # (writer_loop is None only before the process started: nothing to watch yet)
            if writer_loop is not None and not writer_loop.is_alive() and not self.stopping:
                self.exit_error = DaemonError("the command writer process ended")
                self.stop("the command writer process ended")
                return
        age = self.writer_heartbeat_age()
        limit = self.config.loop.writer_wedged_exit_s
        if writer_loop is not None and writer_loop.is_alive() and limit < age < math.inf:
            reason = f"command writer wedged: no cycle completed for {age:.2f} s (limit {limit:g} s)"
            self._event("error", {"reason": reason})
            self.exit_error = DaemonError(reason)
            self.stop(reason)

    def wait(self, duration_s: float | None = None) -> str:
        """Block until stopped (or ``duration_s`` passed), then shut down; returns the stop reason."""
        self.wait_until_stopped(duration_s)
        self.shutdown(reason=self.stop_reason)
        return self.stop_reason

    def run(self, duration_s: float | None = None, *, handle_signals: bool = True) -> str:
        """start() + wait(), with SIGINT/SIGTERM handlers (main thread only) that stop the daemon with damping."""
        previous: dict[signal.Signals, _SignalHandler] = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(
                    sig, lambda signum, _frame: self.stop(f"signal {signal.Signals(signum).name}")
                )
        try:
            self.start()
            return self.wait(duration_s)
        finally:
            self.shutdown(reason=self.stop_reason or "exit")
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def shutdown(self, reason: str = "") -> None:
        """Damping, then everything stopped and closed, the final blackbox written. Idempotent; never raises."""
        with self._shutdown_lock:
            if self._shutdown_done:
                return
            self._shutdown_done = True
        self.stop_reason = self.stop_reason or reason
        log.info("stopping: %s", self.stop_reason)
        self._stop.set()
        try:
            self._shutdown()
        except Exception as exc:  # shutdown must finish whatever happens
            log.exception("shutdown error: %r", exc)
        finally:
            if self._log is not None:
                self._log.stop()

    def _shutdown(self) -> None:
        policy_loop, writer_loop, writer = self.policy_loop, self.writer_loop, self.writer
        if self._keyboard is not None:
            self._keyboard.stop()
        if self._server is not None:
            self._server.stop()
        if policy_loop is not None and policy_loop.is_alive() and self.machine is not None:
            self.request("damp", cause="shutdown", reason=self.stop_reason, timeout=0.2)
        if writer is not None:
            writer.shutdown = True  # from the next cycle on: the damping command, whatever was published
        if writer_loop is not None and writer_loop.is_alive():
            time.sleep(max(self.config.loop.shutdown_damping_s, 2.0 / self.config.loop.writer_rate_hz))
        if policy_loop is not None:
            policy_loop.stop()
        if writer_loop is not None:
            writer_loop.stop()
            if writer is not None and writer.last_kind is not CommandKind.SHUTDOWN:
                # The writer never got to send it (it had died): one damping command from here.
                writer.send_damping_once()
        backend = self.backend
        if backend is not None:
            try:
                if self.pair is not None:
                    self.pair.close()
                else:
                    backend.close()  # deactivate sends the backend's damping command
            except (HardwareError, OSError) as exc:
                log.error("closing the backend failed: %s", exc)
        if self.journal is not None:
            self.journal.stop()  # the rows since the last segment
        if self._worker is not None:
            self._worker.stop()
            if self.blackbox is not None and self.writer_log is not None:
                self.final_dump = self._worker.dump("blackbox.npz", reason=f"stop: {self.stop_reason}")
        if gc.get_freeze_count():
            gc.unfreeze()
        if self._old_switch_interval is not None:
            sys.setswitchinterval(self._old_switch_interval)
        summary = {
            "stop_reason": self.stop_reason,
            "safety_events": len(self.tick.safety_events) if self.tick else 0,
            "overruns": policy_loop.overruns if policy_loop else 0,
            "writer_overruns": writer_loop.overruns if writer_loop else 0,
            "last_command": writer.last_kind.name if writer else "none",
        }
        log.info("stopped: %s", summary)
