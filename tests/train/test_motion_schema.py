"""The reference-motion schema (contract/motion.py, numpy only): SO(3) maths, validation, hashing, files, resampling."""

from __future__ import annotations

import hashlib
import math
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.motion import (
    MOTION_FORMAT_VERSION,
    MotionClip,
    MotionError,
    angular_velocity,
    clip_from_positions,
    finite_difference,
    load_motion,
    motion_arrays,
    quat_exp,
    quat_log,
    quat_slerp,
    raise_on_errors,
    resample,
    save_motion,
    validate_against_robot,
    with_finite_difference_velocities,
    write_npz,
)
from g1stack.contract.rotations import quat_apply, quat_from_axis_angle, quat_mul

ROBOT = g1_robot_spec()
Z = np.array([0.0, 0.0, 1.0])


def yaw_quats(rate: float, fps: float, frames: int, start: float = 0.0) -> np.ndarray:
    """Rotation about world z at a constant ``rate`` rad/s: q_i = (cos(θ_i/2), 0, 0, sin(θ_i/2)),
    θ_i = start + rate·i/fps."""
    theta = start + rate * np.arange(frames) / fps
    return np.stack([np.cos(theta / 2), 0 * theta, 0 * theta, np.sin(theta / 2)], axis=1)


def make_clip(frames: int = 20, fps: float = 50.0, *, bodies: bool = True, source: str = "test") -> MotionClip:
    """A small G1 clip: joints at the default pose plus slow sines, yawing at 0.5 rad/s; two bodies (fake, but
    consistent in shape) so the body arrays are exercised."""
    t = np.arange(frames) / fps
    joint_pos = ROBOT.default_pos + 0.1 * np.sin(2.0 * t[:, None] + np.arange(ROBOT.num_joints))
    root_pos = np.stack([0.2 * t, 0 * t, 0.75 + 0 * t], axis=1)
    clip = clip_from_positions(fps, ROBOT.joint_names, joint_pos, root_pos, yaw_quats(0.5, fps, frames), source=source)
    if not bodies:
        return clip
    body_pos = np.stack([root_pos, root_pos + np.array([0.0, 0.0, 0.05])], axis=1)
    body_quat = np.stack([clip.root_quat, clip.root_quat], axis=1)
    clip = clip.replace(
        body_names=("pelvis", "torso_link"),
        body_pos_w=body_pos,
        body_quat_w=body_quat,
        body_lin_vel_w=np.zeros_like(body_pos),
        body_ang_vel_w=np.zeros_like(body_pos),
    )
    return with_finite_difference_velocities(clip)


# -- SO(3) and finite differences, hand-worked --------------------------------------------------------------------


def test_constant_yaw_rate_gives_the_exact_rate_at_every_frame() -> None:
    # q_{i+1} ⊗ q_{i−1}* is a yaw of 2·rate·dt, whose log is (0, 0, 2·rate·dt); divided by 2·dt: (0, 0, rate).
    # The one-sided ends see a yaw of rate·dt over dt: also exactly the rate.
    rate, fps = 1.3, 50.0
    q = yaw_quats(rate, fps, 40, start=2.9)  # crosses θ = π, where w changes sign
    for frame in ("world", "body"):
        omega = angular_velocity(q, 1.0 / fps, frame=frame)  # type: ignore[arg-type]
        np.testing.assert_allclose(omega, np.tile([0.0, 0.0, rate], (40, 1)), atol=1e-12)


def test_constant_body_rate_about_a_tilted_axis() -> None:
    # q(t) = q0 ⊗ exp(ω_b·t): body-frame rate ω_b, world-frame rate R(q0)·ω_b (R(exp(ω_b t)) leaves ω_b fixed).
    omega_b = np.array([0.4, -0.2, 0.9])
    q0 = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.array(0.7))
    t = np.arange(30) / 30.0
    q = quat_mul(q0, quat_exp(t[:, None] * omega_b))
    np.testing.assert_allclose(angular_velocity(q, 1 / 30.0, frame="body"), np.tile(omega_b, (30, 1)), atol=1e-12)
    np.testing.assert_allclose(angular_velocity(q, 1 / 30.0), np.tile(quat_apply(q0, omega_b), (30, 1)), atol=1e-12)


