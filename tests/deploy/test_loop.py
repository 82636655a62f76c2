"""The loops without a simulator: absolute deadlines and re-basing, the command writer's watchdog and decay (hand-worked
numbers), state hand-over, and the policy tick: same-tick safety reactions, requests, the remote, no allocation."""

from __future__ import annotations

import gc
import math
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract import g1_robot_spec
from g1stack.deploy.config import RealtimeConfig, RemoteConfig, StandConfig
from g1stack.deploy.inputs import RemoteChords
from g1stack.deploy.loop import (
    CommandMailbox,
    CommandWriter,
    Periodic,
    PolicyTick,
    Request,
    StateMailbox,
    apply_realtime,
)
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.deploy.safety import SafetyConfig, SafetyLayer
from g1stack.deploy.standing_policy import build_standing_policy, standing_policy_spec, write_linear_policy
from g1stack.deploy.state_machine import Mode, StateMachine
from g1stack.deploy.telemetry import Blackbox, CommandKind, WriterLog
from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.codecs.wireless_remote import WirelessRemote, encode_wireless_remote, key_mask
from g1stack.hw_drivers.types import JointCommand, JointLimits, RobotState

G1 = g1_robot_spec("g1_29dof")
NAMES = G1.joint_names
PROVIDES = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})


class FakeBackend(HardwareBackend):
    """Records every command; reads a fixed healthy state (or fails / repeats on demand)."""

    backend_name = "fake"
    provides = PROVIDES

    def __init__(self) -> None:
        super().__init__(JointLimits.from_robot_spec(G1), has_imu=True)
        self.sent: list[JointCommand] = []
        self.fresh = True
        self.fail_read = False
        self.fail_write = False

    def _read(self, state: RobotState) -> bool:
        if self.fail_read:
            raise OSError("bus gone")
        if not self.fresh:
            return False
        state.q[:] = G1.default_pos
        state.joint_fault[:] = 0
        state.joint_stamp[:] = time.monotonic()
        return True

    def _write(self, cmd: JointCommand) -> None:
        if self.fail_write:
            raise OSError("write refused")
        self.sent.append(cmd.copy())


def active_backend() -> FakeBackend:
    backend = FakeBackend()
    backend.configure()
    backend.activate()
    return backend


def command(kp: float = 50.0, kd: float = 3.0, q: float = 0.1) -> JointCommand:
    cmd = JointCommand.zeros(NAMES)
    cmd.q[:], cmd.kp[:], cmd.kd[:], cmd.tau[:] = q, kp, kd, 1.0
    return cmd


def writer_for(backend: FakeBackend, **kw: object) -> tuple[CommandWriter, CommandMailbox, StateMailbox]:
    commands, states = CommandMailbox(NAMES), StateMailbox(NAMES, has_imu=True)
    args = {"policy_period_s": 0.02, "missed_deadlines": 3, "decay_s": 0.05, "log_ring": WriterLog(64)}
    args.update(kw)
    writer = CommandWriter(backend, commands, states, damping=JointCommand.damping(NAMES, 2.0), **args)  # type: ignore[arg-type]
    return writer, commands, states


# -- Periodic ------------------------------------------------------------------------------------------------------


def _run_periodic(period: float, fn, seconds: float, **kw: object) -> Periodic:
    loop = Periodic("test-periodic", period, fn, **kw).start()  # type: ignore[arg-type]
    time.sleep(seconds)
    loop.stop()
    return loop


def test_periodic_runs_on_absolute_deadlines_without_drift() -> None:
    # A 3 ms body in a 10 ms period: on relative sleeps the period would stretch to 13 ms (23 calls in 0.3 s).
    starts: list[float] = []

    def body(now: float, lateness: float) -> None:
        starts.append(now - lateness)  # the deadline of this call
        time.sleep(0.003)

    loop = _run_periodic(0.01, body, 0.3)
    deadlines = np.array(starts)
    steps = np.diff(deadlines)
    if loop.rebases == 0:  # a shared machine may stall us for a period; then the schedule re-bases once
        np.testing.assert_allclose(steps, 0.01, atol=1e-9)  # exactly start + k·period
    assert len(starts) >= 25, f"only {len(starts)} calls in 0.3 s at 10 ms"


