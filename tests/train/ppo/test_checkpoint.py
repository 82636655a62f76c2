"""Checkpoints: atomic replace, failure mid-save, temp files ignored, clear errors for broken files."""

from __future__ import annotations

import fractions
import os
from pathlib import Path

import pytest
import torch

from g1stack.contract.errors import G1StackError
from g1stack.train.ppo.checkpoint import (
    CheckpointError,
    checkpoint_path,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    remove_stale_temp_files,
    save_checkpoint,
)


class _ExplodesWhenPickled:
    def __reduce__(self) -> tuple[object, ...]:
        raise RuntimeError("boom while pickling")


def test_round_trip_and_layout(tmp_path: Path) -> None:
    path = checkpoint_path(tmp_path, 7)
    assert path == tmp_path / "checkpoints" / "ckpt_000007.pt"
    payload = {"iteration": 7, "w": torch.arange(3.0), "cfg": {"hidden": (64, 64), "name": "x", "lr": None}}
    assert save_checkpoint(path, payload) == path
    loaded = load_checkpoint(path)
    assert loaded["iteration"] == 7 and loaded["cfg"] == {"hidden": (64, 64), "name": "x", "lr": None}
    torch.testing.assert_close(loaded["w"], torch.arange(3.0))
    assert [p.name for p in path.parent.iterdir()] == ["ckpt_000007.pt"]  # no temp file left behind


def test_failure_mid_save_keeps_the_previous_file_and_leaves_no_stray_file(tmp_path: Path) -> None:
    path = checkpoint_path(tmp_path, 2)
    save_checkpoint(path, {"iteration": 2, "w": torch.ones(1000)})
    with pytest.raises(RuntimeError, match="boom"):
        # the tensor is written first, then pickling the object raises half-way through the file
        save_checkpoint(path, {"w": torch.zeros(1000), "bad": _ExplodesWhenPickled()})
    assert load_checkpoint(path)["iteration"] == 2
    torch.testing.assert_close(load_checkpoint(path)["w"], torch.ones(1000))
    assert sorted(p.name for p in path.parent.iterdir()) == ["ckpt_000002.pt"]
    assert latest_checkpoint(tmp_path) == path
    with pytest.raises(TypeError, match="dict"):
        save_checkpoint(path, [1, 2])  # type: ignore[arg-type]


def test_latest_ignores_temp_and_foreign_files_and_orders_by_iteration(tmp_path: Path) -> None:
    assert latest_checkpoint(tmp_path) is None  # no checkpoints folder at all
    for it in (9, 10, 1_000_000):
        save_checkpoint(checkpoint_path(tmp_path, it), {"iteration": it})
    folder = tmp_path / "checkpoints"
    # what a kill during save leaves, and other clutter
    (folder / ".ckpt_2000000.pt.a1b2c3.tmp").write_bytes(b"half a file")
    (folder / "ckpt_3000000.pt.tmp").write_bytes(b"")
    (folder / "notes.txt").write_text("x")
    (folder / "ckpt_4000000.pt").mkdir()  # a folder, not a file
    assert [it for it, _ in list_checkpoints(tmp_path)] == [9, 10, 1_000_000]
    assert latest_checkpoint(tmp_path) == folder / "ckpt_1000000.pt"


def test_broken_files_raise_checkpoint_error_naming_the_file(tmp_path: Path) -> None:
    good = save_checkpoint(tmp_path / "good.pt", {"w": torch.randn(5000)})
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    for path in (truncated, garbage, tmp_path / "missing.pt"):
        with pytest.raises(CheckpointError, match=path.name) as err:
            load_checkpoint(path)
        assert isinstance(err.value, G1StackError)
    not_a_dict = save_checkpoint(tmp_path / "list.pt", {"x": 1})
    torch.save([1, 2], not_a_dict)
    with pytest.raises(CheckpointError, match="expected a dict"):
        load_checkpoint(not_a_dict)


def test_weights_only_rejects_arbitrary_objects_unless_trusted(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "obj.pt", {"x": fractions.Fraction(1, 3)})
    with pytest.raises(CheckpointError, match=r"obj\.pt"):
        load_checkpoint(path)
    assert load_checkpoint(path, weights_only=False)["x"] == fractions.Fraction(1, 3)


def test_a_save_killed_midway_leaves_a_temp_file_that_the_next_save_removes(tmp_path: Path) -> None:
    """SIGKILL during torch.save: the temp file (a whole checkpoint's size) stays; the next save in the folder
    deletes it, but never the temp file of a save still running in another process."""
    import subprocess
    import sys

    folder = tmp_path / "checkpoints"
    script = (
        "import os, signal, sys, torch\n"
        "from g1stack.train.ppo import checkpoint\n"
        "def save(obj, f):\n"
        "    f.write(b'x' * 100000); f.flush(); os.kill(os.getpid(), signal.SIGKILL)\n"
        "torch.save = save\n"
        f"checkpoint.save_checkpoint({str(folder / 'ckpt_000001.pt')!r}, {{'w': 1}})\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert result.returncode == -9, result.stderr.decode()
    left = sorted(folder.glob(".*.tmp"))
    assert len(left) == 1 and left[0].stat().st_size == 100000  # what the kill leaves
    # A save of a process that is still running (ours, here: the pid in the name is alive) is left alone.
    live = folder / f".ckpt_000003.pt.{os.getpid()}.abcd1234.tmp"
    live.write_bytes(b"being written")
    save_checkpoint(checkpoint_path(tmp_path, 2), {"iteration": 2})
    assert sorted(folder.glob(".*.tmp")) == [live]
    assert remove_stale_temp_files(folder) == []
    assert [it for it, _ in list_checkpoints(tmp_path)] == [2]