def test_quat_log_exp() -> None:
    np.testing.assert_array_equal(quat_log(np.array([1.0, 0.0, 0.0, 0.0])), np.zeros(3))
    np.testing.assert_array_equal(quat_log(np.array([-1.0, 0.0, 0.0, 0.0])), np.zeros(3))  # −q is the same rotation
    # 90° about x: q = (cos 45°, sin 45°, 0, 0) → rotation vector (π/2, 0, 0)
    s = math.sqrt(0.5)
    np.testing.assert_allclose(quat_log(np.array([s, s, 0.0, 0.0])), [math.pi / 2, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_log(np.array([-s, -s, 0.0, 0.0])), [math.pi / 2, 0.0, 0.0], atol=1e-15)
    rng = np.random.default_rng(1)
    r = rng.normal(size=(100, 3))
    r *= (rng.uniform(0.0, 3.1, 100) / np.linalg.norm(r, axis=1))[:, None]
    np.testing.assert_allclose(quat_log(quat_exp(r)), r, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(quat_exp(r), axis=1), 1.0, atol=1e-15)


def test_slerp_hand_worked() -> None:
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    yaw90 = quat_from_axis_angle(Z, np.array(math.pi / 2))
    np.testing.assert_allclose(quat_slerp(identity, yaw90, 0.5), quat_from_axis_angle(Z, np.array(math.pi / 4)))
    np.testing.assert_allclose(quat_slerp(identity, yaw90, 0.0), identity, atol=1e-15)
    np.testing.assert_allclose(quat_slerp(identity, yaw90, 1.0), yaw90, atol=1e-15)
    # −yaw90 is the same rotation: slerp takes the short way, not the 270° one
    np.testing.assert_allclose(quat_slerp(identity, -yaw90, 0.5), quat_from_axis_angle(Z, np.array(math.pi / 4)))
    np.testing.assert_allclose(quat_slerp(yaw90, yaw90, 0.3), yaw90, atol=1e-15)  # identical ends: no 0/0


def test_finite_difference_is_central_inside_one_sided_at_the_ends() -> None:
    t = np.arange(5) * 0.1
    x = t**2  # 0, 0.01, 0.04, 0.09, 0.16
    # inside: (x[i+1] − x[i−1]) / 0.2 = 2·t exactly for a parabola; ends: (0.01 − 0)/0.1 = 0.1, (0.16 − 0.09)/0.1 = 0.7
    np.testing.assert_allclose(finite_difference(x, 0.1), [0.1, 0.2, 0.4, 0.6, 0.7], atol=1e-12)


# -- construction and validation ------------------------------------------------------------------------------------


def test_a_clip_is_frozen_float64_and_read_only() -> None:
    clip = make_clip()
    assert clip.num_frames == 20 and clip.num_joints == 29 and clip.num_bodies == 2
    assert clip.duration_s == pytest.approx(19 / 50)
    for name in ("joint_pos", "root_quat", "body_pos_w", "body_ang_vel_w"):
        a = getattr(clip, name)
        assert a.dtype == np.float64 and not a.flags.writeable
    with pytest.raises(AttributeError):
        clip.fps = 30.0  # type: ignore[misc]
    empty = make_clip(bodies=False)
    assert empty.body_pos_w is not None and empty.body_pos_w.shape == (20, 0, 3)


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"fps": 0.0}, "fps", "> 0"),
        ({"fps": float("nan")}, "fps", "> 0"),
        ({"joint_pos": np.zeros((20, 28))}, "joint_pos", "(20, 29)"),
        ({"root_pos": np.zeros((20, 2))}, "root_pos", "expected (20, 3)"),
        ({"joint_names": ("a",) * 29}, "joint_names", "duplicate"),
        ({"body_pos_w": None}, "body_pos_w", "body arrays come together"),
    ],
)
def test_structural_errors_name_the_key(change: dict, field: str, words: str) -> None:
    with pytest.raises(MotionError, match=None) as info:
        make_clip().replace(**change)
    assert info.value.field == field
    assert words in str(info.value)


def test_one_frame_is_refused() -> None:
    clip = make_clip()
    with pytest.raises(MotionError, match="at least 2 frames"):
        clip.slice(0, 1)


def test_nan_names_the_frame_and_joint() -> None:
    clip = make_clip()
    q = clip.joint_pos.copy()
    q[7, clip.joint_index("left_knee_joint")] = np.nan
    with pytest.raises(MotionError, match=r"frame 7, joint 'left_knee_joint'") as info:
        clip.replace(joint_pos=q)
    assert info.value.field == "joint_pos"
    p = clip.body_pos_w.copy()  # type: ignore[union-attr]
    p[3, 1, 2] = np.inf
    with pytest.raises(MotionError, match=r"frame 3, body 'torso_link', component 2"):
        clip.replace(body_pos_w=p)


