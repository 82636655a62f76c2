"""Telemetry: the blackbox ring, the command-writer timing ring, the session log and dumps (plots: ``log_plots``).

Nothing here does I/O on the policy tick. The tick writes one row of preallocated numpy arrays per policy period
(``Blackbox``) and the writer one row per cycle (``WriterLog``); a background thread (``TelemetryWorker``) turns
them into files when asked: on every fault (``blackbox-<n>-<reason>.npz``) and on stop (``blackbox.npz``). The
session log (``session.log``, text) is written by the logging module's QueueListener thread: the daemon's threads
only put records on a queue (``logging.handlers.QueueHandler``), and the tick logs only when something happens
(a transition, a safety trigger), never per tick.

Blackbox rows (``N`` = ticks kept; ``n`` joints in backend order; ``D`` observation size; ``A`` actions):

==================  ==========  ===========================================================================
key                 shape       meaning
==================  ==========  ===========================================================================
``t``               (N,)        time.monotonic() at the start of the tick, s
``tick``            (N,)        policy tick index since start
``mode``            (N,)        state_machine.Mode value after the tick
``seq``             (N,)        RobotState.seq the tick used
``state_age``       (N,)        age of that state at the tick, s
``q`` ``dq``        (N, n)      measured joint positions rad, velocities rad/s
``imu_quat``        (N, 4)      pelvis orientation (w, x, y, z)
``imu_gyro``        (N, 3)      pelvis angular velocity, rad/s
``obs``             (N, D)      observation fed to the policy (RUN ticks; NaN otherwise)
``action``          (N, A)      raw policy output (RUN ticks; NaN otherwise)
``cmd_q`` …         (N, n)      the command published to the writer: ``cmd_q`` rad, ``cmd_dq`` rad/s,
``cmd_tau``                     ``cmd_kp`` N·m/rad, ``cmd_kd`` N·m·s/rad, ``cmd_tau`` N·m
``verdict``         (N,)        index of the safety trigger reported (0 none; 1 + index in safety.TRIGGERS)
``verdict_action``  (N,)        safety.SafetyAction value
``lateness``        (N,)        wake-up time − deadline, s
``t_obs`` …         (N,)        stage durations, s: ``t_obs``, ``t_inference``, ``t_safety`` (check, state
``t_tick``                      machine, filter), ``t_tick`` (the whole tick up to its row write)
``overrun``         (N,)        the tick woke up more than a period late
``ref_frame``       (N,)        row of the policy's reference motion this tick read (−1: none)
==================  ==========  ===========================================================================

Writer rows: ``w_t`` (scheduled send time s), ``w_late`` (send − scheduled s), ``w_read`` and ``w_write``
(backend.read / backend.write durations s), ``w_kind`` (CommandKind of what was sent), ``w_tick`` (policy tick of
the command). Events (transitions, safety triggers, watchdog, errors) are a list of dicts in ``meta["events"]``.
"""

from __future__ import annotations

import contextlib
import enum
import json
import logging
import logging.handlers
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

log = logging.getLogger(__name__)

LOGGER_NAME = "g1stack"
"""The session log collects this logger and its children (g1stack.deploy.*, g1stack.hw_drivers.*)."""


class CommandKind(enum.IntEnum):
    """What kind of command the writer sent (``w_kind``)."""

    NONE = -1
    """Nothing published yet."""
    PASSIVE = 0
    DAMP = 1
    STAND = 2
    RUN = 3
    ESTOP = 4
    """The damping command, latched by ESTOP."""
    DECAY = 5
    """The writer's own blend from the last command towards damping (policy missed K deadlines)."""
    WATCHDOG = 6
    """The damping command the writer sends on its own (blend complete, or the policy thread is dead)."""
    SHUTDOWN = 7
    """The damping command sent while the daemon stops."""


DAMPING_KINDS = frozenset({CommandKind.DAMP, CommandKind.ESTOP, CommandKind.WATCHDOG, CommandKind.SHUTDOWN})
"""Kinds whose command is the damping command (kp = 0, kd = damping_kd)."""


