"""``g1stack bench deploy``: what one policy tick costs, how steady the 500 Hz writer is, how fast a fault damps.

``run(...) -> dict`` measures, in one process, side by side (ratios, not absolute times: machines are shared):

1. **Per-tick cost** of the daemon's own tick (``loop.PolicyTick`` in RUN) plus the LowCmd_ encode + CRC the
   writer does for the G1 (``hw_drivers.codecs.unitree_hg``), as two figures, each as a ratio to a bare
   ``session.run`` of the same model (goal ≤ 2.0; also to a bare io_binding call, the cheapest onnxruntime call
   there is) and as a fraction of the control period:

   - ``compute``, the issue's quantity: per tick, observation + inference + decode (``PolicyRuntime.step``'s
     timers) + safety (check, state machine, filter: from step's return to the filtered command) + encode;
     ``meets_goal`` says whether its median ratio is ≤ 2.0;
   - ``tick``: the whole tick (also the state mailbox, requests, remote, publication, blackbox row) + encode,
     what the daemon really spends; ``tick_meets_goal``. ``bookkeeping`` = tick − compute.

   For the shipped squat policy (in a checkout), the standing policy and a BeyondMimic-sized MLP
   (obs → 512 → 256 → 128 → 29, ELU). Blocks of ticks alternate with blocks of bare calls (same machine load).
2. **Command-writer period error** at 500 Hz while the policy loop runs: the whole daemon on the sim backend in
   real time (robot on the test stand), |Δt between sends − 2 ms| and send lateness, median and p99.
3. **Fault → damping**: in that daemon, the time from a fault to the writer sending the damping command, for a NaN
   action (from the tick that produced it), a stale state (from the moment the device froze; the stale trigger
   waits ``stale_max_age_ms`` by design), and a disconnected device.
4. **Isolation** (``--isolation SECONDS``, issue 16): the writer's longest gap between sends, its period error
   (median, p99, max) and the watchdog trips at 500 Hz, with the writer as a thread and as its own process
   (``loop.writer_process``), each without and with the load (a thread holding the GIL in 50 ms bursts, two
   clients polling ``status``), all four in one run. Goal: < 4 ms and 0 trips for the process under load.
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from g1stack.contract.timing_stats import median_p99

if TYPE_CHECKING:
    from g1stack.deploy.policy_runtime import PolicyRuntime
    from g1stack.hw_drivers.types import JointCommand, RobotState

_T = TypeVar("_T")

GOAL_RATIO = 2.0
"""Per-tick compute over a bare onnxruntime call of the same model that the issue asks for."""

STAGES = ("obs", "inference", "decode", "safety", "encode")
"""The tick's compute stages, in order (``compute`` is their sum per tick)."""

"""The shipped squat tracking policy (159 → 512 → 256 → 128 → 29, with its reference motion), in a checkout."""


def _stats_us(ns: np.ndarray) -> dict[str, float]:
    return median_p99(ns, "us")


def _started(part: _T | None, what: str) -> _T:
    """A part of the daemon that ``Daemon.start`` builds (its writer, loops, rings …); RuntimeError before that."""
    if part is None:
        raise RuntimeError(f"bench: the daemon has no {what}: it is not started")
    return part


class _NanInjector:
    """Wraps a PolicyRuntime: once ``armed``, the network outputs NaN (as a diverged policy would)."""

    def __init__(self, runtime: PolicyRuntime) -> None:
        self._runtime = runtime
        self.armed = False
        self.fault_time = math.inf

    def __getattr__(self, name: str) -> Any:
        return getattr(self._runtime, name)

    def step(self, state: RobotState, velocity_command: np.ndarray | None = None) -> JointCommand:
        cmd = self._runtime.step(state, velocity_command)
        if self.armed:
            self._runtime.raw_action.fill(np.nan)
            cmd.q.fill(np.nan)
            if not math.isfinite(self.fault_time):
                self.fault_time = time.monotonic()
        return cmd