def test_non_unit_quaternion_names_the_frame() -> None:
    clip = make_clip()
    q = clip.root_quat.copy()
    q[11] *= 0.9
    with pytest.raises(MotionError, match=r"frame 11 has norm 0\.9") as info:
        clip.replace(root_quat=q)
    assert info.value.field == "root_quat"
    bq = clip.body_quat_w.copy()  # type: ignore[union-attr]
    bq[4, 0] = [0.0, 0.0, 0.0, 0.0]
    with pytest.raises(MotionError, match=r"frame 4, body 'pelvis'"):
        clip.replace(body_quat_w=bq)


def test_content_hash() -> None:
    a, b = make_clip(), make_clip(source="another source")
    assert a.sha256 == b.sha256  # the source text is not content
    assert len(a.sha256) == 64
    q = a.joint_pos.copy()
    q[5, 3] += 1e-12
    assert a.replace(joint_pos=q).sha256 != a.sha256
    assert a.replace(fps=49.0).sha256 != a.sha256
    assert a.with_body_order(("torso_link", "pelvis")).sha256 != a.sha256  # the order is part of the content


def test_joint_and_body_reordering_round_trip() -> None:
    clip = make_clip()
    names = tuple(reversed(clip.joint_names))
    moved = clip.with_joint_order(names)
    assert moved.joint_names == names
    np.testing.assert_array_equal(moved.joint_pos[:, 0], clip.joint_pos[:, -1])
    assert moved.with_joint_order(clip.joint_names).sha256 == clip.sha256
    assert clip.with_body_order(("torso_link", "pelvis")).with_body_order(clip.body_names).sha256 == clip.sha256
    with pytest.raises(MotionError, match="no body 'head_link'"):
        clip.with_body_order(("head_link",))


# -- validation against the robot -------------------------------------------------------------------------------------


def test_a_clean_clip_has_no_issues() -> None:
    assert validate_against_robot(make_clip(), ROBOT) == []


def test_hard_limit_violation_reports_the_worst_frame_and_joint_first() -> None:
    clip = make_clip()
    q = clip.joint_pos.copy()
    knee, elbow = clip.joint_index("left_knee_joint"), clip.joint_index("right_elbow_joint")
    q[4, knee] = ROBOT.joint("left_knee_joint").upper + 0.2
    q[9, knee] = ROBOT.joint("left_knee_joint").upper + 0.3  # the worst knee frame
    q[2, elbow] = ROBOT.joint("right_elbow_joint").lower - 0.05
    issues = validate_against_robot(clip.replace(joint_pos=q), ROBOT)
    errors = [i for i in issues if i.severity == "error"]
    assert len(errors) == 2
    assert "'left_knee_joint'" in errors[0].message and "frame 9" in errors[0].message
    assert "hard upper limit 2.8798 by 0.3000 rad (2 frame(s) beyond)" in errors[0].message
    assert "'right_elbow_joint'" in errors[1].message and "hard lower" in errors[1].message
    assert any(i.severity == "warning" and "soft upper" in i.message for i in issues)
    with pytest.raises(MotionError, match=r"left_knee_joint.*and 1 more error"):
        raise_on_errors(issues)


def test_soft_limits_and_speed_are_warnings() -> None:
    clip = make_clip()
    q = clip.joint_pos.copy()
    q[:, clip.joint_index("waist_roll_joint")] = 0.5  # soft limit ±0.468, hard ±0.52
    issues = validate_against_robot(clip.replace(joint_pos=q), ROBOT)
    assert [i.severity for i in issues] == ["warning"]
    assert "'waist_roll_joint'" in issues[0].message and "soft upper" in issues[0].message
    v = clip.joint_vel.copy()
    v[3, 0] = 40.0
    issues = validate_against_robot(clip.replace(joint_vel=v), ROBOT)
    assert [i.field for i in issues] == ["joint_vel"] and "frame 3" in issues[0].message
    raise_on_errors(issues)  # warnings only: no exception


