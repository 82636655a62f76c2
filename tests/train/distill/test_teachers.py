"""Finding and loading teachers without an env: paths, shipped names, the motion beside an ONNX teacher, refusals."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.motion import load_motion
from g1stack.presets import policies_root
from g1stack.train.distill.teachers import TeacherError, load_teacher, resolve_teacher_path, teacher_motion_files

SHIPPED = policies_root() / "g1_squat_deepmimic"


def test_a_teacher_is_a_file_a_policy_folder_or_a_shipped_name() -> None:
    assert resolve_teacher_path(SHIPPED / "policy.onnx") == SHIPPED / "policy.onnx"
    assert resolve_teacher_path(SHIPPED) == SHIPPED / "policy.onnx"
    assert resolve_teacher_path("g1_squat_deepmimic") == SHIPPED / "policy.onnx"
    assert teacher_motion_files(["g1_squat_deepmimic"]) == [str(SHIPPED / "squat.npz")]


def test_the_shipped_teacher_loads_with_its_contract_and_clip() -> None:
    teacher = load_teacher("g1_squat_deepmimic")
    assert teacher.motions == (("squat", load_motion(SHIPPED / "squat.npz").sha256),)
    assert teacher.spec.action.num_actions == 29 and teacher.spec.control_dt == 0.02
    actions = teacher.act(np.zeros((3, teacher.spec.obs.dim), dtype=np.float32))
    assert actions.shape == (3, 29) and np.all(np.isfinite(actions))


def test_what_is_not_a_teacher_is_refused_by_name(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    with pytest.raises(TeacherError, match=re.escape(f"teacher {missing}: no such file or folder")):
        load_teacher(missing)
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(TeacherError, match="not a policy"):
        load_teacher(tmp_path / "notes.txt")
    (tmp_path / "broken.onnx").write_bytes(b"not onnx")
    with pytest.raises(TeacherError, match="not a readable ONNX file"):
        load_teacher(tmp_path / "broken.onnx")
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    (lonely / "policy.onnx").write_bytes((SHIPPED / "policy.onnx").read_bytes())  # without its squat.npz
    with pytest.raises(TeacherError, match=r"its reference motion squat\.npz is not beside it"):
        load_teacher(lonely)