def stats_us(values: np.ndarray) -> dict[str, float]:
    """Median and p99 of durations given in s, in µs (NaN when empty)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"median_us": float("nan"), "p99_us": float("nan")}
    return {"median_us": float(np.median(v) * 1e6), "p99_us": float(np.percentile(v, 99) * 1e6)}


class _Ring:
    """Preallocated arrays written one row at a time by one thread; snapshots from any other thread.

    ``next_row()`` returns the row index to fill; ``commit()`` publishes it. A snapshot copies the arrays and
    drops the rows that were (or may have been) overwritten while it copied, so every row it returns is whole.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.count = 0
        """Rows committed since start (the ring holds the last ``capacity``)."""
        self._arrays: dict[str, np.ndarray] = {}

    def _add(self, name: str, shape: tuple[int, ...], dtype: Any, fill: float = 0.0) -> np.ndarray:
        a = np.full((self.capacity, *shape), fill, dtype=dtype)
        self._arrays[name] = a
        setattr(self, name, a)
        return a

    def _view(self, name: str, array: np.ndarray) -> np.ndarray:
        self._arrays[name] = array
        setattr(self, name, array)
        return array

    def next_row(self) -> int:
        return self.count % self.capacity

    def commit(self) -> None:
        self.count += 1

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of every array, oldest row first, only rows that were whole during the copy (a wrapped ring gives
        at most ``capacity − 1`` rows: the oldest slot is the one the writer may be filling)."""
        before = self.count
        copies = {name: a.copy() for name, a in self._arrays.items()}
        after = self.count
        cap = self.capacity
        # Rows numbered before … after (the last one possibly half-written) went into the slots of rows
        # before − cap … after − cap while we copied: keep only rows older than before and newer than after − cap.
        order = np.arange(max(0, after + 1 - cap), before) % cap
        return {name: c[order] for name, c in copies.items()}

    def rows_since(self, start: int, names: Sequence[str] | None = None) -> tuple[dict[str, np.ndarray], int]:
        """Copies of the rows committed from row number ``start`` on (oldest first, whole rows only), of ``names``
        (default: every array), and the row number to pass next time. Copies only those rows: the journal's
        segments and ``status`` read a second or ten, not the whole ring."""
        cap = self.capacity
        before = self.count
        first = max(start, before + 1 - cap)  # older rows are gone (overwritten) or being written
        slots = np.arange(first, before) % cap
        arrays = self._arrays if names is None else {n: self._arrays[n] for n in names}
        copies = {name: a[slots] for name, a in arrays.items()}  # fancy indexing: copies
        after = self.count
        # Rows numbered before … after went into slots of rows before − cap … after − cap while we copied.
        drop = max(0, after + 1 - cap - first)
        if drop:
            copies = {name: c[drop:] for name, c in copies.items()}
        return copies, before

    def tail(self, seconds_rows: int, names: Sequence[str]) -> dict[str, np.ndarray]:
        """The last ``seconds_rows`` rows of ``names`` (whole rows only)."""
        return self.rows_since(self.count - int(seconds_rows), names)[0]


SCALAR_COLUMNS: tuple[tuple[str, Any, float], ...] = (
    ("t", np.float64, np.nan),
    ("tick", np.int64, -1),
    ("mode", np.int8, 0),
    ("seq", np.int64, 0),
    ("state_age", np.float32, np.nan),
    ("verdict", np.int8, 0),
    ("verdict_action", np.int8, 0),
    ("lateness", np.float32, np.nan),
    ("t_obs", np.float32, np.nan),
    ("t_inference", np.float32, np.nan),
    ("t_safety", np.float32, np.nan),
    ("t_tick", np.float32, np.nan),
    ("overrun", np.bool_, False),
    ("ref_frame", np.int32, -1),
)
"""The blackbox's per-tick scalars: name, dtype, initial value (the module docstring says what each means)."""
SCALAR_FIELDS: tuple[str, ...] = tuple(name for name, _, _ in SCALAR_COLUMNS)
"""Field order of ``Blackbox.scalars`` (the order of the tuple a tick writes)."""
SCALAR_DTYPE = np.dtype([(name, dtype) for name, dtype, _ in SCALAR_COLUMNS], align=True)


