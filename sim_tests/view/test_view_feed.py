"""The daemon's side of the live view: the control API's ``view`` and ``view-info`` ops (deploy.view_feed)."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.config import ControlConfig, default_sim_config
from g1stack.deploy.control_api import ControlClient
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.view_feed import MAX_ROWS, decode_rows
from g1stack.sim.view.daemon_feed import DaemonFeed

pytestmark = pytest.mark.slow


@pytest.fixture
def daemon() -> Iterator[Daemon]:
    with tempfile.TemporaryDirectory(prefix="g1vf-") as folder:
        config = default_sim_config(hold="fixed").replace(control=ControlConfig(socket=str(Path(folder) / "d.sock")))
        d = Daemon(config, session_dir=Path(folder) / "session", console_log=False)
        d.start()
        try:
            deadline = time.monotonic() + 20.0
            while d.mode is not Mode.RUN:
                assert time.monotonic() < deadline, d.events
                time.sleep(0.05)
            yield d
        finally:
            d.shutdown()


def test_view_replies_carry_exactly_the_blackbox_rows_since_the_last_call(daemon: Daemon) -> None:
    bb, n = daemon.blackbox, len(daemon.backend.joint_names)
    with ControlClient(daemon.socket_path) as client:
        first = client.call("view")  # no 'since': the newest row only
        assert first["ok"] and first["count"] == 1 and first["state"] == "RUN"
        time.sleep(0.3)
        reply = client.call("view", since=first["next"])
        rows = decode_rows(reply["rows"], reply["count"], n)
        # The same rows, bit for bit, as the blackbox holds them (t on the daemon's clock since its start).
        expected, next_row = bb.rows_since(first["next"], ("t", "q", "cmd_q", "imu_quat", "mode", "ref_frame"))
        k = reply["count"]
        assert 10 <= k <= next_row - first["next"]  # ~15 ticks at 50 Hz in 0.3 s
        np.testing.assert_array_equal(rows["q"], expected["q"][:k])
        np.testing.assert_array_equal(rows["cmd_q"], expected["cmd_q"][:k])
        np.testing.assert_array_equal(rows["imu_quat"], expected["imu_quat"][:k])
        np.testing.assert_array_equal(rows["t"], expected["t"][:k] - daemon.started_at)
        assert set(rows["mode"].tolist()) == {int(Mode.RUN)} and set(rows["ref_frame"].tolist()) == {-1}
        assert reply["next"] == first["next"] + k
        # The sim backend knows the pelvis: welded 0.3 m above its standing height.
        assert reply["base"]["pos"][2] > 1.0 and len(reply["base"]["quat"]) == 4
        # A view that fell behind gets the newest MAX_ROWS rows, not the backlog.
        time.sleep(MAX_ROWS * daemon.period_s + 0.5)
        committed_before = bb.count
        behind = client.call("view", since=reply["next"])
        committed_after = bb.count  # the tick may commit a row while the reply is on its way
        assert behind["count"] == MAX_ROWS and committed_before <= behind["next"] <= committed_after
        info = client.call("view-info")
        assert info["joint_names"] == list(daemon.backend.joint_names) and info["period_s"] == daemon.period_s
        assert info["reference"] is None  # the builtin standing policy tracks no clip
        refused = client.call("view", since="newest")
        assert not refused["ok"] and "row number" in refused["error"]
        events = client.call("view")["events"]
        assert [e["target"] for e in events if e["kind"] == "transition"][-1] == "RUN"
        assert all(e["time"] >= 0.0 for e in events)  # seconds since the daemon started


def test_the_feed_fills_a_recording_with_the_daemons_rows(daemon: Daemon) -> None:
    feed = DaemonFeed(daemon.socket_path, rate_hz=30.0).start()
    try:
        assert feed.ready.wait(10.0)
        time.sleep(1.0)
        rec = feed.recording
        t = rec.ordered("t")
        assert 40 <= len(rec) <= 60  # ~50 ticks a second, none twice
        assert np.all(np.diff(t) > 0)
        # The newest row is the daemon's tick of that time: same joints, bit for bit.
        with rec.lock:
            newest_t, newest_q = rec.t[rec.slot(-1)], rec.q[rec.slot(-1)].copy()
        bb = daemon.blackbox.snapshot()
        row = int(np.flatnonzero(bb["t"] - daemon.started_at == newest_t)[0])
        np.testing.assert_array_equal(newest_q, bb["q"][row])
        assert feed.state == "RUN" and feed.status.startswith("live:")
        assert {rec.mode[rec.slot(k)] for k in range(len(rec))} == {"RUN"}  # each row's mode, by name
        assert any("PASSIVE → STAND" in e.text or "STAND → RUN" in e.text for e in rec.events)
    finally:
        feed.stop()
