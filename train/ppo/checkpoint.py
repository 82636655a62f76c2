"""Crash-safe checkpoints: write to a temp file beside the target, fsync, atomically rename, fsync the folder.

A kill at any moment leaves either the previous file or the complete new one under the final name, never a
half-written one; a temp file left by a kill is never mistaken for a checkpoint (its name does not match), and the
next save in that folder removes it (``.<name>.<pid>.<random>.tmp``: its writer's pid is no longer running).

Layout of a run folder: ``<run_dir>/checkpoints/ckpt_<iteration:06d>.pt``.
"""

from __future__ import annotations

import os
import pickle
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import torch

from g1stack.contract.errors import G1StackError

CHECKPOINT_DIR = "checkpoints"
"""Sub-folder of a run folder holding its checkpoints."""

_CKPT_RE = re.compile(r"^ckpt_(\d+)\.pt$")
_TMP_RE = re.compile(r"^\..+\.pt\.(\d+)\.[^.]+\.tmp$")
"""A save's temp file, ``.<checkpoint name>.<pid of the writer>.<random>.tmp``."""


class CheckpointError(G1StackError):
    """A checkpoint is missing, unreadable (truncated, corrupt, not a checkpoint) or does not fit the run."""


def checkpoint_path(run_dir: str | os.PathLike[str], iteration: int) -> Path:
    """Where the checkpoint after ``iteration`` completed iterations lives in ``run_dir``."""
    return Path(run_dir) / CHECKPOINT_DIR / f"ckpt_{iteration:06d}.pt"


def save_checkpoint(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Atomically write ``payload`` (torch.save) to ``path``, creating its folder. Returns the path.

    If serialising raises (an unpicklable object, a full disk), the temp file is removed, the previous file at
    ``path`` is untouched and the error propagates.
    """
    if not isinstance(payload, dict):
        raise TypeError(f"checkpoint payload must be a dict, got {type(payload).__name__}")
    path = Path(path)
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(folder)
    # Same folder as the target: os.replace is only atomic within one filesystem. The pid in the name tells a later
    # save whether the writer of a leftover temp file is still running.
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())  # data on disk before the rename makes it visible
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    _fsync_dir(folder)  # the rename itself durable
    return path


def remove_stale_temp_files(folder: str | os.PathLike[str]) -> list[Path]:
    """Delete the temp files of saves in ``folder`` whose writing process is gone (killed mid-save: up to a whole
    checkpoint each); a save still running in another process keeps its file. Returns the files removed."""
    removed = []
    for entry in Path(folder).glob(".*.tmp"):
        match = _TMP_RE.match(entry.name)
        if match is None or _process_running(int(match.group(1))):
            continue
        try:
            entry.unlink()
        except OSError:
            continue
        removed.append(entry)
    return removed


def _process_running(pid: int) -> bool:
    if pid == os.getpid():
        return True  # our own: another thread may be saving now
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, another user's
    except OSError:
        return True
    return True


def _fsync_dir(folder: Path) -> None:
    try:
        dir_fd = os.open(folder, os.O_RDONLY)
    except OSError:  # e.g. Windows cannot open folders; the rename is still atomic there
        return
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)


def load_checkpoint(path: str | os.PathLike[str], *, weights_only: bool = True) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` onto the CPU.

    ``weights_only=True`` (default) unpickles only plain data (tensors, dicts, lists, tuples, str, numbers, None),
    which is all the runner writes; pass False only for a trusted file holding other objects.
    Raises CheckpointError naming the file when it is missing, truncated, corrupt or not a dict.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=weights_only)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError, OSError) as err:
        raise CheckpointError(
            f"cannot read checkpoint {path} (truncated or corrupt file, or objects other than plain data): {err}"
        ) from err
    if not isinstance(payload, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(payload).__name__}, expected a dict")
    return payload


def list_checkpoints(run_dir: str | os.PathLike[str]) -> list[tuple[int, Path]]:
    """(iteration, path) of every checkpoint in ``run_dir``/checkpoints, oldest first; temp files are ignored."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    found = []
    for entry in folder.iterdir():
        match = _CKPT_RE.match(entry.name)
        if match and entry.is_file():
            found.append((int(match.group(1)), entry))
    return sorted(found)


def latest_checkpoint(run_dir: str | os.PathLike[str]) -> Path | None:
    """The checkpoint with the highest iteration in ``run_dir``/checkpoints, or None when there is none."""
    found = list_checkpoints(run_dir)
    return found[-1][1] if found else None