def measure_tick_cost(policy_path: Path, *, iterations: int = 2000, warmup: int = 200) -> dict[str, Any]:
    """Per-tick compute and the whole ``PolicyTick`` in RUN (plus the LowCmd_ encode) vs a bare ``session.run``.

    Returns, times in µs (median, p99 over ticks): ``compute`` (per tick obs + inference + decode + safety +
    encode), ``tick`` (the whole tick + encode), ``bookkeeping`` (tick − compute), ``stages``, the bare calls;
    ``compute_ratio_*`` and ``tick_ratio_*`` (over the bare ``session.run``; ``*_iobinding`` over the bare io_binding
    call), ``*_fraction_of_period_*`` (of the policy period), ``meets_goal`` (compute_ratio_median ≤ GOAL_RATIO,
    the issue's goal) and ``tick_meets_goal`` (the same for the whole tick).
    """
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.deploy import kernels
    from g1stack.deploy.config import RemoteConfig, StandConfig
    from g1stack.deploy.inputs import RemoteChords
    from g1stack.deploy.loop import CommandMailbox, PolicyTick, StateMailbox
    from g1stack.deploy.policy_runtime import PolicyRuntime
    from g1stack.deploy.safety import SafetyConfig, SafetyLayer
    from g1stack.deploy.state_machine import Mode, StateMachine
    from g1stack.deploy.telemetry import Blackbox
    from g1stack.hw_drivers.codecs.unitree_hg import LowCmdCodec
    from g1stack.hw_drivers.types import JointLimits, RobotState

    robot = g1_robot_spec("g1_29dof")
    names = robot.joint_names
    provides = {"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"}
    runtime = PolicyRuntime.load(policy_path, backend_joint_names=names, backend_provides=provides, robot=robot,
                                 control_dt=0.02)  # fmt: skip
    safety = SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(robot), robot)
    kp, kd = StandConfig().gains(robot, names)
    machine = StateMachine(names, default_q=robot.default_pos, stand_kp=kp, stand_kd=kd,
                           damping_kd=2.0, stand_s=0.0, run_blend_s=0.0)  # fmt: skip
    state = RobotState.allocate(names, has_imu=True)
    state.q[:] = robot.default_pos
    state.healthy, state.seq, state.timestamp = True, 1, time.monotonic()
    states, commands = StateMailbox(names, has_imu=True), CommandMailbox(names)
    states.publish(state, state.timestamp)
    blackbox = Blackbox(4096, len(names), runtime.spec.obs.dim, runtime.spec.action.num_actions)
    tick = PolicyTick(runtime=runtime, safety=safety, machine=machine, states=states, commands=commands, writer=None,
                      blackbox=blackbox, chords=RemoteChords(RemoteConfig()), on_event=lambda *a: None,
                      startup="passive")  # fmt: skip
    tick(time.monotonic(), 0.0)  # PASSIVE → consume the startup step
    tick._transition("stand", time.monotonic(), cause="bench")
    tick._transition("run", time.monotonic(), cause="bench")
    assert machine.mode is Mode.RUN
    kernels.install_codec_kernel()  # the daemon's encode path: compiled where numba is available
    codec = LowCmdCodec.for_robot(robot)
    clock = time.perf_counter_ns
    feed = {runtime.spec.onnx_input_name: runtime.obs.copy()}
    fetch = [runtime.spec.onnx_output_name]
    session = runtime.session
    # Stage samples, ns: the tick's own stage timings (PolicyRuntime.timings, the blackbox's t_safety), the encode.
    names = ("tick", *STAGES, "bare_session_run", "bare_iobinding")
    samples = {name: np.empty(iterations, dtype=np.int64) for name in names}
    # Blocks of ticks alternate with blocks of bare calls, so both see the same machine load; within a block the
    # calls run back to back (the bare calls in a warm cache, as a bare benchmark would run them).
    blocks = max(1, min(10, iterations // 100))
    edges = np.linspace(0, iterations, blocks + 1).astype(int)
    jitter = (state.q.copy(), np.nextafter(state.q, np.inf))
    for _ in range(warmup):
        session.run(fetch, feed)
        runtime._session_run()
    for b in range(blocks):
        lo, hi = int(edges[b]), int(edges[b + 1])
        for i in range(lo - (warmup if b == 0 else 0), hi):
            state.seq += 1
            now = time.monotonic()
            state.timestamp = now
            # A live encoder: one ulp of jitter each tick (a constant state while the policy commands motion is
            # exactly what the frozen-encoder trigger catches), outside the timed region like the publication.
            np.copyto(state.q, jitter[i & 1])
            states.publish(state, now)  # the writer's job, outside the timed region
            t0 = clock()
            tick(now, 0.0)
            t1 = clock()
            cmd = safety._out  # the filtered command the tick published
            codec.encode(cmd.q, cmd.dq, cmd.tau, cmd.kp, cmd.kd, mode_machine=robot.mode_machine)
            t2 = clock()
            if i >= lo:
                timings = runtime.timings
                samples["tick"][i] = t2 - t0
                samples["encode"][i] = t2 - t1
                samples["obs"][i] = int(timings.obs_s * 1e9)
                samples["inference"][i] = int(timings.inference_s * 1e9)
                samples["decode"][i] = int(timings.decode_s * 1e9)
                samples["safety"][i] = int(float(blackbox.t_safety[blackbox.next_row() - 1]) * 1e9)
        for key, call in (
            ("bare_session_run", lambda: session.run(fetch, feed)),
            ("bare_iobinding", runtime._session_run),
        ):
            out = samples[key]
            for i in range(lo, hi):
                t0 = clock()
                call()
                out[i] = clock() - t0
    if machine.mode is not Mode.RUN:
        raise RuntimeError(f"bench tick left RUN: {tick.safety_events[-1:] or tick.transitions[-1:]}")
    period_ns = runtime.spec.control_dt * 1e9
    # compute: the quantity, per tick the sum of that tick's stages (disjoint intervals: obs, inference and
    # decode inside PolicyRuntime.step, safety from step's return to the filtered command, the encode after the
    # tick). bookkeeping: the rest of the tick (mailbox, requests, remote, publication, blackbox row, call overhead).
    samples["compute"] = sum((samples[name] for name in STAGES), np.zeros(iterations, dtype=np.int64))
    samples["bookkeeping"] = samples["tick"] - samples["compute"]
    stats = {name: _stats_us(v) for name, v in samples.items()}
    tick_stats, compute_stats = stats["tick"], stats["compute"]
    bare_stats, bound_stats = stats["bare_session_run"], stats["bare_iobinding"]
    bare, bound = bare_stats["median_us"], bound_stats["median_us"]
    compute_ratio = compute_stats["median_us"] / bare
    tick_ratio = tick_stats["median_us"] / bare
    return {
        "model": policy_path.name,
        "obs_dim": runtime.spec.obs.dim,
        "iterations": iterations,
        "compiled": {"observation": runtime._fast_obs is not None, "kernels": kernels.AVAILABLE},
        "compute": compute_stats,
        "tick": tick_stats,
        "bookkeeping": stats["bookkeeping"],
        "stages": {name: stats[name] for name in STAGES},
        "encode": stats["encode"],
        "bare_session_run": bare_stats,
        "bare_iobinding": bound_stats,
        "compute_ratio_median": compute_ratio,
        "compute_ratio_p99": compute_stats["p99_us"] / bare_stats["p99_us"],
        "compute_ratio_median_iobinding": compute_stats["median_us"] / bound,
        "tick_ratio_median": tick_ratio,
        "tick_ratio_p99": tick_stats["p99_us"] / bare_stats["p99_us"],
        "tick_ratio_median_iobinding": tick_stats["median_us"] / bound,
        "compute_fraction_of_period_median": float(np.median(samples["compute"]) / period_ns),
        "compute_fraction_of_period_p99": float(np.percentile(samples["compute"], 99) / period_ns),
        "tick_fraction_of_period_median": float(np.median(samples["tick"]) / period_ns),
        "tick_fraction_of_period_p99": float(np.percentile(samples["tick"], 99) / period_ns),
        "meets_goal": bool(compute_ratio <= GOAL_RATIO),
        "tick_meets_goal": bool(tick_ratio <= GOAL_RATIO),
    }


def measure_daemon(
    *, writer_seconds: float = 3.0, fault_trials: int = 3, workdir: Path, realtime: bool = False
) -> dict[str, Any]:
    """Writer period error while the policy runs, and fault-to-damping times, on the sim backend in real time.

    realtime: run the writer and policy threads SCHED_FIFO (where permitted; the report says what was applied).
    """
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.deploy.config import ControlConfig, default_sim_config
    from g1stack.deploy.daemon import Daemon, write_standing_policy
    from g1stack.deploy.policy_runtime import PolicyRuntime
    from g1stack.deploy.state_machine import Mode
    from g1stack.hw_drivers.backends.sim import SimBackend

    config = default_sim_config(hold="fixed", name="bench")
    config = config.replace(control=ControlConfig(enabled=False))
    if realtime:
        config = config.replace(realtime=dataclasses.replace(config.realtime, enabled=True))
    robot_policy = write_standing_policy(g1_robot_spec("g1_29dof"), workdir / "standing.onnx", gains="stand",
                                         stand=config.stand)  # fmt: skip
    daemon = Daemon(config, session_dir=workdir / "session", console_log=False)
    # Built early so the runtime can be wrapped before start (the daemon loads nothing itself then).
    backend = daemon._build_backend()
    daemon.backend = backend
    runtime = PolicyRuntime.load(robot_policy, backend_joint_names=backend.joint_names,
                                 backend_provides=backend.provides, robot=daemon.robot, control_dt=0.02)  # fmt: skip
    injector = _NanInjector(runtime)
    daemon.runtime = injector  # type: ignore[assignment]  # a stand-in forwarding every other attribute to runtime
    result: dict[str, Any] = {}
    try:
        daemon.start()
        _wait_mode(daemon, Mode.RUN, 5.0)
        wl = _started(daemon.writer_log, "writer log")
        writer_loop, policy_loop = (
            _started(daemon.writer_loop, "writer loop"),
            _started(daemon.policy_loop, "policy loop"),
        )
        start_count = wl.count
        time.sleep(writer_seconds)
        rows = wl.snapshot()
        n = wl.count - start_count
        rows = {k: v[-n:] for k, v in rows.items()}
        sent = rows["w_t"] + rows["w_late"]
        period = 1.0 / config.loop.writer_rate_hz
        err = np.abs(np.diff(sent) - period) * 1e9
        result["writer"] = {
            "rate_hz": config.loop.writer_rate_hz,
            "cycles": int(n),
            "period_error": _stats_us(err),
            "send_lateness": _stats_us(rows["w_late"].astype(np.float64) * 1e9),
            "overruns": writer_loop.overruns,
            "policy_overruns": policy_loop.overruns,
            "policy_tick": _stats_us(
                _started(daemon.blackbox, "blackbox").snapshot()["t_tick"][-int(writer_seconds * 50) :] * 1e9
            ),
            "realtime": writer_loop.realtime_note,
        }
        if not isinstance(backend, SimBackend):
            raise RuntimeError(f"bench: the sim configuration built a {type(backend).__name__}")
        device = _started(backend.device, "simulated device")
        faults: dict[str, list[float]] = {"nan_action": [], "stale_state": [], "disconnected": []}
        for _ in range(fault_trials):
            for kind in faults:
                _rearm(daemon)
                writer = _started(daemon.writer, "writer")
                writer.arm_damping_probe()
                if kind == "nan_action":
                    injector.fault_time = math.inf
                    injector.armed = True
                    t_fault = None
                elif kind == "stale_state":
                    t_fault = time.monotonic()
                    device.faults.stale = True
                else:
                    t_fault = time.monotonic()
                    device.faults.disconnected = True
                deadline = time.monotonic() + 2.0
                while not math.isfinite(writer.first_damping_time) and time.monotonic() < deadline:
                    time.sleep(0.005)
                injector.armed = False
                device.faults.stale = device.faults.disconnected = False
                if t_fault is None:
                    t_fault = injector.fault_time
                faults[kind].append((writer.first_damping_time - t_fault) * 1e3)
                time.sleep(0.2)
        result["fault_to_damping_ms"] = {
            kind: {"median": float(np.median(v)), "max": float(np.max(v)), "trials": [round(x, 2) for x in v]}
            for kind, v in faults.items()
        }
        result["fault_to_damping_ms"]["note"] = (
            "nan_action: from the tick whose network output was NaN; stale_state and disconnected: from the "
            "fault injection. stale_state includes the configured stale_max_age_ms "
            f"({config.safety.stale_max_age_ms:g} ms) by design"
        )
    finally:
        daemon.shutdown(reason="bench end")
    return result


class _GilBurst:
    """A call holding the interpreter lock for ~``seconds`` of wall time in one C call (sorted() of a slice of a
    shuffled int list never releases it: the issue's "one GIL-holding C call"). Each call re-tunes the slice
    length towards the target from the wall time it took (the machine's load changes it). Returns that time."""

    def __init__(self, seconds: float) -> None:
        import random

        self.target = float(seconds)
        probe = list(range(200_000))
        random.Random(0).shuffle(probe)
        t0 = time.perf_counter()
        sorted(probe)
        per_item = (time.perf_counter() - t0) / len(probe)
        self.k = max(10_000, int(self.target / max(per_item, 1e-9)))
        self.data = list(range(4 * self.k))
        random.Random(1).shuffle(self.data)

    def __call__(self) -> float:
        t0 = time.perf_counter()
        sorted(self.data[: self.k])
        took = time.perf_counter() - t0
        scale = min(2.0, max(0.5, self.target / max(took, 1e-6)))
        self.k = int(min(len(self.data), max(10_000, self.k * scale)))
        return took


def _null_backend() -> Any:
    """A backend that reads a fixed healthy G1 state at the default pose and sends nowhere (the isolation
    benchmark's: only the writer itself in its process)."""
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.hw_drivers.base import HardwareBackend
    from g1stack.hw_drivers.types import JointLimits

    robot = g1_robot_spec("g1_29dof")

    class _Null(HardwareBackend):
        backend_name = "null"
        provides = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})

        def __init__(self) -> None:
            super().__init__(JointLimits.from_robot_spec(robot), has_imu=True)

        def _read(self, state: Any) -> bool:
            state.q[:] = robot.default_pos
            state.joint_fault[:] = 0
            state.joint_stamp[:] = time.monotonic()
            return True

        def _write(self, cmd: Any) -> None:
            pass

    return _Null()


