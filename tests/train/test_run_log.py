"""train.run_log: the one reader and the one cutter of metrics.jsonl and eval.jsonl."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from g1stack.errors import G1StackError
from g1stack.train.run_log import RunLogError, keep_rows_through, read_rows


def test_only_an_unterminated_last_line_may_be_torn(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    path.write_text('{"iteration": 1}\n\n{"iteration": 2}\n{"iteration": 3, "env_st')  # killed mid-append
    assert read_rows(path) == [{"iteration": 1}, {"iteration": 2}]
    path.write_text('{"iteration": 1}\n{"iteration": 2, "env_st\n')  # a whole line (it has its newline): bad
    with pytest.raises(RunLogError, match=r"log\.jsonl: line 2 is not valid JSON \(.*, column \d+\)"):
        read_rows(path)


def test_a_bad_line_is_a_g1stack_error_and_a_value_error(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    path.write_text('{"iteration": 1}\n"text"\n')
    with pytest.raises(RunLogError, match=r"line 2 must be a JSON object, got str") as info:
        read_rows(path)
    assert isinstance(info.value, G1StackError) and isinstance(info.value, ValueError)


def test_keep_rows_through_cuts_back_to_the_iteration(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    path.write_text(
        '{"iteration": 1, "x": 0.5}\n[1]\n{"x": 2}\n{"iteration": 2}\n{"iteration": "3"}\n{"iteration": 3}\n'
        '{"iteration": 4}\n{"itera'
    )
    path.chmod(0o600)
    old_umask = os.umask(0o022)
    try:
        keep_rows_through(path, 3)
    finally:
        os.umask(old_umask)
    assert path.read_text() == '{"iteration": 1, "x": 0.5}\n{"iteration": 2}\n{"iteration": 3}\n'
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # a fresh file under the umask, not mkstemp's 0600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.jsonl"]  # no temp file left
    keep_rows_through(tmp_path / "missing.jsonl", 3)
    assert not (tmp_path / "missing.jsonl").exists()