class Blackbox(_Ring):
    """The policy tick's ring (see the module docstring for the arrays)."""

    # Every named column, an attribute set by _view in __init__ (the module docstring says what each holds).
    # Per-tick scalars, views of the fields of ``scalars``. Shape: (N,).
    t: np.ndarray
    tick: np.ndarray
    mode: np.ndarray
    seq: np.ndarray
    state_age: np.ndarray
    verdict: np.ndarray
    verdict_action: np.ndarray
    lateness: np.ndarray
    t_obs: np.ndarray
    t_inference: np.ndarray
    t_safety: np.ndarray
    t_tick: np.ndarray
    overrun: np.ndarray
    ref_frame: np.ndarray
    # Column blocks of ``wide``. Shape: (N, n) per joint, (N, 4) imu_quat, (N, 3) imu_gyro.
    q: np.ndarray
    dq: np.ndarray
    imu_quat: np.ndarray
    imu_gyro: np.ndarray
    cmd_q: np.ndarray
    cmd_dq: np.ndarray
    cmd_kp: np.ndarray
    cmd_kd: np.ndarray
    cmd_tau: np.ndarray

    def __init__(self, capacity: int, num_joints: int, obs_dim: int, num_actions: int) -> None:
        super().__init__(capacity)
        n = num_joints
        self.num_joints = n
        # The per-tick scalars are the fields of one structured array, so that a tick writes them as one row
        # (``scalars[i] = (t, tick, …)``, ~0.7 µs) instead of fourteen item writes (~0.18 µs each). Each name is a
        # view of its field, with its own dtype, read and snapshotted like any other array.
        self.scalars = np.zeros(self.capacity, dtype=SCALAR_DTYPE)
        """One row per tick, fields ``SCALAR_FIELDS`` in that order. Shape: (N,)."""
        for name, _, fill in SCALAR_COLUMNS:
            self.scalars[name] = fill
            self._view(name, self.scalars[name])
        # q, dq, imu_quat, imu_gyro and the five command fields are column blocks of one (N, 7n + 7) float64 array,
        # so that a tick writes them as two row copies (loop.PolicyTick: the packed state's first 2n + 7 values,
        # the command's (5, n) block) instead of nine. Snapshots copy each named view as before.
        wide = np.full((self.capacity, 7 * n + 7), np.nan)
        self.wide = wide
        """state_rows | cmd_rows (flattened) per row. Shape: (N, 7n + 7)."""
        self.state_rows = wide[:, : 2 * n + 7]
        """q | dq | imu_quat | imu_gyro per row, a view. Shape: (N, 2n + 7)."""
        self.cmd_rows = wide[:, 2 * n + 7 :].reshape(self.capacity, 5, n)
        """cmd_q, cmd_dq, cmd_kp, cmd_kd, cmd_tau per row, a view. Shape: (N, 5, n)."""
        col = 0
        for name, width in (("q", n), ("dq", n), ("imu_quat", 4), ("imu_gyro", 3)):
            self._view(name, wide[:, col : col + width])
            col += width
        for k, name in enumerate(("cmd_q", "cmd_dq", "cmd_kp", "cmd_kd", "cmd_tau")):
            self._view(name, self.cmd_rows[:, k])
        self.obs: np.ndarray
        self.action: np.ndarray
        self.set_policy_dims(obs_dim, num_actions)

    def set_policy_dims(self, obs_dim: int, num_actions: int) -> None:
        """(Re)allocate the observation and action columns (at start and when another policy is loaded)."""
        self._add("obs", (max(obs_dim, 0),), np.float32, np.nan)
        self._add("action", (max(num_actions, 0),), np.float32, np.nan)

    def policy_columns(self, obs_dim: int, num_actions: int) -> tuple[np.ndarray, np.ndarray]:
        """New obs/action arrays for a policy about to be swapped in (built off the tick; see ``install``)."""
        return (
            np.full((self.capacity, obs_dim), np.nan, dtype=np.float32),
            np.full((self.capacity, num_actions), np.nan, dtype=np.float32),
        )

    def install(self, obs: np.ndarray, action: np.ndarray) -> None:
        """Swap in columns built by ``policy_columns`` (reference assignment only: safe on the tick)."""
        self._arrays["obs"], self._arrays["action"] = obs, action
        self.obs, self.action = obs, action