def test_joint_names_must_match_the_robot() -> None:
    clip = make_clip()
    issues = validate_against_robot(clip, g1_robot_spec("g1_29dof_waist_locked"))
    assert [i.severity for i in issues] == ["error"]
    assert "waist_roll_joint" in issues[0].message
    assert validate_against_robot(clip, g1_robot_spec("g1_29dof_waist_locked"), allow_extra_joints=True) == []
    dropped = clip_from_positions(clip.fps, clip.joint_names[1:], clip.joint_pos[:, 1:], clip.root_pos, clip.root_quat)
    issues = validate_against_robot(dropped, ROBOT)
    assert issues[0].field == "joint_names" and "left_hip_pitch_joint" in issues[0].message


def test_xyzw_read_as_wxyz_is_flagged() -> None:
    clip = make_clip()
    xyzw = clip.root_quat[:, [1, 2, 3, 0]]  # what a CSV's xyzw columns look like when taken as wxyz
    issues = validate_against_robot(clip.replace(root_quat=xyzw), ROBOT)
    assert [i.field for i in issues] == ["root_quat"] and "(x, y, z, w)" in issues[0].message  # small yaw: w ≈ 0
    tipped = np.tile(quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.array(2.6)), (20, 1))  # 149° roll
    issues = validate_against_robot(clip.replace(root_quat=tipped), ROBOT)
    assert [i.field for i in issues] == ["root_quat"] and "upside down" in issues[0].message


# -- the file ---------------------------------------------------------------------------------------------------------