def test_periodic_counts_overruns_and_rebases_instead_of_bursting() -> None:
    times: list[float] = []

    def body(now: float, lateness: float) -> None:
        times.append(now)
        if len(times) == 3:
            time.sleep(0.035)  # 3.5 periods

    loop = _run_periodic(0.01, body, 0.2)
    assert loop.overruns >= 1
    assert loop.missed_deadlines >= 3
    assert loop.rebases >= 1
    gaps = np.diff(times[3:8])
    # After the re-base the calls come a period apart again, not three back to back to catch up.
    assert np.all(gaps > 0.005), gaps


def test_periodic_reports_an_error_and_ends() -> None:
    errors: list[BaseException] = []

    def body(now: float, lateness: float) -> None:
        raise RuntimeError("boom")

    loop = Periodic("test-error", 0.01, body, on_error=errors.append).start()
    loop.thread.join(1.0)
    assert not loop.is_alive()
    assert isinstance(errors[0], RuntimeError) and loop.error is errors[0]


def test_apply_realtime_says_what_it_did() -> None:
    notes: list[str] = []
    thread = threading.Thread(
        target=lambda: notes.append(apply_realtime("probe", RealtimeConfig(enabled=True, cpus=(0,)), 10))
    )
    thread.start()
    thread.join()
    note = notes[0]
    # Either outcome is fine here (root in a container may or may not have CAP_SYS_NICE); it must be explained.
    assert "SCHED_FIFO priority 10" in note
    assert "pinned to CPUs [0]" in note or "refused" in note
    assert "normal priority (realtime.enabled is false)" in apply_realtime("probe", RealtimeConfig(), 10)


# -- the command writer --------------------------------------------------------------------------------------------


def test_writer_sends_zero_torque_until_the_policy_publishes_then_the_latest_command() -> None:
    backend = active_backend()
    writer, commands, _ = writer_for(backend)
    writer.cycle(0.0, 0.0)
    assert writer.last_kind is CommandKind.PASSIVE and np.all(backend.sent[-1].kp == 0.0)
    commands.publish(command(kp=50.0), CommandKind.RUN, 7, 1.0)
    writer.cycle(1.001, 0.0)
    np.testing.assert_array_equal(backend.sent[-1].kp, 50.0)
    assert writer.last_kind is CommandKind.RUN
    assert writer.ring.w_tick[writer.ring.next_row() - 1] == 7


def test_writer_decays_to_damping_after_k_missed_deadlines_hand_worked() -> None:
    # K = 3 at 20 ms: a command older than (3 + 0.5)·20 = 70 ms trips; then 50 ms of blend into damping.
    backend = active_backend()
    events: list[tuple[str, str]] = []
    writer, commands, _ = writer_for(backend, on_event=lambda kind, reason: events.append((kind, reason)))
    commands.publish(command(kp=50.0, kd=3.0, q=0.1), CommandKind.RUN, 1, 10.0)
    writer.cycle(10.069, 0.0)
    assert not writer.watchdog_tripped and writer.last_kind is CommandKind.RUN
    writer.cycle(10.071, 0.0)  # trips: α = 0, still the last command
    assert writer.watchdog_tripped and writer.last_kind is CommandKind.DECAY
    assert events and events[0][0] == "watchdog" and "no command from the policy for 71 ms" in events[0][1]
    np.testing.assert_allclose(backend.sent[-1].kp, 50.0)
    writer.cycle(10.096, 0.0)  # α = 0.5: kp 25, kd = 0.5·3 + 0.5·2 = 2.5, τ 0.5, q* held
    sent = backend.sent[-1]
    np.testing.assert_allclose(sent.kp, 25.0)
    np.testing.assert_allclose(sent.kd, 2.5)
    np.testing.assert_allclose(sent.tau, 0.5)
    np.testing.assert_allclose(sent.q, 0.1)
    writer.cycle(10.121, 0.0)  # α = 1: the damping command
    assert writer.last_kind is CommandKind.WATCHDOG
    assert np.all(backend.sent[-1].kp == 0.0) and np.all(backend.sent[-1].kd == 2.0)
    # Latched: a late command from the policy does not undo it …
    commands.publish(command(kp=60.0), CommandKind.RUN, 2, 10.2)
    writer.cycle(10.201, 0.0)
    assert writer.last_kind is CommandKind.WATCHDOG
    # … until the policy loop acknowledges (it has switched to DAMP).
    commands.publish(JointCommand.damping(NAMES, 2.0), CommandKind.DAMP, 3, 10.22)
    writer.acknowledge()
    writer.cycle(10.221, 0.0)
    assert writer.last_kind is CommandKind.DAMP and writer.watchdog_trips == 1


