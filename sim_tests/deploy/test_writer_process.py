"""The daemon with ``loop.writer_process`` on the robot's path: the unitree_dds backend in the writer's own process,
talking DDS on loopback to the simulated G1 peer; the remote chord in LowState_ still reaches the policy process."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.config import ControlConfig, load_deploy_config
from g1stack.deploy.control_api import request
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import DAMPING_KINDS, load_log
from g1stack.hw_drivers.codecs.wireless_remote import WirelessRemote, encode_wireless_remote, key_mask

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.dds


@pytest.fixture
def short_dir() -> Iterator[Path]:
    folder = Path(tempfile.mkdtemp(prefix="g1s-wp-"))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def test_the_dds_daemon_with_the_writer_in_its_own_process(tmp_path: Path, short_dir: Path) -> None:
    config = load_deploy_config(REPO / "configs" / "deploy" / "unitree_dds_pair.yaml")
    config = config.replace(
        control=ControlConfig(socket=str(short_dir / "d.sock")),
        loop=dataclasses.replace(config.loop, writer_process=True),
    )
    daemon = Daemon(config, session_dir=tmp_path, console_log=False)
    daemon.start()
    try:
        device = daemon.pair.device
        deadline = time.monotonic() + 10.0
        while daemon.mode is not Mode.RUN:
            assert time.monotonic() < deadline, daemon.events
            time.sleep(0.05)
        time.sleep(2.0)
        status = request("status", socket_path=daemon.socket_path)
        assert status["state"] == "RUN" and status["writer"]["process"] and status["writer"]["alive"]
        assert status["backend"]["lifecycle"] == "active" and status["backend"]["health"]["fresh_reads"] > 100
        assert status["safety"]["events"] == 0, status["safety"]
        assert device.received.count > 500  # LowCmd_ at 500 Hz from the writer process reached the peer
        raw = encode_wireless_remote(WirelessRemote(keys=key_mask("L2", "B"), lx=0.0, rx=0.0, ry=0.0, l2=1.0, ly=0.0))
        device.set_wireless_remote(raw)
        deadline = time.monotonic() + 3.0
        while daemon.mode is not Mode.DAMP:
            assert time.monotonic() < deadline, "the remote chord did not reach the daemon"
            time.sleep(0.02)
    finally:
        daemon.shutdown()
    _, meta = load_log(tmp_path)
    assert meta["last_command"]["kind"] in {k.name for k in DAMPING_KINDS}
    assert np.all(np.asarray(meta["last_command"]["kp"]) == 0.0)
