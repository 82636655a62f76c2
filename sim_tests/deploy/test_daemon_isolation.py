"""The whole daemon on a fake backend (no simulator): a writer wedged in backend.read is reported and, if it does
not recover, the daemon damps and exits with an error; eight idle control clients never lock out estop."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.control_api import MAX_CLIENTS, request
from g1stack.deploy.daemon import DaemonError
from g1stack.deploy.safety import TRIGGERS, Trigger
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import CommandKind
from g1stack.hw_drivers.types import RobotState
from tests.deploy.daemon_harness import make_daemon, wait_for
from tests.deploy.test_loop import FakeBackend

pytestmark = pytest.mark.slow  # the whole daemon in real time: seconds a test


class WedgingBackend(FakeBackend):
    """FakeBackend whose read blocks for ``wedge_s`` once ``wedge`` is set (a driver stuck in a syscall)."""

    def __init__(self) -> None:
        super().__init__()
        self.wedge = threading.Event()
        self.wedge_s = 0.0
        self.writes_during_wedge = 0
        self._in_read = False

    def _read(self, state: RobotState) -> bool:
        if self.wedge.is_set():
            self.wedge.clear()
            self._in_read = True
            time.sleep(self.wedge_s)
            self._in_read = False
        return super()._read(state)

    def _write(self, cmd) -> None:
        if self._in_read:
            self.writes_during_wedge += 1
        super()._write(cmd)


@pytest.fixture
def folder() -> Iterator[Path]:
    path = Path(tempfile.mkdtemp(prefix="g1s-iso-"))  # short: the socket path must stay < 108 bytes
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_a_short_wedge_is_reported_and_status_says_so(folder: Path) -> None:
    backend = WedgingBackend()
    daemon = make_daemon(folder, backend).start()
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")
        assert daemon.status()["writer"]["alive"] and not daemon.status()["writer"]["wedged"]
        backend.wedge_s = 0.4
        backend.wedge.set()
        wait_for(lambda: daemon.status()["writer"]["wedged"], 1.0, "status to say the writer is wedged")
        status = daemon.status()["writer"]
        assert not status["alive"] and status["heartbeat_age_ms"] >= 40.0
        wait_for(lambda: daemon.mode is Mode.DAMP, 1.0, "DAMP")
        triggers = [e.trigger for e in daemon.tick.safety_events]
        assert "writer" in triggers, triggers
        wait_for(lambda: not daemon.status()["writer"]["wedged"], 2.0, "the writer to recover")
        assert not daemon.stopping and daemon.exit_error is None  # recovered within writer_wedged_exit_s
        bb = daemon.blackbox.snapshot()
        assert np.any(bb["verdict"] == 1 + TRIGGERS.index(Trigger.WRITER))  # the reason, in the blackbox
    finally:
        daemon.shutdown(reason="test end")


def test_a_writer_that_stays_wedged_ends_in_damping_and_an_error_exit(folder: Path) -> None:
    backend = WedgingBackend()
    daemon = make_daemon(folder, backend, writer_wedged_exit_s=0.3)
    daemon.start()
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")
        backend.wedge_s = 3.0
        backend.wedge.set()
        t0 = time.monotonic()
        reason = daemon.wait_until_stopped(5.0)
        assert time.monotonic() - t0 < 2.0
        assert "command writer wedged" in reason
        assert isinstance(daemon.exit_error, DaemonError)
    finally:
        daemon.shutdown(reason="test end")
    # The damping command went out from the daemon's own thread while the writer was still stuck in read.
    assert backend.writes_during_wedge >= 1
    last = backend.sent[-1]
    assert np.all(last.kp == 0.0) and np.all(last.kd > 0.0)


def test_eight_idle_clients_then_estop_within_a_second(folder: Path) -> None:
    daemon = make_daemon(folder, FakeBackend()).start()
    idle = []
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")
        for _ in range(MAX_CLIENTS):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(str(daemon.socket_path))
            idle.append(s)
        time.sleep(0.2)
        t0 = time.monotonic()
        reply = request("estop", socket_path=daemon.socket_path, timeout=1.0)
        assert reply["ok"] and reply["state"] == "ESTOP"
        assert time.monotonic() - t0 < 1.0
        assert daemon.mode is Mode.ESTOP
    finally:
        for s in idle:
            s.close()
        daemon.shutdown(reason="test end")


# -- the writer in its own process (loop.writer_process) ---------------------------------------------------------


def gil_burst(seconds: float) -> Callable[[], float]:
    """A call that holds this process's interpreter lock for about ``seconds`` in one C call (sorted() of a
    shuffled list of ints never releases it), prepared ahead; calling it returns the time it held."""
    import random

    n = 200_000
    data = list(range(n))
    random.Random(0).shuffle(data)
    t0 = time.perf_counter()
    sorted(data)
    per = time.perf_counter() - t0
    size = max(n, int(n * seconds / max(per, 1e-6)))
    data = list(range(size))
    random.Random(1).shuffle(data)

    def burst() -> float:
        t0 = time.perf_counter()
        sorted(data)
        return time.perf_counter() - t0

    return burst


def test_the_writer_process_keeps_sending_while_the_policy_process_holds_its_gil(folder: Path) -> None:
    daemon = make_daemon(folder, FakeBackend(), writer_process=True).start()
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")
        status = daemon.status()
        assert status["writer"]["process"] and status["writer"]["alive"]
        assert status["backend"]["lifecycle"] == "active"  # the child's backend
        assert "own process" in status["writer"]["realtime"]
        burst = gil_burst(0.3)
        before_cycles, before_ring = daemon.writer_loop.ticks, daemon.writer_log.count
        held = burst()  # nothing else in this process runs meanwhile: the thread version sends nothing
        cycles = daemon.writer_loop.ticks - before_cycles
        assert held > 0.1  # (calibrated for 0.3 s; what counts is the gap against it)
        # 500 Hz: ~held·500 cycles expected; a third of it is plenty on a loaded machine (the thread writer: ~0).
        assert cycles > held * 500 / 3, (cycles, held)
        rows = daemon.writer_log.rows_since(before_ring - 1)[0]  # from the last send before the burst
        gap = float(np.max(np.diff(rows["w_t"] + rows["w_late"])))
        assert gap < 0.25 * held, (gap, held)  # (the benchmark measures it: `g1stack bench deploy --isolation`)
        # The policy stalled for 300 ms (> K = 3 periods): the writer's watchdog damped on its own, as it should.
        wait_for(lambda: daemon.mode is Mode.DAMP, 2.0, "DAMP after the watchdog")
        assert daemon.writer.watchdog_trips >= 1
        daemon._watch_writer()  # (the daemon's wait loop does this every 0.1 s: the child's trips become events)
        assert any(e["kind"] == "watchdog" for e in daemon.events)
        assert daemon.request("stand")["ok"]
    finally:
        daemon.shutdown(reason="test end")
    assert daemon.writer.last_kind is CommandKind.SHUTDOWN
    assert not daemon.writer_loop.is_alive()


def test_thread_writer_sends_nothing_while_the_gil_is_held(folder: Path) -> None:
    """The control for the test above: the same burst with the writer as a thread of this process."""
    daemon = make_daemon(folder, FakeBackend()).start()
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")
        burst = gil_burst(0.3)
        before = daemon.writer_log.count
        held = burst()
        time.sleep(0.05)
        rows = daemon.writer_log.rows_since(before - 1)[0]  # from the last send before the burst
        gap = float(np.max(np.diff(rows["w_t"] + rows["w_late"])))
        assert held > 0.1 and gap > 0.5 * held, (gap, held)  # the sends stopped while the lock was held
    finally:
        daemon.shutdown(reason="test end")


ORPHAN_SCRIPT = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {root!r})
    from pathlib import Path
    from tests.deploy.daemon_harness import make_daemon
    from tests.deploy.test_loop import FakeBackend
    daemon = make_daemon(Path({folder!r}), FakeBackend(), writer_process=True).start()
    print(daemon._writer_process._process.pid, flush=True)
    while True:
        time.sleep(1)
    """
)


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def test_a_writer_process_whose_policy_process_was_killed_damps_then_exits(folder: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-c", ORPHAN_SCRIPT.format(root=str(root), folder=str(folder))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=root)  # fmt: skip
    try:
        line = proc.stdout.readline().strip()
        assert line.isdigit(), proc.stderr.read().decode()
        child = int(line)
        time.sleep(0.5)
        assert _running(child)
        proc.kill()
        proc.wait(10)
        time.sleep(1.0)
        assert _running(child)  # still damping (ORPHAN_DAMPING_S = 2 s) ...
        wait_for(lambda: not _running(child), 6.0, "the orphaned writer to close the backend and exit")
    finally:
        if proc.poll() is None:
            proc.kill()


def test_status_copies_the_last_ten_seconds_of_its_columns_not_the_whole_blackbox(
    folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two clients polling status used to copy the whole 60 s blackbox each time (the writer's p99 went to 5.8 ms)."""
    daemon = make_daemon(folder, FakeBackend()).start()
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")

        def whole(*_a, **_k):
            raise AssertionError("status must not snapshot the whole ring")

        monkeypatch.setattr(daemon.blackbox, "snapshot", whole)
        monkeypatch.setattr(daemon.writer_log, "snapshot", whole)
        copied: list[int] = []
        tail = daemon.blackbox.tail

        def counting_tail(rows, names):
            out = tail(rows, names)
            copied.append(sum(a.nbytes for a in out.values()))
            return out

        monkeypatch.setattr(daemon.blackbox, "tail", counting_tail)
        status = daemon.status()
        assert status["latency_us"]["tick"]["median_us"] > 0.0
        full = sum(a.nbytes for a in daemon.blackbox._arrays.values())
        assert copied and copied[0] < full / 20  # a few scalar columns of ≤ 10 s, against 60 s of every column
    finally:
        daemon.shutdown(reason="test end")
