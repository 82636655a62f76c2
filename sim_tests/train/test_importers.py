"""Importers: G1 CSV and BeyondMimic/mjlab NPZ round trips, bodies and joints matched by name, precise errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER
from g1stack.contract.motion import MotionClip, save_motion, write_npz
from g1stack.train.motion.fk import MotionKinematics, breadth_first_body_names, breadth_first_joint_names
from g1stack.train.motion.importers import (
    MotionImportError,
    export_bm_npz,
    import_bm_npz,
    import_g1_csv,
    import_motion,
    import_other_model_npz,
    read_g1_csv,
    write_g1_csv,
)

_ARRAYS = ("joint_pos", "joint_vel", "root_pos", "root_quat", "root_lin_vel", "root_ang_vel",
           "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")  # fmt: skip


def assert_same_clip(a: MotionClip, b: MotionClip, atol: float = 1e-12) -> None:
    assert a.fps == b.fps and a.joint_names == b.joint_names and a.body_names == b.body_names
    for name in _ARRAYS:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, rtol=0, err_msg=name)


@pytest.fixture
def clip(generated: dict[str, MotionClip]) -> MotionClip:
    return generated["step_in_place"]  # every leg joint and the root move


# -- G1 CSV ---------------------------------------------------------------------------------------------------------


def test_csv_round_trip(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    path = write_g1_csv(clip, tmp_path / "m.csv")
    first = path.read_text().splitlines()[0].split(",")
    assert len(first) == 36
    assert [float(v) for v in first[3:7]] == [*clip.root_quat[0, 1:], clip.root_quat[0, 0]]  # xyzw on disk
    back = import_g1_csv(path, kin, fps=clip.fps)
    assert_same_clip(back, clip)
    assert back.sha256 == clip.sha256  # the whole pipeline (FD velocities, FK bodies) is deterministic
    assert "m.csv" in back.source and "sha256" in back.source


def test_csv_quaternion_is_converted_to_wxyz(kin: MotionKinematics, tmp_path: Path) -> None:
    s = math.sqrt(0.5)
    joints = ",".join(["0.0"] * 29)
    # 90° yaw written as x y z w = 0 0 s s, on two frames; a header line first
    text = f"{','.join(['c'] * 36)}\n0,0,0.75,0,0,{s},{s},{joints}\n0.1,0,0.75,0,0,{s},{s},{joints}\n"
    (tmp_path / "yaw.csv").write_text(text)
    root_pos, root_quat, joint_pos = read_g1_csv(tmp_path / "yaw.csv")
    np.testing.assert_allclose(root_quat, [[s, 0.0, 0.0, s]] * 2, atol=1e-15)
    assert joint_pos.shape == (2, 29) and root_pos[1, 0] == 0.1
    clip = import_g1_csv(tmp_path / "yaw.csv", kin)
    assert clip.fps == 30.0  # the format's rate
    np.testing.assert_allclose(clip.root_lin_vel, [[3.0, 0.0, 0.0]] * 2, atol=1e-12)  # 0.1 m in 1/30 s


def _csv(tmp_path: Path, rows: list[list[str]]) -> Path:
    path = tmp_path / "bad.csv"
    path.write_text("".join(",".join(r) + "\n" for r in rows))
    return path


def test_csv_with_35_columns_names_the_line(tmp_path: Path) -> None:
    good = ["0.0"] * 6 + ["1.0"] + ["0.0"] * 29
    path = _csv(tmp_path, [good, good, good[:35], good])
    with pytest.raises(MotionImportError, match=r"bad\.csv line 3: 35 columns, expected 36"):
        read_g1_csv(path)


def test_csv_nan_names_the_frame_and_column(tmp_path: Path) -> None:
    good = ["0.0"] * 6 + ["1.0"] + ["0.0"] * 29
    bad = list(good)
    bad[7 + 3] = "nan"  # the 4th joint in SDK order: left_knee_joint
    path = _csv(tmp_path, [good, good, bad])
    with pytest.raises(MotionImportError, match=r"line 3 \(frame 2\), column 11 \(left_knee_joint\): not finite"):
        read_g1_csv(path)
    assert G1_JOINT_NAMES_SDK_ORDER[3] == "left_knee_joint"


def test_csv_other_errors(tmp_path: Path) -> None:
    good = ["0.0"] * 6 + ["1.0"] + ["0.0"] * 29
    with pytest.raises(MotionImportError, match=r"line 2, column 5: 'x' is not a number"):
        read_g1_csv(_csv(tmp_path, [good, [*good[:4], "x", *good[5:]]]))
    with pytest.raises(MotionImportError, match=r"line 2 \(frame 1\): the root quaternion .* norm 2"):
        read_g1_csv(_csv(tmp_path, [good, [*good[:6], "2.0", *good[7:]]]))
    with pytest.raises(MotionImportError, match="1 frame"):
        read_g1_csv(_csv(tmp_path, [good]))


def test_csv_resampled_to_50_fps(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    thirty = import_g1_csv(write_g1_csv(clip.replace(fps=30.0), tmp_path / "m.csv"), kin)
    fifty = import_g1_csv(tmp_path / "m.csv", kin, fps_out=50.0)
    assert fifty.fps == 50.0 and fifty.num_frames == math.floor(thirty.duration_s * 50 + 1e-9) + 1
    assert kin.check(fifty).ok  # bodies refilled from FK at the new frames
    np.testing.assert_allclose(fifty.joint_pos[::5], thirty.joint_pos[::3], atol=1e-12)  # shared instants


# -- BeyondMimic / mjlab NPZ ----------------------------------------------------------------------------------------


def test_bm_npz_with_shuffled_bodies_and_names_gives_the_same_clip(
    clip: MotionClip, kin: MotionKinematics, tmp_path: Path
) -> None:
    order = list(np.random.default_rng(7).permutation(kin.body_names))
    path = export_bm_npz(clip, tmp_path / "bm.npz", kin, body_order=order, joint_order="isaac")
    with np.load(path) as data:
        assert list(data["body_names"]) == order
        assert list(data["joint_names"]) == list(breadth_first_joint_names(kin.model, kin.robot))
    back = import_bm_npz(path, kin)
    assert back.body_names == kin.body_names and back.joint_names == kin.robot.joint_names  # canonical orders
    assert_same_clip(back, clip)


def test_bm_npz_without_names_is_refused(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    path = export_bm_npz(clip, tmp_path / "bm.npz", kin, with_names=False)
    with pytest.raises(MotionImportError, match=r"no body_names.*--body-names isaac.*--body-names mujoco") as info:
        import_bm_npz(path, kin)
    assert info.value.field == "body_names"
    with pytest.raises(MotionImportError, match="no joint_names") as info:
        import_bm_npz(path, kin, body_names="isaac")
    assert info.value.field == "joint_names"
    assert_same_clip(import_bm_npz(path, kin, body_names="isaac", joint_names="isaac"), clip)


def test_a_wrong_body_order_is_refused_with_the_right_one_suggested(
    clip: MotionClip, kin: MotionKinematics, tmp_path: Path
) -> None:
    path = export_bm_npz(clip, tmp_path / "bm.npz", kin, with_names=False)  # BeyondMimic: breadth-first
    with pytest.raises(MotionImportError, match="do not match forward kinematics") as info:
        import_bm_npz(path, kin, body_names="mujoco", joint_names="isaac")  # mjlab's order: the silent failure
    message = str(info.value)
    assert "the body names do not match the data's body order" in message
    assert "matches forward kinematics with --body-names isaac" in message
    with pytest.raises(MotionImportError, match="--joint-names isaac"):
        import_bm_npz(path, kin, body_names="isaac", joint_names="mujoco")
    unchecked = import_bm_npz(path, kin, body_names="mujoco", joint_names="isaac", check_fk=False)
    assert not kin.check(unchecked).ok  # imported as asked, and still caught by validation


def test_mjlab_npz_in_mujoco_order(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    path = export_bm_npz(clip, tmp_path / "mj.npz", kin, body_order="mujoco", joint_order="mujoco", with_names=False)
    assert_same_clip(import_bm_npz(path, kin, body_names="mujoco", joint_names="mujoco"), clip)
    names = ",".join(kin.body_names)
    assert_same_clip(import_bm_npz(path, kin, body_names=names, joint_names=list(kin.robot.joint_names)), clip)


def test_names_given_for_a_file_that_has_them_must_agree(
    clip: MotionClip, kin: MotionKinematics, tmp_path: Path
) -> None:
    path = export_bm_npz(clip, tmp_path / "bm.npz", kin)
    assert_same_clip(import_bm_npz(path, kin, body_names="isaac"), clip)  # the same order: fine
    with pytest.raises(MotionImportError, match="names its body order itself"):
        import_bm_npz(path, kin, body_names="mujoco")


def test_unknown_bodies_and_bad_shapes(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    path = export_bm_npz(clip, tmp_path / "bm.npz", kin)
    with np.load(path) as data:
        arrays = dict(data)
    extra = dict(arrays)
    extra["body_names"] = np.array([*arrays["body_names"], "racket_link"])
    for key in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        extra[key] = np.concatenate([arrays[key], arrays[key][:, :1]], axis=1)
    write_npz(tmp_path / "extra.npz", extra)
    with pytest.raises(MotionImportError, match=r"does not have: \['racket_link'\]"):
        import_bm_npz(tmp_path / "extra.npz", kin)
    assert_same_clip(import_bm_npz(tmp_path / "extra.npz", kin, allow_unknown_bodies=True), clip)

    short = dict(arrays, body_names=arrays["body_names"][:-1])
    with pytest.raises(MotionImportError, match="29 body names for 30 bodies"):
        import_bm_npz(write_npz(tmp_path / "short.npz", short), kin)
    missing = {k: v for k, v in arrays.items() if k != "body_lin_vel_w"}
    with pytest.raises(MotionImportError, match="body_lin_vel_w"):
        import_bm_npz(write_npz(tmp_path / "missing.npz", missing), kin)
    bad = dict(arrays, body_quat_w=arrays["body_quat_w"] * 0.5)
    with pytest.raises(MotionImportError, match=r"norm 0\.5"):
        import_bm_npz(write_npz(tmp_path / "bad.npz", bad), kin)


def test_holosoma_layout(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    # holosoma: joint_pos (T, 7 + J) = root xyz, root wxyz, joints; joint_vel (T, 6 + J); a `world` body first
    ordered = clip.with_body_order(kin.body_names)
    t = clip.num_frames

    def with_world(a: np.ndarray, fill: list[float]) -> np.ndarray:
        return np.concatenate([np.tile(fill, (t, 1, 1)), a], axis=1)

    arrays = {
        "fps": np.array([clip.fps]),
        "joint_names": np.array(clip.joint_names),
        "body_names": np.array(["world", *kin.body_names]),
        "joint_pos": np.concatenate([clip.root_pos, clip.root_quat, clip.joint_pos], axis=1),
        "joint_vel": np.concatenate([clip.root_lin_vel, clip.root_ang_vel, clip.joint_vel], axis=1),
        "body_pos_w": with_world(ordered.body_pos_w, [0.0, 0.0, 0.0]),  # type: ignore[arg-type]
        "body_quat_w": with_world(ordered.body_quat_w, [1.0, 0.0, 0.0, 0.0]),  # type: ignore[arg-type]
        "body_lin_vel_w": with_world(ordered.body_lin_vel_w, [0.0, 0.0, 0.0]),  # type: ignore[arg-type]
        "body_ang_vel_w": with_world(ordered.body_ang_vel_w, [0.0, 0.0, 0.0]),  # type: ignore[arg-type]
    }
    assert_same_clip(import_bm_npz(write_npz(tmp_path / "holo.npz", arrays), kin), clip)


def test_a_g1stack_file_imports_as_itself(clip: MotionClip, kin: MotionKinematics, tmp_path: Path) -> None:
    path = save_motion(clip, tmp_path / "m.npz")
    assert import_motion(path, "npz", kin).sha256 == clip.sha256
    with pytest.raises(ValueError, match="unknown motion format 'bvh'"):
        import_motion(path, "bvh", kin)


def test_breadth_first_order_is_what_the_isaac_preset_uses(
    kin: MotionKinematics, clip: MotionClip, tmp_path: Path
) -> None:
    path = export_bm_npz(clip, tmp_path / "bm.npz", kin, body_order="isaac")
    with np.load(path) as data:
        assert tuple(data["body_names"]) == breadth_first_body_names(kin.model)
        pelvis = list(data["body_names"]).index("pelvis")
        assert pelvis == 0  # both stacks put the root first; the rest is where they differ


# -- a motion from another G1 description -----------------------------------------------------------------------------


def _other_model_file(clip: MotionClip, kin: MotionKinematics, path: Path, torso_offset_m: float) -> Path:
    """A BM-format file as another G1 description writes it: a ``world`` body first, two links our model lacks,
    and its torso ``torso_offset_m`` (along x) from where our kinematics puts it."""
    bm = export_bm_npz(clip, path.with_name("ours.npz"), kin)
    with np.load(bm) as data:
        arrays = dict(data)
    names = list(arrays["body_names"])
    extra = ["world", *names, "pelvis_contour_link", "left_rubber_hand_link"]
    take = [names.index("pelvis"), *range(len(names)), names.index("pelvis"), names.index("left_wrist_yaw_link")]
    for key in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        arrays[key] = arrays[key][:, take].copy()
    arrays["body_pos_w"][:, 0] = 0.0  # the world at the origin
    arrays["body_pos_w"][:, extra.index("torso_link"), 0] += torso_offset_m
    arrays["body_names"] = np.array(extra)
    write_npz(path, arrays)
    return path


def test_another_models_file_is_imported_from_its_joints(clip: MotionClip, kin: MotionKinematics, tmp_path) -> None:
    path = _other_model_file(clip, kin, tmp_path / "theirs.npz", torso_offset_m=0.012)
    with pytest.raises(MotionImportError, match=r"does not have: \['pelvis_contour_link', 'left_rubber_hand_link'\]"):
        import_bm_npz(path, kin)  # the strict importer still refuses them
    imported, report = import_other_model_npz(path, kin)
    assert report.dropped_bodies == ("pelvis_contour_link", "left_rubber_hand_link")
    assert report.shared_bodies[0] == "torso_link"
    assert report.pos_err_m[0] == pytest.approx(0.012, abs=1e-9) and report.pos_err_m[1] < 1e-9
    assert imported.body_names == kin.body_names
    # the joints are the truth: the bodies are our FK (the offset torso is not carried over)
    assert_same_clip(imported, clip)
    assert kin.check(imported).ok


def test_another_models_file_whose_shared_bodies_disagree_is_refused(
    clip: MotionClip, kin: MotionKinematics, tmp_path: Path
) -> None:
    path = _other_model_file(clip, kin, tmp_path / "theirs.npz", torso_offset_m=0.05)
    with pytest.raises(MotionImportError, match=r"body 'torso_link' is 5.0 cm from forward kinematics") as info:
        import_other_model_npz(path, kin)
    assert info.value.field == "body_pos_w"
    imported, _ = import_other_model_npz(path, kin, pos_tol=0.06)  # a looser tolerance, said out loud
    assert imported.num_frames == clip.num_frames
    unnamed = export_bm_npz(clip, tmp_path / "unnamed.npz", kin, with_names=False)
    with pytest.raises(MotionImportError, match="must name its bodies and joints"):
        import_other_model_npz(unnamed, kin)