def test_writer_damps_at_once_when_the_policy_thread_is_dead() -> None:
    backend = active_backend()
    alive = [True]
    events: list[tuple[str, str]] = []
    writer, commands, _ = writer_for(backend, policy_alive=lambda: alive[0], on_event=lambda *e: events.append(e))
    commands.publish(command(kp=50.0), CommandKind.RUN, 1, 0.0)
    writer.cycle(0.001, 0.0)
    alive[0] = False
    writer.cycle(0.003, 0.0)
    assert writer.last_kind is CommandKind.WATCHDOG and np.all(backend.sent[-1].kp == 0.0)
    writer.cycle(0.005, 0.0)
    assert events == [("watchdog", "the policy thread is not running")]  # reported once


def test_writer_shutdown_sends_damping_whatever_was_published() -> None:
    backend = active_backend()
    writer, commands, _ = writer_for(backend)
    commands.publish(command(kp=50.0), CommandKind.RUN, 1, 0.0)
    writer.shutdown = True
    writer.cycle(0.001, 0.0)
    assert writer.last_kind is CommandKind.SHUTDOWN
    assert np.all(writer.last_sent.kp == 0.0) and np.all(writer.last_sent.kd == 2.0)


def test_writer_passes_fresh_states_and_faults_on_with_the_age_of_their_data() -> None:
    backend = active_backend()
    writer, _, states = writer_for(backend)
    out = RobotState.allocate(NAMES, has_imu=True)
    writer.cycle(0.0, 0.0)
    assert states.read_into(out) == 1 and out.healthy and states.fresh.is_set()
    fresh_time = out.timestamp
    backend.fresh = False  # nothing new, nothing wrong (a 500 Hz read of a 200 Hz plant): not passed on
    writer.cycle(0.002, 0.0)
    assert states.version == 1
    backend.fail_read = True  # the backend raises: DISCONNECTED, passed on with the old data's time
    writer.cycle(0.004, 0.0)
    assert states.read_into(out) == 2
    assert not out.healthy and np.all(out.joint_fault == 6)
    assert out.timestamp == fresh_time


def test_writer_counts_failed_writes() -> None:
    backend = active_backend()
    writer, _, _ = writer_for(backend)
    backend.fail_write = True
    for i in range(CommandWriter.WRITE_FAILURES_TO_REPORT):
        writer.cycle(i * 0.002, 0.0)
    assert writer.write_failures == CommandWriter.WRITE_FAILURES_TO_REPORT and writer.write_failing
    backend.fail_write = False
    writer.cycle(1.0, 0.0)
    assert not writer.write_failing


# -- the policy tick -----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def standing(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("loop") / "standing.onnx"
    build_standing_policy(G1, path)
    return path


class Harness:
    """A PolicyTick wired to mailboxes the test fills (no threads, no backend)."""

    def __init__(self, policy: Path | None, *, startup: str = "passive", safety: SafetyConfig | None = None) -> None:
        self.runtime = (
            PolicyRuntime.load(policy, backend_joint_names=NAMES, backend_provides=PROVIDES, robot=G1, control_dt=0.02)
            if policy is not None
            else None
        )
        self.safety = SafetyLayer(safety or SafetyConfig(), JointLimits.from_robot_spec(G1), G1)
        kp, kd = StandConfig().gains(G1, NAMES)
        self.machine = StateMachine(NAMES, default_q=G1.default_pos, stand_kp=kp, stand_kd=kd, damping_kd=2.0,
                                    stand_s=0.1, run_blend_s=0.1)  # fmt: skip
        self.states, self.commands = StateMailbox(NAMES, has_imu=True), CommandMailbox(NAMES)
        self.events: list[tuple[str, dict]] = []
        dims = (self.runtime.spec.obs.dim, 29) if self.runtime else (0, 0)
        self.blackbox = Blackbox(256, len(NAMES), *dims)
        self.tick = PolicyTick(
            runtime=self.runtime,
            safety=self.safety,
            machine=self.machine,
            states=self.states,
            commands=self.commands,
            writer=None,
            blackbox=self.blackbox,
            chords=RemoteChords(RemoteConfig()),
            on_event=lambda kind, payload: self.events.append((kind, payload)),
            startup=startup,
        )
        self.state = RobotState.allocate(NAMES, has_imu=True)
        self.state.q[:] = G1.default_pos
        self.state.healthy = True
        self.now = 100.0
        self.out = JointCommand.zeros(NAMES)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.now += 0.02
            self.state.seq += 1
            self.state.timestamp = self.now
            self.states.publish(self.state, self.now)
            self.tick(self.now, 0.0)

    def published(self) -> tuple[JointCommand, CommandKind]:
        kind, _, _ = self.commands.read_into(self.out)
        return self.out, kind

    def to_run(self) -> None:
        self.tick._transition("stand", self.now, cause="test")
        self.step(8)
        self.tick._transition("run", self.now, cause="test")
        self.step(8)
        assert self.machine.mode is Mode.RUN