class WriterLog(_Ring):
    """The command writer's ring: one row per cycle."""

    # The named columns, attributes set by _add in __init__. Shape: (N,).
    w_t: np.ndarray
    w_late: np.ndarray
    w_read: np.ndarray
    w_write: np.ndarray
    w_kind: np.ndarray
    w_tick: np.ndarray

    def __init__(self, capacity: int) -> None:
        super().__init__(capacity)
        self._add("w_t", (), np.float64, np.nan)
        self._add("w_late", (), np.float32, np.nan)
        self._add("w_read", (), np.float32, np.nan)
        self._add("w_write", (), np.float32, np.nan)
        self._add("w_kind", (), np.int8, -1)
        self._add("w_tick", (), np.int64, -1)


# -- session log ---------------------------------------------------------------------------------------------------


class SessionLog:
    """``session.log`` (and optionally the console) fed through a queue: callers never wait on a file."""

    FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-7s %(threadName)s %(name)s: %(message)s"

    def __init__(self, path: Path | None, *, level: str = "INFO", console: bool = True) -> None:
        self.path = path
        self._queue: queue.SimpleQueue[logging.LogRecord] = queue.SimpleQueue()
        self._queue_handler = logging.handlers.QueueHandler(self._queue)
        handlers: list[logging.Handler] = []
        fmt = logging.Formatter(self.FORMAT, datefmt="%Y-%m-%d %H:%M:%S")
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            file_handler = logging.FileHandler(path, encoding="utf-8")
            file_handler.setFormatter(fmt)
            handlers.append(file_handler)
        if console:
            stream = logging.StreamHandler()
            stream.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s", datefmt="%H:%M:%S"))
            handlers.append(stream)
        self._handlers = handlers
        self._listener = logging.handlers.QueueListener(self._queue, *handlers, respect_handler_level=False)
        self._logger = logging.getLogger(LOGGER_NAME)
        self._level = getattr(logging, level.upper())
        self._old_level = self._logger.level

    def start(self) -> SessionLog:
        self._logger.addHandler(self._queue_handler)
        self._logger.setLevel(self._level)
        self._listener.start()
        return self

    def stop(self) -> None:
        """Flush everything queued and close the file. Idempotent."""
        if self._queue_handler in self._logger.handlers:
            self._logger.removeHandler(self._queue_handler)
            self._logger.setLevel(self._old_level)
            self._listener.stop()
            for h in self._handlers:
                h.close()


# -- dumps ---------------------------------------------------------------------------------------------------------


def write_npz(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], *, durable: bool = True) -> Path:
    """Write arrays plus ``meta`` (JSON, key ``meta_json``) atomically (``atomic_file``): on any failure (ENOSPC,
    EFBIG, …) the temp file is removed and the error propagates: a full disk never leaves partial ``*.tmp.npz``
    files behind."""
    with atomic_file(path, durable=durable) as f:
        # numpy's stubs type **kwds beside the allow_pickle flag (no column is named so): the arrays as written
        np.savez(f, meta_json=np.array(json.dumps(meta, default=_json_default)), **arrays)  # type: ignore[arg-type]
    return path


