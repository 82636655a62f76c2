"""The whole daemon on the MuJoCo backend in real time (robot on the test stand), with faults injected while it runs.

Every fault ends in DAMP (or a refusal to arm) with the reason recorded: stale state, a disconnected device, dropped
replies, a backend whose reads raise, NaN and huge policy outputs, a too-slow policy (the writer decays to damping on
its own), corrupt / truncated ONNX files and policies that do not fit the robot (refused by load-policy), garbage on
the control socket (answered, the daemon carries on). One daemon serves the module; each test re-arms it first.
"""

from __future__ import annotations

import json
import math
import shutil
import socket
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from g1stack.contract import g1_robot_spec
from g1stack.deploy.config import ControlConfig, LoopConfig, RunConfig, StandConfig, default_sim_config
from g1stack.deploy.control_api import request
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.standing_policy import build_standing_policy, standing_policy_spec, write_linear_policy
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import DAMPING_KINDS, CommandKind, load_log

G1 = g1_robot_spec("g1_29dof")


def wait_for(predicate: Callable[[], bool], timeout: float = 3.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what or predicate}")
        time.sleep(0.01)


def fault_config(folder: Path, **loop: Any):
    config = default_sim_config(hold="fixed", name="faults")
    return config.replace(
        control=ControlConfig(socket=str(folder / "d.sock")),
        stand=StandConfig(duration_s=0.2, gain_scale=dict(config.stand.gain_scale)),
        run=RunConfig(blend_s=0.1),
        loop=LoopConfig(**loop),
    )