class _Load:
    """The isolation benchmark's load: a thread holding the GIL in ``burst`` calls every 100 ms, and two threads
    asking the daemon for ``status`` over its control socket every 10 ms."""

    def __init__(self, burst: Callable[[], float], daemon: Any) -> None:
        import threading

        self.burst, self.daemon = burst, daemon
        self.held: list[float] = []
        self.polls = 0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._hog, daemon=True)]
        self._threads += [threading.Thread(target=self._poll, daemon=True) for _ in range(2)]

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t.is_alive():
                t.join(5.0)

    def _hog(self) -> None:
        while not self._stop.is_set():
            self.held.append(self.burst())
            self._stop.wait(0.05)

    def _poll(self) -> None:
        from g1stack.deploy.control_api import ControlError, request

        while not self._stop.is_set():
            try:
                request("status", socket_path=self.daemon.socket_path, timeout=2.0)
                self.polls += 1
            except ControlError:
                pass
            self._stop.wait(0.01)


def collect_writer_sends(writer_log: Any, first: int, seconds: float, what: str) -> np.ndarray:
    """The send times (s) of the writer's rows from row number ``first`` on, for ``seconds`` from now. Shape: (M,).

    The ring holds writer_log_s (10 s): it is read in chunks as it fills, each chunk overlapping the one before by
    a row so that the interval across them counts once. RuntimeError (naming ``what``) if rows were overwritten
    before they were read."""
    chunks, end = [], time.monotonic() + seconds
    while True:
        time.sleep(min(2.0, max(0.0, end - time.monotonic())))
        rows, nxt = writer_log.rows_since(first, ("w_t", "w_late"))
        if nxt - first > rows["w_t"].size:
            raise RuntimeError(f"{what}: {nxt - first - rows['w_t'].size} writer rows overwritten before read")
        chunks.append(rows["w_t"] + rows["w_late"].astype(np.float64))
        first = nxt - 1
        if time.monotonic() >= end:
            break
    return np.concatenate([chunks[0]] + [c[1:] for c in chunks[1:]])


