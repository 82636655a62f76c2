"""Telemetry: ring order and whole rows under concurrent writes, dumps and reading them back, the queued session log,
and the PNG plots."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.log_plots import PLOTS, plot_log
from g1stack.deploy.telemetry import (
    Blackbox,
    SessionLog,
    TelemetryWorker,
    WriterLog,
    find_blackbox,
    load_log,
    stats_us,
    write_npz,
)

N = 3


def fill(bb: Blackbox, k: int) -> None:
    i = bb.next_row()
    bb.t[i] = float(k)
    bb.tick[i] = k
    bb.q[i] = k
    bb.commit()


def test_snapshot_is_oldest_first_after_wrapping() -> None:
    bb = Blackbox(8, N, 2, 1)
    for k in range(5):
        fill(bb, k)
    assert bb.snapshot()["tick"].tolist() == [0, 1, 2, 3, 4]
    for k in range(5, 20):
        fill(bb, k)
    snap = bb.snapshot()
    # Wrapped: the oldest slot is the one the tick may be writing, so a snapshot holds capacity − 1 rows.
    assert snap["tick"].tolist() == list(range(13, 20))
    assert snap["q"].shape == (7, N) and np.all(snap["q"][:, 0] == snap["tick"])


def test_snapshots_hold_only_whole_rows_while_the_tick_writes() -> None:
    bb = Blackbox(64, N, 4, 2)
    stop = threading.Event()

    def writer() -> None:
        k = 0
        while not stop.is_set():
            i = bb.next_row()
            bb.tick[i] = k
            bb.q[i] = k  # written after tick: a torn row would disagree
            bb.t[i] = k
            bb.commit()
            k += 1

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        for _ in range(200):
            snap = bb.snapshot()
            ticks = snap["tick"]
            assert np.all(np.diff(ticks) == 1)
            assert np.all(snap["q"][:, 0] == ticks) and np.all(snap["t"] == ticks)
    finally:
        stop.set()
        thread.join()


def test_policy_columns_swap() -> None:
    bb = Blackbox(4, N, 2, 1)
    obs, action = bb.policy_columns(7, 5)
    bb.install(obs, action)
    assert bb.snapshot()["obs"].shape == (0, 7) and bb.obs is obs


def test_dump_and_load_round_trip(tmp_path: Path) -> None:
    bb, wl = Blackbox(8, N, 2, 1), WriterLog(8)
    for k in range(3):
        fill(bb, k)
    arrays = {**bb.snapshot(), **wl.snapshot()}
    write_npz(tmp_path / "blackbox.npz", arrays, {"joint_names": ["a", "b", "c"], "x": np.float32(1.5)})
    loaded, meta = load_log(tmp_path)
    assert loaded["tick"].tolist() == [0, 1, 2] and meta["joint_names"] == ["a", "b", "c"] and meta["x"] == 1.5
    assert not list(tmp_path.glob("*.tmp*"))


def test_find_blackbox_prefers_the_final_dump(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no blackbox"):
        find_blackbox(tmp_path)
    write_npz(tmp_path / "blackbox-1-safety.npz", {"t": np.zeros(1)}, {})
    assert find_blackbox(tmp_path).name == "blackbox-1-safety.npz"
    write_npz(tmp_path / "blackbox.npz", {"t": np.zeros(1)}, {})
    assert find_blackbox(tmp_path).name == "blackbox.npz"
    with pytest.raises(FileNotFoundError):
        find_blackbox(tmp_path / "missing")


def test_worker_writes_fault_dumps_off_the_caller(tmp_path: Path) -> None:
    calls: list[str] = []

    def collect():
        calls.append(threading.current_thread().name)
        return {"t": np.arange(3.0)}, {"joint_names": []}

    worker = TelemetryWorker(tmp_path, collect, max_fault_dumps=1).start()
    worker.request_dump("safety fall: tilted 60°")
    worker.request_dump("again")
    deadline = threading.Event()
    for _ in range(50):
        if worker.fault_dumps:
            break
        deadline.wait(0.05)
    worker.stop()
    assert [p.name for p in worker.fault_dumps] == ["blackbox-1-safety-fall-tilted-60.npz"]
    assert calls == ["deploy-telemetry"]


def test_session_log_goes_through_the_queue(tmp_path: Path) -> None:
    log = SessionLog(tmp_path / "session.log", console=False).start()
    logging.getLogger("g1stack.deploy.test").info("hello %s", "robot")
    log.stop()
    assert "hello robot" in (tmp_path / "session.log").read_text()


def test_stats_ignore_nan() -> None:
    s = stats_us(np.array([1e-6, 2e-6, np.nan, 3e-6]))
    assert s["median_us"] == pytest.approx(2.0)
    assert np.isnan(stats_us(np.array([np.nan]))["median_us"])


def _synthetic_session(folder: Path) -> Path:
    n, rows = 3, 60
    bb, wl = Blackbox(rows, n, 4, n), WriterLog(200)
    for k in range(rows):
        i = bb.next_row()
        bb.t[i], bb.tick[i], bb.mode[i] = 0.02 * k, k, 2 if k < 20 else 3
        bb.q[i] = np.sin(0.1 * k) * 0.1
        bb.cmd_q[i], bb.cmd_kp[i], bb.cmd_kd[i], bb.cmd_dq[i], bb.cmd_tau[i] = 0.0, 50.0, 2.0, 0.0, 0.0
        bb.dq[i] = 0.0
        bb.imu_quat[i] = [1.0, 0.0, 0.0, 0.0]
        bb.t_tick[i], bb.lateness[i] = 1e-4, 5e-5
        bb.verdict[i] = 6 if k > 50 else 0
        bb.commit()
    for k in range(200):
        i = wl.next_row()
        wl.w_t[i], wl.w_late[i] = 0.002 * k, 1e-5 * (k % 7)
        wl.commit()
    meta = {
        "joint_names": ["a_joint", "b_joint", "c_joint"],
        "control_dt": 0.02,
        "start_time": 0.0,
        "limits": {
            "lower": [-1.0] * n,
            "upper": [1.0] * n,
            "soft_lower": [-0.9] * n,
            "soft_upper": [0.9] * n,
            "effort": [10.0] * n,
        },
        "mode_names": {"0": "PASSIVE", "1": "DAMP", "2": "STAND", "3": "RUN", "4": "ESTOP"},
        "trigger_names": ["nonfinite", "stale", "bus", "motor_error", "temperature", "joint_limit", "fall"],
        "events": [{"kind": "safety", "time": 1.02, "reason": "base tilted 60°"}],
        "safety_events": [{}],
    }
    return write_npz(folder / "blackbox.npz", {**bb.snapshot(), **wl.snapshot()}, meta)


def test_plot_log_writes_the_four_pngs(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    image = pytest.importorskip("PIL.Image")
    _synthetic_session(tmp_path)
    paths = plot_log(tmp_path, tmp_path / "plots", joints=["a_joint", "c_joint"])
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]
    for p in paths:
        with image.open(p) as img:
            img.verify()
            assert img.format == "PNG"


def test_scalars_are_one_row_with_a_view_per_field() -> None:
    from g1stack.deploy.telemetry import SCALAR_FIELDS

    bb = Blackbox(4, N, 2, 1)
    # One tuple per tick, in SCALAR_FIELDS order, lands in the named columns with their own dtypes.
    values = (1.5, 7, 3, 42, 0.25, 2, 1, 0.001, 1e-5, 2e-5, 3e-6, 4e-5, True, 11)
    bb.scalars[2] = values
    assert SCALAR_FIELDS[:4] == ("t", "tick", "mode", "seq") and len(SCALAR_FIELDS) == len(values)
    for name, value in zip(SCALAR_FIELDS, values, strict=True):
        assert getattr(bb, name)[2] == pytest.approx(value, rel=1e-7), name
    assert bb.tick.dtype == np.int64 and bb.mode.dtype == np.int8 and bb.state_age.dtype == np.float32
    assert np.isnan(bb.t[0]) and bb.tick[0] == -1 and bb.ref_frame[0] == -1  # initial values
    bb.count = 3
    snap = bb.snapshot()
    assert snap["seq"].tolist() == [0, 0, 42] and snap["overrun"].dtype == np.bool_