def test_startup_run_goes_stand_then_run(standing: Path) -> None:
    h = Harness(standing, startup="run")
    h.step(1)
    assert h.machine.mode is Mode.STAND
    h.step(10)
    assert h.machine.mode is Mode.RUN
    causes = [p["cause"] for kind, p in h.events if kind == "transition"]
    assert causes == ["startup", "startup"]


def test_a_safety_trigger_damps_in_the_same_tick(standing: Path) -> None:
    h = Harness(standing)
    h.to_run()
    h.state.q[3] = np.nan  # left knee
    h.step(1)
    assert h.machine.mode is Mode.DAMP
    cmd, kind = h.published()
    assert kind is CommandKind.DAMP and np.all(cmd.kp == 0.0)
    (event,) = [p for k, p in h.events if k == "safety"]
    assert event["trigger"] == "nonfinite" and event["acted"] == "DAMP" and "left_knee_joint" in event["reason"]
    row = (h.blackbox.count - 1) % h.blackbox.capacity
    assert h.blackbox.mode[row] == Mode.DAMP and h.blackbox.verdict[row] == 1


def test_an_estop_trigger_latches(standing: Path) -> None:
    h = Harness(standing, safety=SafetyConfig(fall_action="estop"))
    h.to_run()
    h.state.imu_quat[:] = [np.cos(0.6), np.sin(0.6), 0.0, 0.0]  # 69° roll
    h.step(2)
    assert h.machine.mode is Mode.ESTOP
    reply = h.tick.submit(Request("stand"))
    h.step(1)
    assert reply.result["ok"] is False and "ESTOP is latched" in reply.result["error"]


def test_requests_are_answered_with_the_reason(standing: Path) -> None:
    h = Harness(standing)
    run = h.tick.submit(Request("run"))
    velocity = h.tick.submit(Request("set_velocity", {"velocity": np.array([0.5, 0.0, 0.1])}))
    bad = h.tick.submit(Request("fly"))
    h.step(1)
    assert run.done.is_set() and run.result == {
        "ok": False,
        "error": "run is not allowed from PASSIVE: STAND first (run is only entered from a completed STAND)",
        "state": "PASSIVE",
    }
    assert velocity.result["ok"] and h.tick.velocity.tolist() == [0.5, 0.0, 0.1]
    assert bad.result["ok"] is False and "unknown transition 'fly'" in bad.result["error"]


def test_run_without_a_policy_is_refused() -> None:
    h = Harness(None)
    h.tick._transition("stand", h.now, cause="test")
    h.step(8)
    req = h.tick.submit(Request("run"))
    h.step(1)
    assert req.result["ok"] is False and "no policy loaded" in req.result["error"]


def test_remote_chords_drive_the_state_machine(standing: Path) -> None:
    h = Harness(standing)

    def press(*keys: str) -> None:
        mask = key_mask(*keys) if keys else 0
        raw = encode_wireless_remote(WirelessRemote(keys=mask, lx=0.0, rx=0.0, ry=0.0, l2=0.0, ly=0.0))
        h.state.wireless_remote[:] = np.frombuffer(raw, dtype=np.uint8)
        h.step(1)

    press("L2", "A")
    assert h.machine.mode is Mode.STAND
    press("L2", "A")  # held: nothing more
    press()
    h.step(8)
    press("R1", "A")
    assert h.machine.mode is Mode.RUN
    press()
    press("select")
    assert h.machine.mode is Mode.ESTOP
    press()
    press("L2", "start")
    assert h.machine.mode is Mode.DAMP
    assert {p["cause"] for k, p in h.events if k == "transition"} == {"remote"}