def measure_isolation(*, seconds: float, workdir: Path, realtime: bool = False, backend: str = "sim") -> dict[str, Any]:
    """The writer's longest gap between sends and its period error at 500 Hz, and the watchdog trips, over
    ``seconds`` in RUN on the sim backend, for the writer as a thread and as its own process (``loop.writer_process``),
    each without and with the load: a thread of the policy process holding the GIL in 50 ms bursts (one every
    100 ms) and two control clients polling ``status`` every 10 ms. All four in this one run (same machine load).

    backend: ``sim`` (the MuJoCo G1 in real time: its plant thread runs in the writer's process and competes with
    it there) or ``null`` (``_null_backend``: a fixed healthy state, nothing else in the writer's process)."""
    from g1stack.deploy.config import ControlConfig, LoopConfig, default_sim_config
    from g1stack.deploy.daemon import Daemon
    from g1stack.deploy.state_machine import Mode

    burst = _GilBurst(0.05)
    out: dict[str, Any] = {
        "seconds": seconds,
        "backend": backend,
        "load": "GIL held ~50 ms every 100 ms + 2 clients polling status every 10 ms",
    }
    for mode in ("thread", "process"):
        for loaded in (False, True):
            folder = Path(tempfile.mkdtemp(prefix="g1s-iso-"))  # short: a Unix socket path is < 108 bytes
            config = default_sim_config(hold="fixed", name="bench-isolation")
            config = config.replace(
                control=ControlConfig(socket=str(folder / "d.sock")),
                loop=LoopConfig(writer_process=mode == "process"),
            )
            if realtime:
                config = config.replace(realtime=dataclasses.replace(config.realtime, enabled=True))
            daemon = Daemon(config, session_dir=folder / "session", console_log=False,
                            backend=_null_backend() if backend == "null" else None)  # fmt: skip
            load = _Load(burst, daemon) if loaded else None
            try:
                daemon.start()
                _wait_mode(daemon, Mode.RUN, 10.0)
                time.sleep(0.5)
                wl = _started(daemon.writer_log, "writer log")
                writer, tick = _started(daemon.writer, "writer"), _started(daemon.tick, "tick")
                policy_loop, writer_loop = (
                    _started(daemon.policy_loop, "policy loop"),
                    _started(daemon.writer_loop, "writer loop"),
                )
                first, trips0 = wl.count - 1, writer.watchdog_trips
                events0, overruns0 = len(tick.safety_events), policy_loop.overruns
                if load is not None:
                    load.start()
                sent = collect_writer_sends(wl, first, seconds, "isolation benchmark")
                if load is not None:
                    load.stop()
                gaps = np.diff(sent)
                period = 1.0 / config.loop.writer_rate_hz
                result = {
                    "cycles": int(sent.size),
                    "longest_gap_ms": float(gaps.max() * 1e3),
                    "period_error": {
                        **_stats_us(np.abs(gaps - period) * 1e9),
                        "max_us": float(np.abs(gaps - period).max() * 1e6),
                    },
                    "gaps_over_4ms": int(np.count_nonzero(gaps > 0.004)),
                    "watchdog_trips": writer.watchdog_trips - trips0,
                    "policy_overruns": policy_loop.overruns - overruns0,
                    "safety_events": [e.trigger for e in tick.safety_events[events0:]],
                    "mode_at_end": daemon.mode.name,
                    "realtime": writer_loop.realtime_note,
                }
                if load is not None:
                    result["gil_bursts"] = len(load.held)
                    result["gil_burst_ms_median"] = float(np.median(load.held) * 1e3) if load.held else None
                    result["status_polls"] = load.polls
                out[f"{mode}_{'load' if loaded else 'idle'}"] = result
            finally:
                if load is not None:
                    load.stop()
                daemon.shutdown(reason="bench end")
                shutil.rmtree(folder, ignore_errors=True)
    out["goal"] = "process_load: longest_gap_ms < 4 and watchdog_trips == 0"
    load = out["process_load"]
    out["meets_goal"] = bool(load["longest_gap_ms"] < 4.0 and load["watchdog_trips"] == 0)
    return out


