"""The daemon end to end: the robot stands by itself in sim (short CI version of the 60 s acceptance run), SIGTERM ends
a daemon process with the damping command, and the same daemon drives the unitree_dds backend's simulated G1 over
loopback (remote chords included)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.config import ControlConfig, default_sim_config
from g1stack.deploy.control_api import ControlError, request
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.sim2sim import run_sim2sim
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import DAMPING_KINDS, CommandKind, load_log
from tests.deploy.daemon_harness import damp_by_remote

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_the_daemon_keeps_the_robot_standing_in_sim(tmp_path: Path) -> None:
    # No band, no stand: the MuJoCo G1 on the floor, the standing policy exported with the STAND gains.
    config = default_sim_config(hold="none").replace(control=ControlConfig(enabled=False))
    report = run_sim2sim(config, duration_s=5.0, report_dir=tmp_path, console_log=False)
    assert report["ok"], json.dumps(report, indent=1)[:3000]
    assert report["fell"] is False and report["safety_event_count"] == 0
    assert report["max_tilt_deg"] < 10.0 and report["min_pelvis_height_m"] > 0.65
    assert report["time_in_state_s"]["RUN"] > 3.5
    assert report["tracking"]["max_default_pose_error_rad"] < 0.2
    assert json.loads((tmp_path / "report.json").read_text())["ok"] is True
    for name in ("config.yaml", "session.log", "blackbox.npz", "standing_policy.onnx"):
        assert (tmp_path / name).is_file(), name
    if not report.get("plots_error"):
        assert len(report["plots"]) == 4


def _status(sock: Path) -> dict | None:
    try:
        return request("status", socket_path=sock, timeout=1.0)
    except ControlError:
        return None


@pytest.mark.slow
def test_sigterm_ends_a_daemon_process_with_the_damping_command(tmp_path: Path, short_dir: Path) -> None:
    sock = short_dir / "d.sock"
    cmd = [sys.executable, "-m", "g1stack.deploy.cli", "deploy", "--backend", "sim", "--hold", "fixed", "--headless",
           "--session-dir", str(tmp_path), "--socket", str(sock), "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60.0
        status = None
        while time.monotonic() < deadline and proc.poll() is None:
            status = _status(sock)
            if status and status.get("state") == "RUN":
                break
            time.sleep(0.1)
        assert status and status["state"] == "RUN", proc.stderr.read() if proc.poll() is not None else status
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    arrays, meta = load_log(tmp_path / "blackbox.npz")
    assert meta["stop_reason"] == "signal SIGTERM"
    last = meta["last_command"]
    assert last["kind"] == "SHUTDOWN" and np.all(np.asarray(last["kp"]) == 0.0) and np.all(np.asarray(last["kd"]) > 0)
    kinds = arrays["w_kind"]
    assert kinds[-1] == CommandKind.SHUTDOWN and set(kinds[-20:].tolist()) <= {int(k) for k in DAMPING_KINDS}
    assert arrays["mode"][-1] == Mode.DAMP
    assert "signal SIGTERM" in (tmp_path / "session.log").read_text()
    assert not sock.exists()  # the socket is removed on the way out


@pytest.mark.slow
@pytest.mark.dds
def test_the_same_daemon_drives_the_unitree_dds_simulated_g1(tmp_path: Path, dds_daemon: Callable[..., Daemon]) -> None:
    daemon = dds_daemon()
    try:
        device = daemon.pair.device
        status = request("status", socket_path=daemon.socket_path)
        assert status["state"] == "RUN" and status["backend"]["name"] == "unitree_dds"
        assert status["safety"]["events"] == 0, status["safety"]
        assert device.received.count > 500  # LowCmd_ at 500 Hz reached the peer
        limits = daemon.backend.limits
        lower = {"q": limits.lower, "kp": np.zeros(29), "kd": np.zeros(29)}
        upper = {"q": limits.upper, "kp": limits.kp_max, "kd": limits.kd_max}
        assert device.received.within(lower, upper) == []
        # L2+B on the robot's remote, carried in LowState_.wireless_remote: DAMP.
        damp_by_remote(daemon, device.set_wireless_remote)
        transition = [e for e in daemon.events if e["kind"] == "transition"][-1]
        assert transition["cause"] == "remote" and transition["op"] == "damp"
    finally:
        daemon.shutdown()
    _, meta = load_log(tmp_path)
    assert meta["last_command"]["kind"] in {k.name for k in DAMPING_KINDS}
    assert not os.path.exists(daemon.socket_path)