@pytest.fixture(scope="module")
def folder() -> Iterator[Path]:
    path = Path(tempfile.mkdtemp(prefix="g1s-faults-"))  # short: the socket path must stay < 108 bytes
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="module")
def policies(folder: Path) -> dict[str, Path]:
    spec = standing_policy_spec(G1)
    zeros = np.zeros((spec.obs.dim, 29))
    nan_bias, huge_bias = np.zeros(29), np.zeros(29)
    nan_bias[0], huge_bias[3] = np.nan, 100.0
    standing = folder / "standing.onnx"
    build_standing_policy(G1, standing)
    data = standing.read_bytes()
    (folder / "truncated.onnx").write_bytes(data[: len(data) // 2])
    (folder / "corrupt.onnx").write_bytes(b"\x08\x07garbage" + bytes(range(256)) * 4)
    slow_dt = folder / "dt40.onnx"
    build_standing_policy(G1, slow_dt, control_dt=0.04)
    other_robot = folder / "waist_locked.onnx"
    build_standing_policy(g1_robot_spec("g1_29dof_waist_locked"), other_robot)
    return {
        "standing": standing,
        "nan": write_linear_policy(spec, folder / "nan.onnx", zeros, bias=nan_bias),
        "huge": write_linear_policy(spec, folder / "huge.onnx", zeros, bias=huge_bias),
        "truncated": folder / "truncated.onnx",
        "corrupt": folder / "corrupt.onnx",
        "dt40": slow_dt,
        "other_robot": other_robot,
    }


@pytest.fixture(scope="module")
def daemon(folder: Path, policies: dict[str, Path]) -> Iterator[Daemon]:
    d = Daemon(fault_config(folder), session_dir=folder / "session", console_log=False)
    d.start()
    try:
        wait_for(lambda: d.mode is Mode.RUN, 5.0, "RUN after start-up")
        yield d
    finally:
        d.shutdown(reason="test end")


def ctl(daemon: Daemon, op: str, **args: Any) -> dict[str, Any]:
    return request(op, socket_path=daemon.socket_path, **args)


def rearm(daemon: Daemon) -> None:
    """Back to RUN with the standing policy and no faults."""
    device = daemon.backend.device
    device.faults.stale = device.faults.disconnected = False
    device.faults.drop_rate = 0.0
    deadline = time.monotonic() + 5.0
    while daemon.mode is not Mode.RUN:
        assert time.monotonic() < deadline, f"could not re-arm from {daemon.mode.name}"
        mode = daemon.mode
        if mode is Mode.ESTOP:
            daemon.request("reset")
        elif mode is Mode.STAND:
            daemon.request("run")
        else:
            daemon.request("stand")
        time.sleep(0.05)
    time.sleep(0.1)


def last_transition(daemon: Daemon) -> dict[str, Any]:
    return [e for e in daemon.events if e["kind"] == "transition"][-1]


def damped_for(daemon: Daemon, fault: Callable[[], None], timeout: float = 2.0) -> dict[str, Any]:
    """Inject ``fault`` in RUN; return the transition that left RUN. Checks the damping command went out."""
    rearm(daemon)
    before = len(daemon.events)
    fault()
    wait_for(lambda: daemon.mode is Mode.DAMP, timeout, "DAMP after the fault")
    wait_for(lambda: daemon.writer.last_kind in DAMPING_KINDS, 1.0, "the damping command")
    assert np.all(daemon.writer.last_sent.kp == 0.0)
    left = [e for e in daemon.events[before:] if e["kind"] == "transition" and e["source"] == "RUN"]
    assert left, daemon.events[before:]
    return left[0]


def test_daemon_runs_with_zero_safety_events(daemon: Daemon) -> None:
    rearm(daemon)
    status = ctl(daemon, "status")
    assert status["ok"] and status["state"] == "RUN"
    assert status["safety"]["events"] == 0 or all(e["trigger"] for e in status["safety"]["recent"])
    assert set(status["latency_us"]) >= {"read", "obs", "inference", "safety", "write", "tick"}
    assert math.isfinite(status["latency_us"]["inference"]["median_us"])
    assert status["backend"]["healthy"] and status["writer"]["alive"] and status["loop"]["alive"]


def test_stale_state_damps(daemon: Daemon) -> None:
    device = daemon.backend.device
    t = damped_for(daemon, lambda: setattr(device.faults, "stale", True))
    assert t["cause"] == "safety" and ("ms old" in t["reason"] or "has not advanced" in t["reason"])


def test_disconnected_device_damps(daemon: Daemon) -> None:
    device = daemon.backend.device
    t = damped_for(daemon, lambda: setattr(device.faults, "disconnected", True))
    assert t["cause"] == "safety" and "DISCONNECTED" in t["reason"]


def test_dropped_replies_damp(daemon: Daemon) -> None:
    device = daemon.backend.device
    t = damped_for(daemon, lambda: setattr(device.faults, "drop_rate", 1.0))
    assert t["cause"] == "safety" and (
        "TIMEOUT" in t["reason"] or "ms old" in t["reason"] or "unhealthy" in t["reason"]
    )


def test_a_backend_whose_reads_raise_damps(daemon: Daemon, monkeypatch: pytest.MonkeyPatch) -> None:
    device = daemon.backend.device
    errors = daemon.backend.health.backend_errors

    def broken(*args: object) -> None:
        raise RuntimeError("bus driver crashed")

    t = damped_for(daemon, lambda: monkeypatch.setattr(device, "poll", broken))
    monkeypatch.undo()
    assert "DISCONNECTED" in t["reason"]
    assert daemon.backend.health.backend_errors > errors
    assert "bus driver crashed" in daemon.backend.health.last_fault


def _load(daemon: Daemon, path: Path) -> dict[str, Any]:
    ctl(daemon, "stop")
    wait_for(lambda: daemon.mode is Mode.DAMP)
    return ctl(daemon, "load-policy", path=str(path))


def test_nan_actions_damp(daemon: Daemon, policies: dict[str, Path]) -> None:
    try:
        assert _load(daemon, policies["nan"])["ok"]
        ctl(daemon, "stand")
        wait_for(lambda: daemon.machine.stand_complete(time.monotonic()))
        assert ctl(daemon, "run")["ok"]
        wait_for(lambda: daemon.mode is Mode.DAMP)
        t = last_transition(daemon)
        assert t["source"] == "RUN" and t["cause"] == "safety" and "raw action[0] is nan" in t["reason"]
        arrays, _ = load_log(daemon.session_dir)  # the blackbox of the last fault dump, or any
        assert arrays["t"].size
    finally:
        assert _load(daemon, policies["standing"])["ok"]


def test_huge_actions_damp(daemon: Daemon, policies: dict[str, Path]) -> None:
    try:
        assert _load(daemon, policies["huge"])["ok"]
        ctl(daemon, "stand")
        wait_for(lambda: daemon.machine.stand_complete(time.monotonic()))
        ctl(daemon, "run")
        wait_for(lambda: daemon.mode is Mode.DAMP)
        t = last_transition(daemon)
        assert t["cause"] == "safety" and "raw action reaches 100" in t["reason"]
    finally:
        assert _load(daemon, policies["standing"])["ok"]


class SlowRuntime:
    """A policy runtime whose step takes 100 ms (five periods): the policy misses its deadlines."""

    def __init__(self, runtime: Any) -> None:
        self._runtime = runtime

    def __getattr__(self, name: str) -> Any:
        return getattr(self._runtime, name)

    def step(self, state: Any, velocity: Any = None) -> Any:
        time.sleep(0.1)
        return self._runtime.step(state, velocity)


def test_a_too_slow_policy_makes_the_writer_decay_to_damping(daemon: Daemon) -> None:
    original = daemon.runtime
    ctl(daemon, "stop")
    wait_for(lambda: daemon.mode is Mode.DAMP)
    columns = daemon.blackbox.policy_columns(original.spec.obs.dim, original.spec.action.num_actions)
    assert daemon.request("swap_policy", runtime=SlowRuntime(original), columns=columns)["ok"]
    trips = daemon.writer.watchdog_trips
    try:
        ctl(daemon, "stand")
        wait_for(lambda: daemon.machine.stand_complete(time.monotonic()))
        ctl(daemon, "run")
        wait_for(lambda: daemon.writer.watchdog_trips > trips, 2.0, "the writer watchdog")
        wait_for(lambda: daemon.mode is Mode.DAMP, 2.0)
        t = last_transition(daemon)
        assert t["cause"] == "watchdog" and "no command from the policy" in t["reason"]
        kinds = daemon.writer_log.snapshot()["w_kind"]
        assert CommandKind.DECAY in kinds or CommandKind.WATCHDOG in kinds  # the writer damped by itself
        assert daemon.policy_loop.overruns > 0
    finally:
        ctl(daemon, "stop")
        assert daemon.request("swap_policy", runtime=original, columns=columns)["ok"]


@pytest.mark.parametrize(
    ("name", "match", "refusal"),
    [
        ("truncated", "corrupt, truncated or not an ONNX model", "load"),
        ("corrupt", "corrupt, truncated or not an ONNX model", "load"),
        ("dt40", "control_dt", "contract"),
        ("other_robot", "robot.variant", "contract"),
    ],
)
def test_bad_policies_are_refused_with_the_reason(
    daemon: Daemon, policies: dict[str, Path], name: str, match: str, refusal: str
) -> None:
    before = daemon.runtime
    reply = _load(daemon, policies[name])
    assert reply["ok"] is False and match in reply["error"] and reply["refusal"] == refusal
    assert daemon.runtime is before and daemon.mode is Mode.DAMP


def test_load_policy_is_refused_outside_damp(daemon: Daemon, policies: dict[str, Path]) -> None:
    rearm(daemon)
    reply = ctl(daemon, "load-policy", path=str(policies["standing"]))
    assert reply["ok"] is False and "refused in RUN" in reply["error"]


def test_socket_garbage_is_answered_and_the_daemon_keeps_running(daemon: Daemon) -> None:
    rearm(daemon)
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(2.0)
        s.connect(str(daemon.socket_path))
        s.sendall(b'garbage\n{"op": "launch"}\n{"op": "set-command", "velocity": "fast"}\n{"op": "set-command"}\n')
        data = b""
        while data.count(b"\n") < 4:
            data += s.recv(65536)
    replies = [json.loads(line) for line in data.splitlines()]
    assert [r["ok"] for r in replies] == [False] * 4
    assert "not JSON" in replies[0]["error"] and "unknown op" in replies[1]["error"]
    assert "velocity" in replies[2]["error"] and "needs 'velocity'" in replies[3]["error"]
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(str(daemon.socket_path))
        s.sendall(b"\x00" * 200_000)  # a huge line without newline
        assert b"too long" in s.recv(65536)
    assert daemon.mode is Mode.RUN and ctl(daemon, "ping")["ok"]


def test_set_command_is_refused_for_a_policy_without_a_velocity_term(daemon: Daemon) -> None:
    reply = ctl(daemon, "set-command", velocity=[0.3, 0.0, 0.0])
    assert reply["ok"] is False and "velocity_command" in reply["error"]
    assert "tracks no motion" in ctl(daemon, "set-command", motion="dance")["error"]


def test_estop_latches_until_reset(daemon: Daemon) -> None:
    rearm(daemon)
    assert ctl(daemon, "estop")["state"] == "ESTOP"
    refused = ctl(daemon, "stand")
    assert refused["ok"] is False and "ESTOP is latched" in refused["error"]
    assert ctl(daemon, "reset")["state"] == "DAMP"


def test_fault_dumps_were_written(daemon: Daemon) -> None:
    wait_for(lambda: len(daemon._worker.fault_dumps) > 0, 2.0, "a fault dump")
    arrays, meta = load_log(daemon._worker.fault_dumps[0])
    assert meta["dump_reason"].startswith("safety") and arrays["mode"].size > 0


def test_an_exception_in_the_policy_loop_damps_and_stops(tmp_path: Path, folder: Path) -> None:
    d = Daemon(fault_config(folder).replace(control=ControlConfig(enabled=False)), session_dir=tmp_path,
               console_log=False)  # fmt: skip
    d.start()
    try:
        wait_for(lambda: d.mode is Mode.RUN, 5.0)

        def explode(*args: object) -> None:
            raise RuntimeError("policy bug")

        d.runtime.step = explode  # instance attribute: only this daemon's runtime
        wait_for(lambda: d.stopping, 2.0, "the daemon to stop")
        assert "policy loop failed: RuntimeError: policy bug" in d.stop_reason
        wait_for(lambda: not d.policy_loop.is_alive())
        wait_for(lambda: d.writer.last_kind in DAMPING_KINDS, 1.0)
        assert np.all(d.writer.last_sent.kp == 0.0)
    finally:
        d.shutdown()
    _, meta = load_log(d.final_dump)
    assert meta["last_command"]["kind"] in {k.name for k in DAMPING_KINDS}
    assert any(e["kind"] == "error" and "policy bug" in e["reason"] for e in meta["events"])


def test_a_corrupt_policy_is_refused_before_the_motors_are_reachable(tmp_path: Path, policies: dict) -> None:
    from g1stack.deploy.config import PolicyConfig
    from g1stack.deploy.errors import PolicyLoadError
    from g1stack.hw_drivers.base import Lifecycle

    config = fault_config(tmp_path).replace(
        policy=PolicyConfig(path=str(policies["truncated"])), control=ControlConfig(enabled=False)
    )
    d = Daemon(config, session_dir=tmp_path / "s", console_log=False)
    with pytest.raises(PolicyLoadError, match="truncated"):
        d.start()
    assert d.backend.lifecycle in (Lifecycle.UNCONFIGURED, Lifecycle.CLOSED)  # never activated
    assert "start failed" in (tmp_path / "s" / "session.log").read_text()


def test_no_state_from_the_backend_refuses_to_start_and_closes_it(tmp_path: Path) -> None:
    from g1stack.deploy.daemon import DaemonError
    from g1stack.hw_drivers.base import Lifecycle
    from g1stack.hw_drivers.registry import simulated_pair

    pair = simulated_pair("sim", mode="realtime", hold="fixed")
    pair.device.faults.disconnected = True
    config = fault_config(tmp_path).replace(
        control=ControlConfig(enabled=False), loop=LoopConfig(first_state_timeout_s=0.3)
    )
    d = Daemon(config, session_dir=tmp_path / "s", backend=pair.backend, console_log=False)
    try:
        with pytest.raises(DaemonError, match="no fresh state from backend sim"):
            d.start()
        assert pair.backend.lifecycle is Lifecycle.CLOSED
    finally:
        pair.close()
