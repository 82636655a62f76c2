"""The deploy daemon: backend + PolicyRuntime + SafetyLayer + state machine + loops + control API + telemetry.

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

import dataclasses
import gc
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from g1stack.contract.errors import ContractMismatch, G1StackError
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy import view_feed
from g1stack.deploy.admission import check_inference_time
from g1stack.deploy.config import DeployConfig, StandConfig
from g1stack.deploy.control_api import ControlServer, default_socket_path
from g1stack.deploy.errors import PolicyLoadError, PolicyTooSlow
from g1stack.deploy.inputs import KeyboardInput, RemoteChords
from g1stack.deploy.journal import JOURNAL_DIR, BlackboxJournal, InsufficientSpace, check_free_space
from g1stack.deploy.loop import (
    CommandMailbox,
    CommandWriter,
    Periodic,
    PolicyTick,
    Request,
    StateMailbox,
)
from g1stack.deploy.safety import TRIGGERS, SafetyLayer
from g1stack.deploy.state_machine import Mode, StateMachine
from g1stack.deploy.telemetry import (
    Blackbox,
    CommandKind,
    SessionLog,
    TelemetryWorker,
    WriterLog,
    stats_us,
)
from g1stack.deploy.writer_process import WriterProcess, fork_safe, lock_memory
from g1stack.hw_drivers.base import HardwareBackend, Lifecycle
from g1stack.hw_drivers.types import HardwareError
from g1stack.yaml_io import read_yaml

log = logging.getLogger(__name__)

_STATUS_COLUMNS = ("t", "mode", "t_obs", "t_inference", "t_safety", "t_tick", "state_age")
_STATUS_WRITER_COLUMNS = ("w_t", "w_read", "w_write", "w_late")
DEFAULT_CONTROL_DT = 0.02
"""Policy period without a policy (and for the builtin standing policy), s."""


class DaemonError(G1StackError):
    """The daemon cannot start or keep running (no state from the backend, a thread died, …)."""


def stand_pose(robot: RobotSpec, names: Sequence[str], runtime: Any | None) -> np.ndarray:
    """The STAND target, rad, in ``names`` (backend) order: the robot's default pose, except that a policy owning its
    control figures (RobotContract.control_figures ``policy``, e.g. an imported unitree_rl_lab policy) is stood at
    its own default pose, the one its observation measures from and its training started in."""
    pose = np.array([robot.joint(n).default_pos for n in names])
    contract = runtime.spec.robot if runtime is not None else None
    if contract is not None and contract.control_figures == "policy":
        own = dict(zip(contract.joint_names, contract.default_pos, strict=True))
        pose = np.array([own.get(n, p) for n, p in zip(names, pose, strict=True)])
    return pose


def _figures(figures: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.3g}" for k, v in figures.items())


# -- builtin policy ------------------------------------------------------------------------------------------------


def write_standing_policy(
    robot: RobotSpec,
    path: Path,
    *,
    gains: str = "hardware",
    stand: StandConfig | None = None,
    gain: float = 0.25,
    control_dt: float = DEFAULT_CONTROL_DT,
) -> Path:
    """Write the PD-to-default standing policy (``g1stack.deploy.standing_policy``) through the contract.

    ``gains="hardware"``: the RobotSpec gains (``build_standing_policy`` as it is). ``gains="stand"``: the same
    policy exported with the STAND gains as its action kp/kd (RobotSpec gains × ``stand.gain_scale``): the policy's
    contract (robot section, observation, action scale/offset) is unchanged, only the gains it commands differ.
    """
    from g1stack.deploy.standing_policy import (
        build_standing_policy,
        standing_policy_spec,
        standing_policy_weight,
        write_linear_policy,
    )

    if gains == "hardware":
        build_standing_policy(robot, path, control_dt=control_dt, gain=gain)
        return path
    spec = standing_policy_spec(robot, control_dt=control_dt, gain=gain)
    kp, kd = (stand or StandConfig()).gains(robot, spec.action.joint_names)
    action = dataclasses.replace(spec.action, kp=tuple(float(v) for v in kp), kd=tuple(float(v) for v in kd))
    spec = dataclasses.replace(spec, action=action, extra={**spec.extra, "gains": "stand"})
    weight = standing_policy_weight(spec, gain)
    select = (weight != 0.0).astype(np.float64)
    write_linear_policy(spec, path, select, gain=weight.sum(axis=0), name="g1stack_standing_policy_stand_gains")
    return path


# -- the daemon ----------------------------------------------------------------------------------------------------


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
        runtime: Any | None = None,
        console_log: bool = True,
    ) -> None:
        self.config = config
        if session_dir is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            session_dir = Path(config.telemetry.session_root).expanduser() / f"{stamp}-{config.name}"
        self.session_dir = Path(session_dir).resolve()
        self.console_log = console_log
        self.robot = g1_robot_spec(config.robot)
        self.backend: HardwareBackend | None = backend
        self.pair: Any = None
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
        self.writer_loop: Periodic | None = None
        self.tick: PolicyTick | None = None
        self.writer: CommandWriter | None = None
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
        hw = self.config.hardware
        from g1stack.hw_drivers import registry
        from g1stack.hw_drivers.profile import load_profile

        if hw.simulated is not None:
            self.pair = registry.simulated_pair(hw.simulated, **hw.simulated_options)
            return self.pair.backend
        if isinstance(hw.profile, dict):
            raw, base = dict(hw.profile), Path(self.config.base_dir)
        else:
            path = self.config.resolve(hw.profile)
            raw, base = read_yaml(path, error=DaemonError, what="hardware profile"), path.parent
        if hw.options:
            raw["options"] = {**(raw.get("options") or {}), **hw.options}
        profile = load_profile(raw, base_dir=base)
        return registry.open_backend(profile)

    def _load_policy(self, backend: HardwareBackend) -> Any | None:
        from g1stack.deploy.policy_runtime import PolicyRuntime

        pc, loop = self.config.policy, self.config.loop
        if pc.builtin is not None:
            dt = loop.control_dt if loop.control_dt is not None else DEFAULT_CONTROL_DT
            path = write_standing_policy(
                self.robot, self.session_dir / "standing_policy.onnx", gains=pc.builtin_gains,
                stand=self.config.stand, gain=pc.builtin_gain, control_dt=dt,
            )  # fmt: skip
        elif pc.path is not None:
            path = self.config.resolve(pc.path)
        else:
            return None
        return PolicyRuntime.load(
            path,
            backend_joint_names=backend.joint_names,
            backend_provides=backend.provides,
            robot=self.robot,
            control_dt=loop.control_dt,
            motion_dir=self.config.resolve(pc.motion_dir) if pc.motion_dir else None,
            max_bytes=pc.max_bytes,
            expected_sha256=pc.sha256 if pc.builtin is None else None,
        )

    def start(self) -> Daemon:
        """Build and start everything (see the module docstring). Raises on any failure, with the backend closed."""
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
        try:
            free_mb = check_free_space(self.session_dir, cfg.telemetry.min_free_mb)
        except InsufficientSpace as exc:
            raise DaemonError(f"refusing to start: {exc.strerror}") from None
        (self.session_dir / "config.yaml").write_text(yaml.safe_dump(cfg.as_dict(), sort_keys=False))
        log.info("session folder: %.0f MiB free", free_mb)
        log.info("session %s: %s", cfg.name, self.session_dir)
        from g1stack.deploy.kernels import install_codec_kernel  # the writer's LowCmd_ encode, before any backend

        log.info("LowCmd_ encode: %s", "compiled" if install_codec_kernel() else "numpy (numba is not installed)")
        if self.backend is None:
            self.backend = self._build_backend()
        backend = self.backend
        if self.runtime is None:
            self.runtime = self._load_policy(backend)
        if self.runtime is not None:
            self.period_s = float(self.runtime.spec.control_dt)
            log.info("policy: %s", self.runtime.summary())
            timing = check_inference_time(self.runtime, self.period_s, cfg.policy.max_warmup_fraction)
            log.info("policy inference at load: %s", _figures(timing))
        elif cfg.loop.control_dt is not None:
            self.period_s = float(cfg.loop.control_dt)
        if cfg.loop.control_dt is not None and not math.isclose(cfg.loop.control_dt, self.period_s, rel_tol=1e-9):
            raise ContractMismatch(
                "control_dt", f"policy runs at {self.period_s} s, loop.control_dt is {cfg.loop.control_dt}"
            )

        names = backend.joint_names
        self.safety = SafetyLayer(cfg.safety, backend.limits, self.robot)
        stand_kp, stand_kd = cfg.stand.gains(self.robot, names)
        self.machine = StateMachine(
            names,
            default_q=stand_pose(self.robot, names, self.runtime),
            stand_kp=stand_kp,
            stand_kd=stand_kd,
            damping_kd=self.safety.damping_command().kd,
            stand_s=cfg.stand.duration_s,
            run_blend_s=cfg.run.blend_s,
        )
        rows = max(16, round(cfg.telemetry.blackbox_s / self.period_s))
        obs_dim = self.runtime.spec.obs.dim if self.runtime is not None else 0
        num_actions = self.runtime.spec.action.num_actions if self.runtime is not None else 0
        self.blackbox = Blackbox(rows, len(names), obs_dim, num_actions)
        log_rows = max(16, round(cfg.telemetry.writer_log_s * cfg.loop.writer_rate_hz))
        has_imu = backend.state.has_imu
        if cfg.realtime.enabled:
            backend.io_thread_priority = cfg.realtime.writer_priority  # a bus reader thread at the writer's priority
            self.memory_note = lock_memory()
            log.info("policy process: %s", self.memory_note)
        if cfg.loop.writer_process:
            if not fork_safe(backend):
                raise DaemonError("loop.writer_process needs a backend that is built but not yet configured")
            self._writer_process = WriterProcess(
                backend, damping=self.safety.damping_command(), policy_period_s=self.period_s, loop=cfg.loop,
                realtime=cfg.realtime, log_rows=log_rows,
            )  # fmt: skip
            states, commands = self._writer_process.states, self._writer_process.commands
            self.writer_log, self.writer = self._writer_process.writer_log, self._writer_process.proxy
        else:
            self.writer_log = WriterLog(log_rows)
            states = StateMailbox(names, has_imu=has_imu)
            commands = CommandMailbox(names)
            self.writer = CommandWriter(
                backend, commands, states,
                damping=self.safety.damping_command(), policy_period_s=self.period_s,
                missed_deadlines=cfg.loop.missed_deadlines_to_damp, decay_s=cfg.loop.decay_s,
                log_ring=self.writer_log, policy_alive=self._policy_alive, on_event=self._writer_event,
            )  # fmt: skip
        self.tick = PolicyTick(
            runtime=self.runtime, safety=self.safety, machine=self.machine, states=states, commands=commands,
            writer=self.writer, blackbox=self.blackbox,
            chords=RemoteChords(cfg.remote) if cfg.remote.enabled else None,
            on_event=self._event, startup=cfg.startup.state, has_imu=has_imu, period_s=self.period_s,
        )  # fmt: skip
        self.tick.extra_handlers.update(
            swap_policy=self._swap_policy, quit=self._quit, restart_motion=self._restart_motion
        )
        self._worker = TelemetryWorker(self.session_dir, self._collect, max_fault_dumps=cfg.telemetry.max_fault_dumps)
        self._worker.start()
        if cfg.telemetry.journal:
            keep = math.ceil(cfg.telemetry.blackbox_s / cfg.telemetry.journal_interval_s) + 1
            self.journal = BlackboxJournal(
                self.session_dir / JOURNAL_DIR, self.blackbox, self.writer_log, self._meta,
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
        if self._writer_process is not None:
            # The child configures and activates the backend and runs the writer (deploy/writer_process.py).
            self.started_at = time.monotonic()
            self.writer_loop = self._writer_process.start()
            log.info("command writer in its own process (pid %s)", self._writer_process._process.pid)
        else:
            if backend.lifecycle is Lifecycle.UNCONFIGURED:
                backend.configure()
            if backend.lifecycle is Lifecycle.INACTIVE:
                backend.activate()
            log.info(
                "backend %s active: %d joints, provides %s", backend.backend_name, len(names), sorted(backend.provides)
            )
            self.started_at = time.monotonic()
            self.writer_loop = Periodic(
                "deploy-writer", 1.0 / cfg.loop.writer_rate_hz, self.writer.cycle,
                rebase_after_periods=cfg.loop.rebase_after_periods, realtime=cfg.realtime,
                priority=cfg.realtime.writer_priority, on_error=self._writer_failed,
            ).start()  # fmt: skip
        if not states.fresh.wait(cfg.loop.first_state_timeout_s):
            raise DaemonError(
                f"no fresh state from backend {backend.backend_name} within {cfg.loop.first_state_timeout_s} s "
                f"(last fault: {backend.health.last_fault or 'none'})"
            )
        self.policy_loop = Periodic(
            "deploy-policy", self.period_s, self.tick,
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
            self._keyboard = KeyboardInput(lambda op: self.request(op, cause="keyboard", wait=False))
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

    def _swap_policy(self, req: Request, now: float) -> None:
        tick, machine = self.tick, self.machine
        if machine.mode not in (Mode.DAMP, Mode.PASSIVE):
            req.reply(ok=False, error=f"load-policy is refused in {machine.mode.name}: stop (DAMP) first")
            return
        runtime = req.args["runtime"]
        obs, action = req.args["columns"]
        tick.runtime = runtime
        self.runtime = runtime
        machine.default_q[...] = stand_pose(self.robot, machine.joint_names, runtime)
        self.blackbox.install(obs, action)
        machine.policy_ready = True
        req.reply(ok=True, state=machine.mode.name, policy=runtime.summary())

    def _restart_motion(self, req: Request, now: float) -> None:
        tick, machine = self.tick, self.machine
        if machine.mode == Mode.RUN and tick.runtime is not None:
            # What entering RUN does: rewind the reference to its first row, re-align its heading with the robot's
            # and refill the observation history (one-off allocations, as on every RUN entry).
            tick.runtime.reset(tick.state)
            req.reply(ok=True, state=machine.mode.name, restarted=True)
        else:
            req.reply(
                ok=True, state=machine.mode.name, restarted=False, note="the motion starts at its first frame on RUN"
            )

    def _quit(self, req: Request, now: float) -> None:
        self.tick._force(Mode.DAMP, now, op="damp", cause=req.cause, reason="quit")
        req.reply(ok=True, state=self.machine.mode.name)
        self.stop(f"quit ({req.cause})")

    def load_policy(self, path: str | os.PathLike[str], *, sha256: str | None = None) -> dict[str, Any]:
        """Load, check and swap in a policy; refused unless in DAMP or PASSIVE (the contract checks run first, then
        the inference is timed against the period). ``sha256``: the file must have these bytes."""
        from g1stack.deploy.policy_runtime import PolicyRuntime

        if self.mode not in (Mode.DAMP, Mode.PASSIVE):
            return {"ok": False, "error": f"load-policy is refused in {self.mode.name}: stop (DAMP) first"}
        backend = self.backend
        try:
            runtime = PolicyRuntime.load(
                Path(path).expanduser(), backend_joint_names=backend.joint_names,
                backend_provides=backend.provides, robot=self.robot, control_dt=self.period_s,
                max_bytes=self.config.policy.max_bytes, expected_sha256=sha256,
            )  # fmt: skip
            timing = check_inference_time(runtime, self.period_s, self.config.policy.max_warmup_fraction)
        except PolicyTooSlow as exc:
            log.warning("load-policy %s refused: %s", path, exc)
            return {"ok": False, "error": str(exc), "refusal": "timing", "p99_ms": exc.p99_s * 1e3}
        except ContractMismatch as exc:
            log.warning("load-policy %s refused: %s", path, exc)
            return {"ok": False, "error": str(exc), "field": exc.field, "refusal": "contract"}
        except PolicyLoadError as exc:
            log.warning("load-policy %s refused: %s", path, exc)
            return {"ok": False, "error": str(exc), "refusal": "load"}
        columns = self.blackbox.policy_columns(runtime.spec.obs.dim, runtime.spec.action.num_actions)
        reply = self.request("swap_policy", runtime=runtime, columns=columns)
        if reply.get("ok"):
            log.info("policy loaded: %s; inference at load: %s", runtime.summary(), _figures(timing))
        return reply

    def set_velocity(self, velocity: Any) -> dict[str, Any]:
        try:
            v = np.asarray(velocity, dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            return {"ok": False, "error": f"velocity must be [vx, vy, wz] numbers, got {velocity!r}"}
        if not np.all(np.isfinite(v)):
            return {"ok": False, "error": "velocity must be finite"}
        runtime = self.runtime
        if runtime is not None and not runtime.reads_velocity_command:
            return {"ok": False, "error": "the loaded policy has no term reading velocity_command"}
        limit = np.asarray(self.config.run.max_velocity)
        clipped = np.clip(v, -limit, limit)
        reply = self.request("set_velocity", velocity=clipped)
        if reply.get("ok") and not np.array_equal(clipped, v):
            reply["clipped"] = True
        return reply

    def select_motion(self, name: Any) -> dict[str, Any]:
        """``set-command motion NAME``: restart the loaded policy's motion from its first frame (now, in RUN; else
        at the next RUN). A policy tracks the one motion its PolicySpec names: any other name is refused, naming it."""
        runtime = self.runtime
        motion = runtime.motion if runtime is not None else None
        if motion is None:
            return {"ok": False, "error": "the loaded policy tracks no motion (it has no MotionRef)"}
        if name != motion.ref.id:
            return {
                "ok": False,
                "error": f"the loaded policy tracks only {motion.ref.id!r}, not {name!r}; load-policy a policy "
                "trained on that motion to track it",
            }
        return self.request("restart_motion")

    def handle(self, req: dict[str, Any]) -> dict[str, Any]:
        """A control-API request (already envelope-checked) → its reply."""
        op = req["op"]
        if op == "ping":
            return {"ok": True}
        if op == "status":
            return {"ok": True, **self.status()}
        if op == "view":
            return view_feed.view_rows(self, req.get("since"), req.get("events_since"))
        if op == "view-info":
            return view_feed.view_info(self)
        expires_at = float(req.get("expires_at", math.inf))  # set by the server from the client's timeout_s
        if op in ("stand", "run", "stop", "damp", "passive", "estop", "reset"):
            return self.request(op, cause="api", reason=str(req.get("reason", ""))[:200], expires_at=expires_at)
        if op == "load-policy":
            path = req.get("path")
            if not isinstance(path, str) or not path:
                return {"ok": False, "error": "load-policy needs 'path': the ONNX file"}
            sha256 = req.get("sha256")
            if sha256 is not None and not isinstance(sha256, str):
                return {"ok": False, "error": "load-policy 'sha256' must be the file's 64 hex digits"}
            return self.load_policy(path, sha256=sha256)
        if op == "set-command":
            if "motion" in req:
                return self.select_motion(req["motion"])
            if "velocity" not in req:
                return {"ok": False, "error": "set-command needs 'velocity': [vx, vy, wz] (m/s, m/s, rad/s)"}
            return self.set_velocity(req["velocity"])
        return {"ok": False, "error": f"op {op!r} is not handled"}

    # -- status --------------------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """Everything ``ctl status`` shows; safe to call from any thread."""
        machine, bb, wl = self.machine, self.blackbox, self.writer_log
        out: dict[str, Any] = {"session_dir": str(self.session_dir)}
        if machine is None or bb is None or wl is None:
            return {**out, "state": "STARTING"}
        now = time.monotonic()
        # Only the columns shown, over the last 10 s: a status poll copies ~30 kB, not the whole 60 s blackbox
        # (two clients polling a full snapshot pushed the writer's p99 to 5.8 ms).
        rows = bb.tail(math.ceil(10.0 / self.period_s) + 1, _STATUS_COLUMNS)
        wrows = wl.tail(math.ceil(10.0 * self.config.loop.writer_rate_hz) + 1, _STATUS_WRITER_COLUMNS)
        recent = rows["t"] >= now - 10.0
        wrecent = wrows["w_t"] >= now - 10.0
        latency = {
            "read": stats_us(wrows["w_read"][wrecent]),
            "obs": stats_us(rows["t_obs"][recent & (rows["mode"] == Mode.RUN)]),
            "inference": stats_us(rows["t_inference"][recent & (rows["mode"] == Mode.RUN)]),
            "safety": stats_us(rows["t_safety"][recent]),
            "write": stats_us(wrows["w_write"][wrecent]),
            "tick": stats_us(rows["t_tick"][recent]),
            "state_age": stats_us(rows["state_age"][recent]),
            "writer_lateness": stats_us(wrows["w_late"][wrecent]),
        }
        tick, policy_loop, writer_loop, writer = self.tick, self.policy_loop, self.writer_loop, self.writer
        events = tick.safety_events if tick is not None else []
        heartbeat_ms = self.writer_heartbeat_age(now) * 1e3
        wedged = bool(writer_loop is not None and heartbeat_ms >= self.config.safety.writer_max_gap_ms)
        backend = self.backend
        state = tick.state if tick is not None else None
        out.update(
            state=machine.mode.name,
            since_s=now - machine.entered_at if math.isfinite(machine.entered_at) else None,
            blend=machine.blend_progress(now),
            policy=self.runtime.summary() if self.runtime is not None else None,
            velocity_command=tick.velocity.tolist() if tick is not None else None,
            latency_us=latency,
            loop={
                "period_s": self.period_s,
                "ticks": policy_loop.ticks if policy_loop else 0,
                "overruns": policy_loop.overruns if policy_loop else 0,
                "missed_deadlines": policy_loop.missed_deadlines if policy_loop else 0,
                "rebases": policy_loop.rebases if policy_loop else 0,
                "alive": bool(policy_loop and policy_loop.is_alive()),
                "realtime": policy_loop.realtime_note if policy_loop else "",
            },
            writer={
                "rate_hz": self.config.loop.writer_rate_hz,
                "cycles": writer_loop.ticks if writer_loop else 0,
                "overruns": writer_loop.overruns if writer_loop else 0,
                "rebases": writer_loop.rebases if writer_loop else 0,
                # Alive means cycling: a thread stuck inside backend.read is alive to the OS and useless to the robot.
                "alive": bool(writer_loop and writer_loop.is_alive()) and not wedged,
                "wedged": wedged,
                "heartbeat_age_ms": heartbeat_ms if math.isfinite(heartbeat_ms) else None,
                "watchdog_trips": writer.watchdog_trips if writer else 0,
                "write_failures": writer.write_failures if writer else 0,
                "last_kind": writer.last_kind.name if writer else "NONE",
                "realtime": writer_loop.realtime_note if writer_loop else "",
                "process": self._writer_process is not None,
            },
            memory=self.memory_note,
            safety={
                "events": len(events),
                "recent": [e.as_dict() for e in events[-5:]],
                "filter": dict(self.safety.filter_stats) if self.safety else {},
            },
            backend={
                "name": backend.backend_name if backend else "",
                "lifecycle": (writer.lifecycle if self._writer_process is not None else backend.lifecycle.value)
                if backend
                else "",
                "healthy": bool(state.healthy) if state is not None else False,
                "state_age_ms": (now - state.timestamp) * 1e3 if state is not None else None,
                "health": (writer.health() if self._writer_process is not None else backend.health.as_dict())
                if backend
                else {},
            },
            control_socket=str(self.socket_path) if self.socket_path else None,
            telemetry={
                "journal_segments": self.journal.segments if self.journal else 0,
                "journal_failed": self.journal.failed if self.journal else 0,
                "errors": list(self.journal.errors) if self.journal else [],
                "dumps_failed": self._worker.failed if self._worker else 0,
            },
        )
        return out

    # -- telemetry -----------------------------------------------------------------------------------------------

    def _collect(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, meta) of a blackbox dump (called on the telemetry thread or at shutdown)."""
        arrays = self.blackbox.snapshot()
        arrays.update(self.writer_log.snapshot())
        return arrays, self._meta()

    def _meta(self) -> dict[str, Any]:
        """The metadata of a dump or a journal segment (no arrays)."""
        safety, backend, tick, writer = self.safety, self.backend, self.tick, self.writer
        with self._events_lock:
            events = list(self.events)
        limits = backend.limits
        meta: dict[str, Any] = {
            "name": self.config.name,
            "joint_names": list(backend.joint_names),
            "control_dt": self.period_s,
            "writer_rate_hz": self.config.loop.writer_rate_hz,
            "start_time": self.started_at,
            "mode_names": {str(int(m)): m.name for m in Mode},
            "kind_names": {str(int(k)): k.name for k in CommandKind},
            "trigger_names": [t.value for t in TRIGGERS],
            "limits": {
                "lower": limits.lower.tolist(),
                "upper": limits.upper.tolist(),
                "soft_lower": safety.soft_lower.tolist(),
                "soft_upper": safety.soft_upper.tolist(),
                "velocity": limits.velocity.tolist(),
                "effort": limits.effort.tolist(),
                "torque_cap": safety.torque_cap.tolist(),
            },
            "default_pos": [self.robot.joint(n).default_pos for n in backend.joint_names],
            "policy": self.runtime.summary() if self.runtime is not None else None,
            "events": events,
            "safety_events": [e.as_dict() for e in tick.safety_events] if tick else [],
            "last_command": {
                "kind": writer.last_kind.name,
                **{k: getattr(writer.last_sent, k).tolist() for k in ("q", "dq", "kp", "kd", "tau")},
            }
            if writer
            else None,
            "stop_reason": self.stop_reason,
            # With the writer in its own process, the backend (and its counters) live there.
            "health": writer.health() if self._writer_process is not None else backend.health.as_dict(),
        }
        return meta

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
        if self._writer_process is not None and self.writer is not None:
            trips = self.writer.watchdog_trips
            if trips > self._writer_trips_seen:
                self._writer_trips_seen = trips
                self._event("watchdog", {"reason": self.writer.watchdog_reason})
            if not self.writer_loop.is_alive() and not self.stopping:
                self.exit_error = DaemonError("the command writer process ended")
                self.stop("the command writer process ended")
                return
        age = self.writer_heartbeat_age()
        limit = self.config.loop.writer_wedged_exit_s
        if self.writer_loop is not None and self.writer_loop.is_alive() and limit < age < math.inf:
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
        previous: dict[int, Any] = {}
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