def test_save_load_round_trip_is_exact_and_deterministic(tmp_path: Path) -> None:
    clip = make_clip()
    a = save_motion(clip, tmp_path / "a.npz")
    b = save_motion(make_clip(), tmp_path / "sub" / "b.npz")
    assert a.read_bytes() == b.read_bytes()  # same content → same bytes → same file SHA-256 for deploy
    loaded = load_motion(a)
    assert loaded.sha256 == clip.sha256 and loaded.source == "test"
    for name in ("joint_pos", "joint_vel", "root_quat", "root_ang_vel", "body_pos_w", "body_quat_w"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(clip, name))
    assert loaded.joint_names == clip.joint_names and loaded.body_names == clip.body_names
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "sub"]  # no temp file left behind
    umask = os.umask(0)
    os.umask(umask)
    assert a.stat().st_mode & 0o777 == 0o666 & ~umask  # an ordinary file: the user's umask applies


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path: Path) -> None:
    path = save_motion(make_clip(), tmp_path / "m.npz")
    before = path.read_bytes()
    with pytest.raises(ValueError, match="pickle"):
        write_npz(path, {"fps": np.array([50.0]), "bad": np.array([object()], dtype=object)})  # fails mid-write
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def test_file_keys_are_a_superset_of_what_deploy_and_beyondmimic_read(tmp_path: Path) -> None:
    clip = make_clip()
    path = save_motion(clip, tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as data:
        assert data["joint_names"].dtype.kind == "U" and data["joint_names"].shape == (29,)
        assert data["fps"].shape == (1,) and float(data["fps"][0]) == 50.0
        assert data["joint_pos"].shape == data["joint_vel"].shape == (20, 29)
        np.testing.assert_array_equal(data["anchor_pos_w"], clip.body("torso_link")[0])  # BeyondMimic anchor
        np.testing.assert_array_equal(data["anchor_quat_w"], clip.body("torso_link")[1])
        for key in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
            assert data[key].shape[:2] == (20, 2)
        assert str(data["anchor_body"]) == "torso_link"
        assert int(data["format_version"]) == MOTION_FORMAT_VERSION


def test_deploy_runtime_loads_the_file(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    from g1stack.contract.policy_spec import MotionRef
    from g1stack.deploy.policy_runtime import load_motion as deploy_load_motion

    clip = make_clip(frames=26)
    path = save_motion(clip, tmp_path / "m.npz")
    ref = MotionRef(
        id="m", sha256=hashlib.sha256(path.read_bytes()).hexdigest(), fps=50.0, num_frames=26, anchor_body="torso_link"
    )
    ref_motion = deploy_load_motion(path, ref, list(reversed(ROBOT.joint_names)), control_dt=0.02)
    np.testing.assert_array_equal(ref_motion.joint_pos[:, 0], clip.joint_pos[:, -1])  # mapped by name
    np.testing.assert_allclose(ref_motion.anchor_quat_w, clip.body("torso_link")[1], atol=1e-15)


def test_load_refuses_damaged_foreign_and_newer_files(tmp_path: Path) -> None:
    clip = make_clip()
    arrays = motion_arrays(clip)
    tampered = dict(arrays, joint_pos=arrays["joint_pos"] + 1e-9)
    with pytest.raises(MotionError, match="edited or damaged") as info:
        load_motion(write_npz(tmp_path / "t.npz", tampered))
    assert info.value.field == "sha256"
    assert load_motion(tmp_path / "t.npz", verify_hash=False).num_frames == 20
    with pytest.raises(MotionError, match="newer g1stack"):
        load_motion(write_npz(tmp_path / "v.npz", dict(arrays, format_version=np.array(MOTION_FORMAT_VERSION + 1))))
    with pytest.raises(MotionError, match="unknown key"):
        load_motion(write_npz(tmp_path / "u.npz", dict(arrays, extra=np.zeros(3))))
    missing = {k: v for k, v in arrays.items() if k != "root_ang_vel"}
    with pytest.raises(MotionError, match="root_ang_vel") as info:
        load_motion(write_npz(tmp_path / "m.npz", missing))
    assert info.value.field == "root_ang_vel"
    with pytest.raises(MotionError, match="g1stack motion import"):
        load_motion(write_npz(tmp_path / "bm.npz", {"fps": np.array([50.0]), "joint_pos": np.zeros((3, 29))}))
    bad_anchor = dict(arrays, anchor_pos_w=arrays["anchor_pos_w"] + 0.1)
    with pytest.raises(MotionError, match="exact copy"):
        load_motion(write_npz(tmp_path / "a.npz", bad_anchor))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionError, match="not a readable"):
        load_motion(tmp_path / "junk.npz")
    nan = dict(arrays, root_pos=np.where(np.arange(3) == 1, np.nan, arrays["root_pos"]))
    with pytest.raises(MotionError, match=r"n\.npz: not finite .* frame 0, component 1"):
        load_motion(write_npz(tmp_path / "n.npz", nan), verify_hash=False)
    with zipfile.ZipFile(tmp_path / "a.npz") as zf:  # fixed dates: the bytes never depend on the clock
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


# -- resampling -------------------------------------------------------------------------------------------------------


def test_resample_30_to_50_fps() -> None:
    fps, frames, rate = 30.0, 31, 0.8  # 1 s
    t = np.arange(frames) / fps
    joint_pos = ROBOT.default_pos + 0.5 * t[:, None]  # linear in time: lerp is exact
    clip = clip_from_positions(fps, ROBOT.joint_names, joint_pos, np.stack([t, 2 * t, 0.7 + 0 * t], 1),
                               yaw_quats(rate, fps, frames))  # fmt: skip
    out = resample(clip, 50.0)
    assert out.fps == 50.0 and out.num_frames == 51 and out.duration_s == pytest.approx(1.0)
    t50 = np.arange(51) / 50.0
    np.testing.assert_allclose(out.joint_pos, ROBOT.default_pos + 0.5 * t50[:, None], atol=1e-12)
    np.testing.assert_allclose(out.root_pos[:, 1], 2 * t50, atol=1e-12)
    np.testing.assert_allclose(out.root_quat, yaw_quats(rate, 50.0, 51), atol=1e-12)  # slerp of a constant rate
    np.testing.assert_allclose(out.joint_vel, 0.5, atol=1e-9)  # recomputed at the new rate
    np.testing.assert_allclose(out.root_lin_vel, np.tile([1.0, 2.0, 0.0], (51, 1)), atol=1e-9)
    np.testing.assert_allclose(out.root_ang_vel, np.tile([0.0, 0.0, rate], (51, 1)), atol=1e-12)
    interp = resample(clip, 50.0, velocities="interpolate")
    np.testing.assert_allclose(interp.root_ang_vel, out.root_ang_vel, atol=1e-12)


def test_resample_keeps_bodies_and_never_runs_past_the_end() -> None:
    clip = make_clip(frames=20, fps=50.0)  # 0.38 s
    out = resample(clip, 30.0)
    assert out.num_frames == 12 and out.duration_s <= clip.duration_s  # frames at 0, 1/30, …, 11/30 = 0.367 s
    assert out.body_names == clip.body_names and out.body_pos_w.shape == (12, 2, 3)  # type: ignore[union-attr]
    np.testing.assert_allclose(np.linalg.norm(out.body_quat_w, axis=-1), 1.0, atol=1e-12)
    same = resample(clip, 50.0)
    np.testing.assert_allclose(same.joint_pos, clip.joint_pos, atol=1e-15)
    with pytest.raises(MotionError, match="target frame rate"):
        resample(clip, 0.0)
