"""The durable blackbox (deploy/journal.py): a SIGKILLed daemon's last second is readable by `g1stack log`; a file
size limit (EFBIG, as a full disk gives ENOSPC) leaves no temp file, is recorded, and the daemon keeps damping;
too little free space refuses to start."""

from __future__ import annotations

import errno
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy import journal as journal_module
from g1stack.deploy.config import TelemetryConfig
from g1stack.deploy.daemon import DaemonError
from g1stack.deploy.journal import BlackboxJournal, read_journal
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import Blackbox, WriterLog, load_log
from tests.deploy.daemon_harness import make_daemon, wait_for
from tests.deploy.test_loop import FakeBackend

pytestmark = pytest.mark.slow  # the whole daemon in real time: seconds a test

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def folder() -> Iterator[Path]:
    path = Path(tempfile.mkdtemp(prefix="g1s-j-"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


def fill(bb: Blackbox, wl: WriterLog, rows: int, t0: float) -> None:
    for k in range(rows):
        i = bb.next_row()
        bb.t[i], bb.tick[i] = t0 + 0.02 * k, k
        bb.commit()
        for j in range(10):
            w = wl.next_row()
            wl.w_t[w] = t0 + 0.02 * k + 0.002 * j
            wl.commit()


def test_segments_hold_every_row_once_in_order_and_old_ones_are_deleted(folder: Path) -> None:
    bb, wl = Blackbox(64, 3, 2, 3), WriterLog(640)
    j = BlackboxJournal(folder, bb, wl, lambda: {"name": "t"}, keep=3)
    folder.mkdir(exist_ok=True)
    for s in range(5):
        fill(bb, wl, 10, 100.0 + s)
        assert j.flush() is not None
    assert j.flush() is None  # nothing new
    assert len(list(folder.glob("seg-*.npz"))) == 3  # keep
    arrays, meta = read_journal(folder)
    assert arrays["t"].size == 30 and np.all(np.diff(arrays["t"]) > 0)
    assert arrays["w_t"].size == 300 and meta["name"] == "t" and meta["journal_segments"] == 3


SCRIPT = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {root!r})
    from pathlib import Path
    from tests.deploy.daemon_harness import make_daemon
    from tests.deploy.test_loop import FakeBackend
    daemon = make_daemon(Path({folder!r}), FakeBackend()).start()
    print("started", flush=True)
    while True:
        time.sleep(1)
    """
)


def test_a_sigkilled_daemon_leaves_its_last_second_readable_by_g1stack_log(folder: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT.format(root=str(ROOT), folder=str(folder))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
    )  # fmt: skip
    try:
        assert proc.stdout.readline().strip() == b"started", proc.stderr.read().decode()
        time.sleep(3.0)
        killed_at = time.monotonic()  # CLOCK_MONOTONIC: the same clock in both processes
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    session = folder / "session"
    assert not (session / "blackbox.npz").exists()  # nothing ran at exit
    assert not list(session.rglob("*.tmp"))
    arrays, meta = load_log(session)
    assert meta["journal_segments"] >= 2
    # The last second before the kill is on disk (a segment every second; 1.5 s of margin for a loaded machine).
    assert arrays["t"][-1] > killed_at - 1.5, (arrays["t"][-1], killed_at)
    assert np.all(np.diff(arrays["t"]) > 0) and arrays["w_t"].size > 10 * 50
    assert Mode(int(arrays["mode"][-1])) is Mode.RUN
    out = subprocess.run(
        [sys.executable, "-m", "g1stack", "log", "show", str(session), "--json"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["rows"] == arrays["t"].size and summary["last_mode"] == "RUN"
    assert summary["t_last"] > killed_at - 1.5


FSIZE_SCRIPT = textwrap.dedent(
    """
    import json, resource, signal, sys
    sys.path.insert(0, {root!r})
    from pathlib import Path
    from g1stack.deploy.journal import BlackboxJournal
    from g1stack.deploy.telemetry import Blackbox, WriterLog
    from sim_tests.deploy.test_journal import fill
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead of killing us
    folder = Path({folder!r})
    bb, wl = Blackbox(4096, 29, 93, 29), WriterLog(40960)
    j = BlackboxJournal(folder, bb, wl, lambda: {{}})
    fill(bb, wl, 5, 0.0)
    small = j.flush()
    resource.setrlimit(resource.RLIMIT_FSIZE, (60000, 60000))  # bytes per file
    fill(bb, wl, 200, 10.0)
    big = j.flush()
    again = j.flush()  # the rows are retried with the next segment: fails the same way, no second error line
    print(json.dumps({{"small": str(small), "big": big, "again": again, "failed": j.failed, "errors": j.errors}}))
    """
)


def test_a_file_size_limit_leaves_no_temp_file_and_is_recorded(folder: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", FSIZE_SCRIPT.format(root=str(ROOT), folder=str(folder))],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["big"] is None and result["again"] is None and result["failed"] == 2
    assert len(result["errors"]) == 1 and "EFBIG" in result["errors"][0]
    assert sorted(p.name for p in folder.iterdir()) == [Path(result["small"]).name]  # no temp file left


def test_a_full_disk_is_recorded_and_the_daemon_keeps_damping(folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def full(path, arrays, meta, **kw):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(journal_module, "write_npz", full)
    daemon = make_daemon(folder, FakeBackend())
    daemon.config = daemon.config.replace(telemetry=TelemetryConfig(session_root=str(folder), journal_interval_s=0.2))
    daemon.start()
    try:
        wait_for(lambda: daemon.mode is Mode.RUN, 5.0, "RUN")
        wait_for(lambda: daemon.journal.failed >= 2, 3.0, "failed journal writes")
        assert daemon.request("damp")["ok"]
        cycles = daemon.writer_loop.ticks
        time.sleep(0.3)
        assert daemon.writer_loop.ticks > cycles + 50  # the writer keeps sending (damping) at 500 Hz
        assert daemon.writer.last_kind.name == "DAMP"
        status = daemon.status()["telemetry"]
        assert status["journal_failed"] >= 2 and "ENOSPC" in status["errors"][0]
        assert not list((folder / "session").rglob("*.tmp"))
    finally:
        daemon.shutdown(reason="test end")


def test_too_little_free_space_refuses_to_start(folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    usage = shutil.disk_usage(folder)
    monkeypatch.setattr(journal_module.shutil, "disk_usage", lambda p: usage._replace(free=10 * 2**20))
    backend = FakeBackend()
    daemon = make_daemon(folder, backend)
    with pytest.raises(DaemonError, match=r"10.0 MiB free, less than telemetry.min_free_mb = 64 MiB"):
        daemon.start()
    assert not backend.sent  # refused before the backend was configured: nothing was ever sent