def _wait_mode(daemon: Any, mode: Any, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while daemon.mode is not mode:
        if time.monotonic() > deadline:
            raise RuntimeError(f"daemon did not reach {mode.name} (in {daemon.mode.name})")
        time.sleep(0.01)


def _rearm(daemon: Any) -> None:
    """Back to RUN after a fault: reset (if ESTOP), stand, wait for the blend, run."""
    from g1stack.deploy.state_machine import Mode

    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        mode = daemon.mode
        if mode is Mode.RUN:
            time.sleep(0.1)  # settle
            return
        if mode is Mode.ESTOP:
            daemon.request("reset")
        elif mode is not Mode.STAND:
            daemon.request("stand")
        else:
            daemon.request("run")
        time.sleep(0.05)
    raise RuntimeError(f"could not re-arm (in {daemon.mode.name})")


def run(
    *,
    iterations: int = 2000,
    writer_seconds: float = 3.0,
    fault_trials: int = 3,
    daemon: bool = True,
    realtime: bool = False,
    isolation_seconds: float = 0.0,
    isolation_backends: tuple[str, ...] = ("null", "sim"),
) -> dict[str, Any]:
    """The whole benchmark as a JSON-ready dict (``g1stack bench deploy --json``).

    iterations: timed ticks per model; writer_seconds: writer timing window; fault_trials: injections per fault
    kind; daemon: False skips parts 2 and 3 (no simulator needed); realtime: SCHED_FIFO for the daemon's threads;
    isolation_seconds: > 0 adds part 4, ``measure_isolation`` (4 × that long), and only it runs when ``daemon`` is
    False and ``iterations`` is 0.
    """
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.deploy.standing_policy import build_standing_policy, standing_policy_spec, write_mlp_policy

    robot = g1_robot_spec("g1_29dof")
    with tempfile.TemporaryDirectory(prefix="g1stack-bench-deploy-") as tmp:
        folder = Path(tmp)
        standing = folder / "standing.onnx"
        build_standing_policy(robot, standing)
        mlp = folder / "mlp_512_256_128.onnx"
        write_mlp_policy(standing_policy_spec(robot), mlp, hidden=(512, 256, 128))
        report: dict[str, Any] = {
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
            "goal_ratio": GOAL_RATIO,
            "tick": {},
        }
        ticks = report["tick"]
        from g1stack.presets import shipped_policy_path

        if iterations > 0:
            ticks["squat"] = measure_tick_cost(shipped_policy_path(), iterations=iterations)
            ticks["standing"] = measure_tick_cost(standing, iterations=iterations)
            ticks["mlp"] = measure_tick_cost(mlp, iterations=iterations)
        if isolation_seconds > 0:
            report["isolation"] = {
                name: measure_isolation(
                    seconds=isolation_seconds, workdir=folder / "iso", realtime=realtime, backend=name
                )
                for name in isolation_backends
            }
        if daemon:
            report.update(measure_daemon(writer_seconds=writer_seconds, fault_trials=fault_trials,
                                         workdir=folder / "daemon", realtime=realtime))  # fmt: skip
    return report
