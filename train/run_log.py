"""JSON-lines run logs (``metrics.jsonl``, ``eval.jsonl``): one JSON object per line, appended as a run trains.

A kill while appending can leave the last line cut short, without its newline: :func:`read_rows` drops it, and a
resumed run cuts its logs back to the checkpoint's iteration (:func:`keep_rows_through`) before appending again.
The one reader and the one cutter of both logs (the plots, the learning benchmark, the runner, the eval callback).
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import Any

from g1stack.errors import G1StackError

__all__ = ["RunLogError", "keep_rows_through", "read_rows"]


class RunLogError(G1StackError, ValueError):
    """A run log line that is neither blank nor a JSON object (the message names the file and the line). A
    ValueError too, so ``except ValueError`` still catches it."""


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of the JSON-lines file ``path``, in order.

    Blank lines are skipped; a last line without its newline that does not parse (a run killed mid-append) is
    dropped. RunLogError for a malformed line elsewhere (with its number) or a line that is not a JSON object. The
    caller checks that the file exists (its message says where that log comes from).
    """
    lines = path.read_text(encoding="utf-8").split("\n")
    rows: list[dict[str, Any]] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            if number == len(lines):  # the last line, with no newline after it: cut short by a kill
                break
            raise RunLogError(f"{path}: line {number} is not valid JSON ({exc.msg}, column {exc.colno})") from None
        if not isinstance(row, dict):
            raise RunLogError(f"{path}: line {number} must be a JSON object, got {type(row).__name__}")
        rows.append(row)
    return rows


def keep_rows_through(path: Path, iteration: int) -> None:
    """Keep the rows of ``path`` up to ``iteration`` (a resumed run logs again what follows), dropping lines that
    do not parse (torn by a kill) and rows without an integer ``iteration``; nothing when there is no file.

    Rewritten atomically: a unique temp file in the same folder (opened exclusively, so it gets the umask's
    permissions), fsync, ``os.replace``; the temp file is removed if writing fails.
    """
    if not path.is_file():
        return
    kept = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and isinstance(row.get("iteration"), int) and row["iteration"] <= iteration:
            kept.append(line + "\n")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "x", encoding="utf-8") as f:
            f.writelines(kept)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
