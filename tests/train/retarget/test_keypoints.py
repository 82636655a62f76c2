"""Keypoint .npz reader and SourceMotion validation: shapes, names, NaN, units and axes, slicing, resampling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.errors import SpecError
from g1stack.train.retarget.keypoints import read_keypoints, write_keypoints
from g1stack.train.retarget.source import SourceMotion


def write(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def good(t: int = 5) -> dict:
    pos = np.zeros((t, 2, 3))
    pos[:, 1, 0] = np.arange(t)  # joint B moves 1 unit per frame along file x
    return {"positions": pos, "joint_names": np.array(["A", "B"]), "fps": np.array(10.0)}


def test_reads_units_and_up_axis(tmp_path: Path) -> None:
    p = write(tmp_path / "k.npz", **good())
    m = read_keypoints(p, unit_m=0.01)  # centimetres, z up
    assert m.joint_names == ("A", "B") and m.fps == 10.0 and m.num_frames == 5
    np.testing.assert_allclose(m.joint("B")[3], [0.03, 0.0, 0.0])
    y_up = read_keypoints(p, up="y")  # file x → world y
    np.testing.assert_allclose(y_up.joint("B")[3], [0.0, 3.0, 0.0])


def test_round_trip(tmp_path: Path) -> None:
    m = SourceMotion(("A", "B"), np.random.default_rng(0).normal(size=(4, 2, 3)), 30.0)
    back = read_keypoints(write_keypoints(tmp_path / "r.npz", m))
    np.testing.assert_array_equal(back.positions, m.positions)
    assert back.fps == 30.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a.pop("fps"), r"fps: k.npz has no key\(s\) \['fps'\]"),
        (
            lambda a: a.update(positions=np.zeros((5, 3, 3))),
            r"positions: k.npz: has shape \(5, 3, 3\), expected \(T, 2, 3\)",
        ),
        (lambda a: a.update(joint_names=np.array([1, 2])), r"joint_names: k.npz: must be a 1-D string array"),
        (lambda a: a.update(joint_names=np.array(["A", "A"])), r"duplicate joint names \['A'\]"),
        (lambda a: a.update(fps=np.array(0.0)), r"fps: k.npz: must be a number > 0 Hz"),
        (lambda a: a.update(positions=np.zeros((1, 2, 3))), r"1 frame\(s\): a clip needs at least 2 frames"),
        (lambda a: a["positions"].__setitem__((3, 1, 2), np.nan), r"not finite at frame 3, joint 'B'"),
    ],
)
def test_bad_files(tmp_path: Path, change, message: str) -> None:
    arrays = good()
    change(arrays)
    with pytest.raises(SpecError, match=message):
        read_keypoints(write(tmp_path / "k.npz", **arrays))


def test_not_an_npz(tmp_path: Path) -> None:
    p = tmp_path / "x.npz"
    p.write_text("hello")
    with pytest.raises(SpecError, match=r"not a readable \.npz"):
        read_keypoints(p)
    with pytest.raises(SpecError, match="no such file"):
        read_keypoints(tmp_path / "missing.npz")


def test_slice_and_resample() -> None:
    pos = np.zeros((11, 1, 3))
    pos[:, 0, 0] = np.arange(11)  # x = frame index, 10 fps: x = 10·t
    m = SourceMotion(("A",), pos, 10.0)
    s = m.slice_time(0.2, 0.5)
    np.testing.assert_allclose(s.positions[:, 0, 0], [2, 3, 4, 5])
    r = m.resample(25.0)  # 1 s at 25 fps: 26 frames, x = 10·k/25
    assert r.num_frames == 26
    np.testing.assert_allclose(r.positions[:, 0, 0], 10 * np.arange(26) / 25, atol=1e-12)
    with pytest.raises(SpecError, match=r"holds 1 frame\(s\)"):
        m.slice_time(0.95, 1.0)
    with pytest.raises(SpecError, match="the source has no joint 'Z'"):
        m.joint("Z")