@contextlib.contextmanager
def atomic_file(path: Path, *, durable: bool = True) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through: a temp file beside it, fsynced (``durable``), renamed over ``path``
    when the block ends, the folder fsynced (``durable``). A reader sees the old file or the whole new one. On any
    failure in the block or the rename the temp file is removed and the error propagates."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if durable:
        _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, Path):
        return str(value)
    return repr(value)


class TelemetryWorker:
    """A background thread that writes blackbox dumps on request (the tick only calls ``request_dump``)."""

    def __init__(
        self,
        session_dir: Path,
        collect: Callable[[], tuple[dict[str, np.ndarray], dict[str, Any]]],
        *,
        max_fault_dumps: int = 20,
    ) -> None:
        """``collect()`` → (arrays, meta) for a dump, called on this worker's thread."""
        self.session_dir = session_dir
        self._collect = collect
        self.max_fault_dumps = max_fault_dumps
        self._requests: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="deploy-telemetry", daemon=True)
        self._stop = threading.Event()
        self.fault_dumps: list[Path] = []
        self.failed = 0

    def start(self) -> TelemetryWorker:
        self._thread.start()
        return self

    def request_dump(self, reason: str) -> None:
        """Ask for a fault dump (non-blocking; from any thread, the tick included)."""
        self._requests.put(reason)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                reason = self._requests.get(timeout=0.1)
            except queue.Empty:
                continue
            if len(self.fault_dumps) >= self.max_fault_dumps:
                continue
            # A fault's aftermath is worth having too: wait a moment so the dump holds the ticks after the trigger.
            self._stop.wait(0.2)
            self.dump(f"blackbox-{len(self.fault_dumps) + 1}-{_slug(reason)}.npz", reason=reason)

    def dump(self, name: str, *, reason: str) -> Path | None:
        """Write one dump now (on the calling thread); returns its path, None if it failed (logged)."""
        try:
            arrays, meta = self._collect()
            meta = {**meta, "dump_reason": reason, "dump_time": time.time()}
            path = write_npz(self.session_dir / name, arrays, meta)
        except Exception as exc:  # a failed dump must never take the daemon down
            self.failed += 1
            log.error("blackbox dump %s failed: %r", name, exc)
            return None
        if name != "blackbox.npz":
            self.fault_dumps.append(path)
        log.info("blackbox written: %s (%s)", path, reason)
        return path

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)


def _slug(text: str) -> str:
    keep = "".join(c if c.isalnum() else "-" for c in text.lower())
    return "-".join(p for p in keep.split("-") if p)[:40] or "fault"


# -- reading logs back ---------------------------------------------------------------------------------------------


def find_blackbox(source: str | Path) -> Path:
    """The npz to read: ``source`` itself, or in a session folder its ``blackbox.npz`` (else the newest dump)."""
    path = Path(source).expanduser()
    if path.is_file():
        return path
    if path.is_dir():
        final = path / "blackbox.npz"
        if final.is_file():
            return final
        dumps = sorted(path.glob("blackbox*.npz"), key=lambda p: p.stat().st_mtime)
        if dumps:
            return dumps[-1]
        raise FileNotFoundError(f"{path} holds no blackbox*.npz (is it a deploy session folder?)")
    raise FileNotFoundError(f"{path} does not exist")


def load_log(source: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, meta) of a blackbox dump or a session folder. A session without its final ``blackbox.npz`` (a
    daemon killed by SIGKILL, OOM or power loss) is read from its journal (``deploy.journal``): the segments
    fsynced up to the last second."""
    from g1stack.deploy.journal import JOURNAL_DIR, read_journal

    folder = Path(source).expanduser()
    if folder.is_dir() and folder.name == JOURNAL_DIR:
        return read_journal(folder)
    if folder.is_dir() and not (folder / "blackbox.npz").is_file() and (folder / JOURNAL_DIR).is_dir():
        return read_journal(folder / JOURNAL_DIR)
    path = find_blackbox(source)
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "meta_json"}
        meta = json.loads(str(data["meta_json"])) if "meta_json" in data.files else {}
    meta.setdefault("source", str(path))
    return arrays, meta
