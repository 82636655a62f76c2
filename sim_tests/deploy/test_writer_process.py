"""The daemon with ``loop.writer_process`` on the robot's path: the unitree_dds backend in the writer's own process,
talking DDS on loopback to the simulated G1 peer; the remote chord in LowState_ still reaches the policy process."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.control_api import request
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.telemetry import DAMPING_KINDS, load_log
from tests.deploy.daemon_harness import damp_by_remote

pytestmark = pytest.mark.dds


def test_the_dds_daemon_with_the_writer_in_its_own_process(tmp_path: Path, dds_daemon: Callable[..., Daemon]) -> None:
    daemon = dds_daemon(writer_process=True)
    try:
        device = daemon.pair.device
        status = request("status", socket_path=daemon.socket_path)
        assert status["state"] == "RUN" and status["writer"]["process"] and status["writer"]["alive"]
        assert status["backend"]["lifecycle"] == "active" and status["backend"]["health"]["fresh_reads"] > 100
        assert status["safety"]["events"] == 0, status["safety"]
        assert device.received.count > 500  # LowCmd_ at 500 Hz from the writer process reached the peer
        damp_by_remote(daemon, device.set_wireless_remote)
    finally:
        daemon.shutdown()
    _, meta = load_log(tmp_path)
    assert meta["last_command"]["kind"] in {k.name for k in DAMPING_KINDS}
    assert np.all(np.asarray(meta["last_command"]["kp"]) == 0.0)
