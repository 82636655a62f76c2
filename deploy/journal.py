"""The blackbox journal: the rows the daemon records, appended to disk every second as fsynced segments, so that a
daemon killed by SIGKILL, the OOM killer or a power loss still leaves its last seconds.

``<session>/journal/seg-<k:06d>.npz``: the blackbox and writer-log rows committed since the previous segment
(the keys of ``telemetry.Blackbox`` / ``telemetry.WriterLog``) and ``meta_json`` (joint names, limits, events so
far: what a dump's meta holds, without the arrays). Each segment is written by ``telemetry.write_npz`` (temp file,
fsync, rename, fsync of the folder): a kill at any moment leaves whole segments only. Segments older than the
blackbox's span (``telemetry.blackbox_s``) are deleted as new ones arrive.

On a write error (ENOSPC, EFBIG, EIO) the temp file is removed, the error is counted and kept in ``errors`` (and
reported once per errno in the session log and ``status``), and the journal tries again at the next interval. It
runs on its own thread: the loops never wait on it, and the robot keeps its damping whatever the disk does.

``read_journal(folder)`` concatenates the segments in order (``telemetry.load_log`` falls back to it for a session
without its final ``blackbox.npz``, so ``g1stack log`` reads a killed session like any other).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import shutil
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.deploy.telemetry import Blackbox, WriterLog, write_npz

log = logging.getLogger(__name__)

JOURNAL_DIR = "journal"
"""Folder of the segments inside a session folder."""
SEGMENT_PREFIX = "seg-"


class BlackboxJournal:
    """Appends ``blackbox`` and ``writer_log`` rows to ``folder`` every ``interval_s`` on its own thread.

    ``meta()`` → the segment's metadata (called on the journal's thread). ``keep`` segments are kept (older ones are
    deleted). ``flush()`` writes one segment now (the thread's step; tests and the final flush call it directly).
    """

    def __init__(
        self,
        folder: Path,
        blackbox: Blackbox,
        writer_log: WriterLog,
        meta: Callable[[], dict[str, Any]],
        *,
        interval_s: float = 1.0,
        keep: int = 61,
    ) -> None:
        self.folder = Path(folder)
        self.blackbox = blackbox
        self.writer_log = writer_log
        self._meta = meta
        self.interval_s = float(interval_s)
        self.keep = max(1, int(keep))
        self.segments = 0
        """Segments written."""
        self.failed = 0
        """Segment writes that failed (the rows of a failed segment are retried with the next one)."""
        self.errors: list[str] = []
        """One line per distinct failure (errno): what happened, when first."""
        self._seen_errno: set[int] = set()
        self._bb_next = 0
        self._wl_next = 0
        self._written: list[Path] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()  # flush from the thread and from stop()
        self._thread = threading.Thread(target=self._run, name="deploy-journal", daemon=True)

    def start(self) -> BlackboxJournal:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and write the rows since the last segment."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.flush()

    def flush(self) -> Path | None:
        """One segment with the rows since the previous one (None when there were none, or the write failed)."""
        with self._lock:
            bb, bb_next = self.blackbox.rows_since(self._bb_next)
            wl, wl_next = self.writer_log.rows_since(self._wl_next)
            if not bb["t"].size and not wl["w_t"].size:
                return None
            path = self.folder / f"{SEGMENT_PREFIX}{self.segments + self.failed:06d}.npz"
            try:
                meta = {**self._meta(), "segment_rows": int(bb["t"].size), "writer_rows": int(wl["w_t"].size)}
                write_npz(path, {**bb, **wl}, meta)
            except OSError as exc:
                self.failed += 1
                code = exc.errno if exc.errno is not None else -1
                if code not in self._seen_errno:
                    self._seen_errno.add(code)
                    name = errno.errorcode.get(code, str(code))
                    line = f"journal segment {path.name} not written: {name} ({exc.strerror or exc})"
                    self.errors.append(line)
                    log.error("%s; the daemon carries on, the rows are retried with the next segment", line)
                return None
            self._bb_next, self._wl_next = bb_next, wl_next
            self.segments += 1
            self._written.append(path)
            while len(self._written) > self.keep:
                old = self._written.pop(0)
                with contextlib.suppress(OSError):
                    old.unlink()
            return path


def check_free_space(folder: Path, min_free_mb: float) -> float:
    """Free space on ``folder``'s filesystem, MiB; OSError-free. Raises ``InsufficientSpace`` below ``min_free_mb``."""
    folder.mkdir(parents=True, exist_ok=True)
    free_mb = shutil.disk_usage(folder).free / 2**20
    if free_mb < min_free_mb:
        raise InsufficientSpace(folder, free_mb, min_free_mb)
    return free_mb


class InsufficientSpace(OSError):
    """The session folder's filesystem has less free space than ``telemetry.min_free_mb``."""

    def __init__(self, folder: Path, free_mb: float, min_free_mb: float) -> None:
        super().__init__(
            errno.ENOSPC,
            f"{folder} has {free_mb:.1f} MiB free, less than telemetry.min_free_mb = {min_free_mb:g} MiB: the "
            "blackbox journal and the dumps need room (free some space or point telemetry.session_root elsewhere)",
        )


def segment_paths(folder: Path) -> list[Path]:
    """The journal's segments in write order."""
    return sorted(Path(folder).glob(f"{SEGMENT_PREFIX}*.npz"))


def read_journal(folder: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, meta) of a journal folder: the segments' rows concatenated in order, the newest segment's meta.

    A segment that cannot be read (it cannot be half-written; a disk error, say) is skipped and named in
    ``meta["journal_skipped"]``. FileNotFoundError when the folder holds no segment.
    """
    folder = Path(folder)
    paths = segment_paths(folder)
    if not paths:
        raise FileNotFoundError(f"{folder} holds no journal segment ({SEGMENT_PREFIX}*.npz)")
    parts: dict[str, list[np.ndarray]] = {}
    meta: dict[str, Any] = {}
    skipped = []
    for path in paths:
        try:
            with np.load(path, allow_pickle=False) as data:
                for key in data.files:
                    if key == "meta_json":
                        meta = json.loads(str(data[key]))
                    else:
                        parts.setdefault(key, []).append(data[key])
        except Exception as exc:  # zipfile.BadZipFile, OSError, ValueError
            skipped.append(f"{path.name}: {type(exc).__name__}: {exc}")
    arrays = {}
    for key, chunks in parts.items():
        widths = {c.shape[1:] for c in chunks}
        if len(widths) == 1:
            arrays[key] = np.concatenate(chunks)
        else:  # obs/action columns change width when another policy is loaded: keep the newest width
            arrays[key] = np.concatenate([c for c in chunks if c.shape[1:] == chunks[-1].shape[1:]])
    meta["source"] = str(folder)
    meta["journal_segments"] = len(paths)
    if skipped:
        meta["journal_skipped"] = skipped
    meta.setdefault("stop_reason", "")
    return arrays, meta