def test_the_tick_allocates_nothing_in_run(standing: Path) -> None:
    h = Harness(standing)
    h.to_run()
    gc.collect()
    tracemalloc.start()
    try:
        h.step(500)  # the first traced ticks refill CPython's free lists (see test_policy_runtime)
        start, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        h.step(1000)
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert h.machine.mode is Mode.RUN
    assert current - start < 1024, f"{current - start} bytes stayed after 1000 ticks"
    assert peak - start < 8 * 1024, f"peak {peak - start} bytes above the start"


def test_the_tick_records_obs_and_action_in_run_only(standing: Path) -> None:
    h = Harness(standing)
    h.step(1)
    row = (h.blackbox.count - 1) % h.blackbox.capacity
    assert np.all(np.isnan(h.blackbox.obs[row]))
    h.to_run()
    row = (h.blackbox.count - 1) % h.blackbox.capacity
    np.testing.assert_array_equal(h.blackbox.obs[row], h.runtime.obs[0])
    assert math.isfinite(float(h.blackbox.t_inference[row]))


def test_nan_policy_output_damps_and_never_reaches_the_command(tmp_path: Path) -> None:
    spec = standing_policy_spec(G1)
    bias = np.zeros(29)
    bias[0] = np.nan
    path = write_linear_policy(spec, tmp_path / "nan.onnx", np.zeros((spec.obs.dim, 29)), bias=bias)
    h = Harness(path)
    h.tick._transition("stand", h.now, cause="test")
    h.step(8)
    h.tick._transition("run", h.now, cause="test")
    h.step(1)
    assert h.machine.mode is Mode.DAMP
    cmd, kind = h.published()
    assert kind is CommandKind.DAMP and np.all(np.isfinite(cmd.q))
    assert any(k == "safety" and p["trigger"] == "nonfinite" and "raw action[0]" in p["reason"] for k, p in h.events)


def test_the_compiled_blackbox_row_equals_the_numpy_row(standing: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Two ticks through the same sequence (startup, STAND, the RUN blend, RUN): one writes RUN rows with
    # kernels.blackbox_row, one with numpy. Every column but the stage timings is equal, bit for bit.
    from g1stack.deploy import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    calls = []
    row = kernels.blackbox_row
    monkeypatch.setattr(kernels, "blackbox_row", lambda *a: calls.append(1) or row(*a))
    compiled, numpy_rows = Harness(standing), Harness(standing)
    numpy_rows.tick.row_kernel = False
    for h in (compiled, numpy_rows):
        h.to_run()
        h.step(10)
    assert len(calls) > 10  # the RUN ticks of the first harness
    a, b = compiled.blackbox.snapshot(), numpy_rows.blackbox.snapshot()
    assert a.keys() == b.keys() and len(a["tick"]) == 8 + 8 + 10
    for key in a:
        if key in ("t_obs", "t_inference", "t_safety", "t_tick"):
            assert np.all(np.isfinite(a[key])) and np.all(a[key] >= 0.0), key
            continue
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert a["mode"][-1] == Mode.RUN and np.all(a["ref_frame"] == -1)  # the standing policy has no motion


def test_run_ticks_after_the_hand_over_filter_through_one_call(standing: Path) -> None:
    # RUN after the hand-over with no trigger on: check_and_filter, whose filtered command is what is published.
    h = Harness(standing)
    h.to_run()
    assert h.machine.handed_over(h.now + 0.02)
    h.step(1)
    assert h.safety.filtered is h.safety._out
    out, kind = h.published()
    assert kind is CommandKind.RUN
    np.testing.assert_array_equal(out.q, h.safety._out.q)
    # A NaN state: the verdict is not ok, nothing is filtered, the same tick damps.
    h.state.dq[4] = np.nan
    h.step(1)
    assert h.safety.filtered is None and h.machine.mode is Mode.DAMP
    assert h.published()[1] is CommandKind.DAMP
