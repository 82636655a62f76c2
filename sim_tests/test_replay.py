"""Replays of recorded G1 trajectories (sim/replay.py), the sim2sim pelvis samples and ``g1stack eval --render``.

Frame selection and the joins are checked against hand-worked indices; the name mapping with a shuffled joint
order; the renders by opening their files (PNG, contact sheet, GIF with PIL) and comparing pixels. Rendering
tests skip, naming the reason, when no OpenGL context can be made here.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy.sim2sim import PELVIS_FILE, PelvisMonitor
from g1stack.sim import replay
from g1stack.sim.g1_model import G1Indices
from g1stack.sim.png import read_png_size
from g1stack.sim.replay import (
    default_qpos,
    nearest_indices,
    qpos_from_parts,
    qpos_from_sim2sim,
    render_trajectory,
    sample_frames,
    write_contact_sheet,
    write_gif,
)

Image = pytest.importorskip("PIL.Image", reason="the contact sheet labels and the GIF need pillow")


@pytest.fixture(scope="module")
def gl(g1_model: mujoco.MjModel) -> None:
    """Skip when this machine cannot make an offscreen OpenGL context (no display, no EGL/OSMesa)."""
    try:
        renderer = mujoco.Renderer(g1_model, height=8, width=8)
    except Exception as exc:  # any GL failure means: cannot render here
        pytest.skip(f"no offscreen OpenGL context here ({exc}); install libegl1 or libosmesa6")
    renderer.close()


# -- frame selection and joins (no rendering) -----------------------------------------------------------------------


def test_sample_frames_picks_the_nearest_configuration_every_frame_period() -> None:
    # 20 samples at 20 Hz (0 … 0.95 s) shown at 10 fps: every second sample, 0 … 0.9 s → 10 frames.
    idx, t = sample_frames(20, 10.0, np.arange(20) * 0.05)
    assert idx.tolist() == list(range(0, 20, 2))
    np.testing.assert_allclose(t, np.arange(10) * 0.1)
    # Jittered times: floor(0.21 · 10) + 1 = 3 frames at 0, 0.1, 0.2 s → nearest samples 0 (0.0), 2 (0.09), 4 (0.21).
    idx, t = sample_frames(5, 10.0, np.array([0.0, 0.04, 0.09, 0.13, 0.21]))
    assert idx.tolist() == [0, 2, 4]
    np.testing.assert_allclose(t, [0.0, 0.09, 0.21])
    # Without times every configuration is a frame, 1/fps apart.
    idx, t = sample_frames(3, 4.0)
    assert idx.tolist() == [0, 1, 2] and t.tolist() == [0.0, 0.25, 0.5]
    with pytest.raises(ValueError, match="non-decreasing"):
        sample_frames(3, 10.0, np.array([0.0, 0.2, 0.1]))
    with pytest.raises(ValueError, match="fps_out"):
        sample_frames(3, 0.0)


def test_nearest_indices_clamps_at_both_ends_and_breaks_ties_to_the_earlier() -> None:
    s = np.array([0.0, 0.02, 0.04])
    # −1 → 0; 0.009 → 0 (0.009 < 0.011); 0.01 → 0 (tie); 0.031 → 2 (0.009 < 0.011); 9 → 2.
    assert nearest_indices(s, np.array([-1.0, 0.009, 0.01, 0.031, 9.0])).tolist() == [0, 0, 0, 2, 2]


def test_qpos_from_parts_places_the_pelvis_and_maps_joints_by_name(g1_model: mujoco.MjModel, robot: RobotSpec) -> None:
    idx = G1Indices.from_model(g1_model, robot)
    names = list(robot.joint_names)
    # Two joints only, given in reverse canonical order: the rest keeps the default pose.
    knee, hip = names.index("left_knee_joint"), names.index("right_hip_pitch_joint")
    qpos = qpos_from_parts(
        g1_model,
        root_pos=np.array([[1.0, 2.0, 0.7]]),
        root_quat=np.array([[0.0, 0.0, 0.0, 1.0]]),
        joint_pos=np.array([[0.5, -0.25]]),
        joint_names=[names[hip], names[knee]],
    )
    assert qpos.shape == (1, g1_model.nq)
    r = idx.root_qpos_adr
    assert qpos[0, r : r + 7].tolist() == [1.0, 2.0, 0.7, 0.0, 0.0, 0.0, 1.0]
    assert qpos[0, idx.qpos_adr[hip]] == 0.5 and qpos[0, idx.qpos_adr[knee]] == -0.25
    others = np.setdiff1d(idx.qpos_adr, idx.qpos_adr[[hip, knee]])
    np.testing.assert_array_equal(qpos[0, others], default_qpos(g1_model)[others])
    with pytest.raises(ValueError, match=r"no joints named \['tail_joint'\]"):
        qpos_from_parts(g1_model, np.zeros((1, 3)), np.zeros((1, 4)), np.zeros((1, 1)), ["tail_joint"])


def _fake_sim2sim_dir(folder: Path, robot: RobotSpec) -> tuple[list[str], np.ndarray]:
    """A report folder: pelvis.npz (3 samples) and a blackbox whose joints are in a shuffled order.

    Blackbox row k (tick at 100 s + 0.02·k, the daemon started at 100 s) holds, for the joint of canonical index j,
    q = 0.01·j + 0.001·k rad. Row 4 is an unfilled ring slot (NaN). Returns (shuffled names, pelvis positions).
    """
    names = list(robot.joint_names)
    order = np.random.default_rng(3).permutation(len(names))
    shuffled = [names[j] for j in order]
    rows = 4
    q = 0.01 * order[None, :] + 0.001 * np.arange(rows)[:, None]
    t = 100.0 + 0.02 * np.arange(rows)
    q, t = np.vstack([q, np.full((1, len(names)), np.nan)]), np.append(t, np.nan)
    meta = {"joint_names": shuffled, "start_time": 100.0}
    np.savez(folder / "blackbox.npz", meta_json=np.array(json.dumps(meta)), t=t, q=q)
    pos = np.array([[0.0, 0.0, 0.75], [0.1, 0.0, 0.74], [0.2, 0.0, 0.73]])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    np.savez(folder / PELVIS_FILE, t=np.array([0.009, 0.031, 0.5]), pos=pos, quat=quat)
    return shuffled, pos


def test_qpos_from_sim2sim_joins_by_nearest_time_and_maps_a_shuffled_joint_order(
    g1_model: mujoco.MjModel, robot: RobotSpec, tmp_path: Path
) -> None:
    _, pos = _fake_sim2sim_dir(tmp_path, robot)
    times, qpos = qpos_from_sim2sim(tmp_path, model=g1_model)
    assert times.tolist() == [0.009, 0.031, 0.5]
    idx = G1Indices.from_model(g1_model, robot)
    # Pelvis 0.009 s → tick 0 (0.000); 0.031 s → tick 2 (0.040, nearer than 0.020); 0.5 s → the last tick, 3.
    for sample, row in enumerate([0, 2, 3]):
        expected = 0.01 * np.arange(robot.num_joints) + 0.001 * row  # canonical order: joint j holds 0.01·j
        np.testing.assert_allclose(qpos[sample, idx.qpos_adr], expected, atol=1e-12)
    np.testing.assert_array_equal(qpos[:, idx.root_qpos_adr : idx.root_qpos_adr + 3], pos)


def test_qpos_from_sim2sim_names_the_missing_pelvis_file(
    g1_model: mujoco.MjModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(FileNotFoundError, match=r"pelvis\.npz is missing.*rerun the sim2sim"):
        qpos_from_sim2sim(tmp_path, model=g1_model)
    assert replay.main([str(tmp_path)]) == 2  # python -m g1stack.sim.replay: one line, exit 2
    assert capsys.readouterr().err.startswith(f"g1stack: error: {tmp_path / PELVIS_FILE} is missing")


class _FakePlant:
    def pelvis_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.1, -0.2, 0.75]), np.array([0.0, 1.0, 0.0, 0.0])  # upside down about x: tilt 180°


def test_pelvis_monitor_saves_the_full_pose_relative_to_the_daemon_start(tmp_path: Path) -> None:
    monitor = PelvisMonitor(_FakePlant(), rate_hz=200.0).start()
    deadline = time.monotonic() + 2.0
    while len(monitor.t) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    monitor.stop()
    n = len(monitor.t)
    assert n >= 3
    start = monitor.t[0] - 1.5  # the daemon started 1.5 s before the first sample
    path = monitor.save(tmp_path / PELVIS_FILE, start)
    with np.load(path) as data:
        assert sorted(data.files) == ["pos", "quat", "t"]
        assert data["t"].shape == (n,) and data["pos"].shape == (n, 3) and data["quat"].shape == (n, 4)
        assert data["t"][0] == pytest.approx(1.5)
        assert np.all(np.diff(data["t"]) > 0.0)
        np.testing.assert_array_equal(data["pos"], np.tile([0.1, -0.2, 0.75], (n, 1)))
        np.testing.assert_array_equal(data["quat"], np.tile([0.0, 1.0, 0.0, 0.0], (n, 1)))
    assert monitor.tilt[0] == pytest.approx(180.0)


# -- contact sheet and GIF from synthetic images (no rendering) -----------------------------------------------------


def _solid(value: int, h: int = 360, w: int = 480) -> np.ndarray:
    return np.full((h, w, 3), value, dtype=np.uint8)


def test_contact_sheet_tiles_half_size_frames_with_time_labels(tmp_path: Path) -> None:
    notes: list[str] = []
    frames = [(0.5 * k, _solid(40 + 20 * k)) for k in range(8)]
    path = write_contact_sheet(frames, tmp_path / "sheet.png", notes)
    # 480×360 frames → 240×180 tiles, 4 columns × 2 rows, 4-px gaps: 4·240 + 5·4 = 980 by 2·180 + 3·4 = 372.
    assert read_png_size(path.read_bytes()) == (980, 372)
    with Image.open(path) as img:
        sheet = np.asarray(img.convert("RGB"))
    assert notes == []
    assert sheet[0, 0].tolist() == [255, 255, 255]  # the gap
    # Tile 5 (row 1, column 1) starts at x = 4 + 244, y = 4 + 184; its middle is the frame's grey 40 + 20·5.
    assert sheet[188 + 90, 248 + 120].tolist() == [140, 140, 140]
    # The label box (black, anti-aliased white text) sits at each tile's top-left corner.
    label = sheet[4:20, 4:40]
    assert (label == 0).all(axis=-1).mean() > 0.4 and (label > 200).all(axis=-1).any()


def test_gif_holds_every_distinct_frame_and_notes_merged_duplicates(tmp_path: Path) -> None:
    paths = []
    for k, value in enumerate([10, 60, 60, 110]):  # frames 1 and 2 are identical
        paths.append(tmp_path / f"frame_{k:04d}.png")
        Image.fromarray(_solid(value, 24, 32)).save(paths[-1])
    notes: list[str] = []
    path, count = write_gif(paths, tmp_path / "run.gif", 10.0, notes)
    assert path is not None and count == 3
    with Image.open(path) as gif:
        assert gif.n_frames == 3 and gif.size == (32, 24)
        assert gif.info["loop"] == 0
        assert gif.info["duration"] == 100  # 1000 ms / 10 fps
    assert notes == ["the GIF holds 3 of 4 frames: pillow merged identical consecutive ones"]


# -- rendering ------------------------------------------------------------------------------------------------------


def _walking_pelvis(g1_model: mujoco.MjModel, robot: RobotSpec, count: int = 10) -> np.ndarray:
    """``count`` configurations of the default pose, the pelvis moving 5 cm per row along x and y."""
    idx = G1Indices.from_model(g1_model, robot)
    qpos = np.tile(default_qpos(g1_model), (count, 1))
    qpos[:, idx.root_qpos_adr] += 0.05 * np.arange(count)
    qpos[:, idx.root_qpos_adr + 1] += 0.05 * np.arange(count)
    return qpos


@pytest.mark.slow  # ~4 s on a busy 2-core machine with software OpenGL (≈ 0.35 s a frame)
def test_render_trajectory_writes_distinct_frames_a_contact_sheet_and_a_gif(
    gl: None, g1_model: mujoco.MjModel, robot: RobotSpec, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(replay, "find_ffmpeg", lambda: None)  # the same result whether or not ffmpeg is installed
    stale = tmp_path / "frames" / "frame_0042.png"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old run")
    qpos = _walking_pelvis(g1_model, robot)
    # 96×72 stays within the shared model's offscreen buffer (640×480): the model is not modified.
    result = render_trajectory(qpos, tmp_path, width=96, height=72, follow=False, model=g1_model)

    assert result["frames"] == 10 and result["size"] == [96, 72]
    assert result["t_s"] == [0.0, 0.9]  # no times: row k at k / 10 fps
    assert result["gl_backend"] == os.environ.get("MUJOCO_GL", "") and result["gl_backend"] in ("egl", "osmesa")
    assert result["render_frames_per_s"] == pytest.approx(10 / result["render_s"])
    frames = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert [p.name for p in frames] == [f"frame_{k:04d}.png" for k in range(10)]  # the stale frame is gone
    images = []
    for p in frames:
        with Image.open(p) as img:
            images.append(np.asarray(img.convert("RGB")))
    assert all(img.shape == (72, 96, 3) for img in images)
    assert len(np.unique(images[0].reshape(-1, 3), axis=0)) > 50  # a scene, not a flat colour
    for a, b in itertools.pairwise(images):
        assert np.count_nonzero(np.any(a != b, axis=-1)) > 50, "consecutive frames must show the pelvis moving"

    # 8 of 10 frames, full size (96 ≤ 320 px), 4 columns: 4·96 + 5·4 = 404 by 2·72 + 3·4 = 156.
    assert read_png_size(Path(result["contact_sheet"]).read_bytes()) == (404, 156)
    with Image.open(result["gif"]) as gif:
        assert gif.n_frames == 10 == result["gif_frames"] and gif.size == (96, 72)
    assert result["mp4"] is None and any("no MP4: ffmpeg is not installed" in n for n in result["notes"])

    # The reference ghost: a translucent second robot, here shifted 0.6 m sideways, changes the picture.
    ghost = render_trajectory(
        qpos[:1], tmp_path / "ghost", width=96, height=72, follow=False, model=g1_model,
        reference_qpos=qpos[:1], reference_offset_m=(0.0, 0.6, 0.0),
    )  # fmt: skip
    assert ghost["reference"] is True
    with Image.open(tmp_path / "ghost" / "frames" / "frame_0000.png") as img:
        with_ghost = np.asarray(img.convert("RGB")).astype(np.int32)
    greener = (with_ghost[..., 1] - images[0][..., 1].astype(np.int32)) > 20
    assert np.count_nonzero(greener) > 30, "the green ghost is drawn"


def test_render_trajectory_writes_an_mp4_with_the_bundled_ffmpeg(
    gl: None, g1_model: mujoco.MjModel, robot: RobotSpec, tmp_path: Path
) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="the sim extra brings imageio-ffmpeg")
    qpos = _walking_pelvis(g1_model, robot)
    result = render_trajectory(qpos, tmp_path, width=96, height=72, follow=False, model=g1_model)
    mp4 = Path(result["mp4"])
    assert mp4.name == "run.mp4" and mp4.stat().st_size > 0
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(mp4))
    assert frames == 10 and seconds == pytest.approx(1.0, abs=0.05)  # 10 frames at 10 fps


def test_render_trajectory_refuses_a_trajectory_of_another_model(g1_model: mujoco.MjModel, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=rf"expected \(T, {g1_model.nq}\)"):
        render_trajectory(np.zeros((3, 5)), tmp_path, model=g1_model)


# -- g1stack eval --render ------------------------------------------------------------------------------------------


STAND_TRAIN_ENV = {"motions": ("stand",), "physics_backend": "serial", "num_threads": 1}
"""The training env of the eval tests: the bundled 3-s "stand" clip, serial physics."""


@pytest.fixture(scope="module")
def stand_env():
    from g1stack.train.env.config import TrackingEnvConfig
    from g1stack.train.env.tracking_env import TrackingEnv
    from g1stack.train.eval import eval_env_config

    train_env = TrackingEnvConfig(**STAND_TRAIN_ENV)
    env = TrackingEnv(eval_env_config(train_env, num_envs=2, seed=0, randomization="none"))
    yield env
    env.close()


def test_episode_recorder_keeps_env_zeros_episode_until_its_end(stand_env) -> None:
    from g1stack.train.eval import EpisodeRecorder, evaluate

    recorder = EpisodeRecorder(0)
    report = evaluate(lambda obs: np.zeros((obs.shape[0], stand_env.num_actions), np.float32), stand_env, seed=0,
                      recorder=recorder)  # fmt: skip
    episode = report["episodes"][0]
    assert episode["fell"], "zero actions: the G1 falls within the 3-s stand clip"
    # Rows: the reset state, then steps 1 … L − 1; step L ended the episode and the env had already reset it.
    assert recorder.count == episode["length_steps"]
    a = recorder.arrays()
    assert a["robot_joint_pos"].shape == (recorder.count, 29)
    np.testing.assert_allclose(a["t"][-1], (recorder.count - 1) * 0.02)
    # Row 0 is the reference state itself (no reset noise); by the last row the robot has dropped from it.
    np.testing.assert_allclose(a["robot_root_pos"][0], a["reference_root_pos"][0], atol=1e-12)
    np.testing.assert_allclose(a["robot_joint_pos"][0], a["reference_joint_pos"][0], atol=1e-12)
    assert a["reference_root_pos"][-1, 2] - a["robot_root_pos"][-1, 2] > 0.1  # m


@pytest.mark.slow  # the eval, a model build and ~10 frames at 480×360: ~10 s here
def test_eval_cli_render_replays_env_zeros_episode(stand_env, gl: None, tmp_path: Path) -> None:
    import torch

    from g1stack.cli import main as g1stack_main
    from g1stack.train.env.config import TrackingEnvConfig
    from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
    from g1stack.train.training import TrainConfig, export_policy, save_config

    run = tmp_path / "run"
    torch.manual_seed(0)
    policy = ActorCritic(stand_env.obs_dim, stand_env.critic_obs_dim, stand_env.num_actions, PolicyConfig((32,), (32,)))
    save_config(TrainConfig(env=TrackingEnvConfig(**STAND_TRAIN_ENV)), run)
    export_policy(policy, stand_env, run / "export")
    code = g1stack_main(["eval", str(run), "--episodes", "1", "--randomization", "none", "--render", "--json"])
    assert code == 0
    report = json.loads((run / "eval" / "eval.json").read_text())
    render = report["render"]
    assert "error" not in render, render
    steps = report["episodes"][0]["length_steps"]
    # L recorded rows at 50 Hz span (L − 1)·0.02 s; at 10 fps that is floor((L − 1)·0.2) + 1 frames.
    assert render["frames"] == int(np.floor((steps - 1) * 0.2 + 1e-9)) + 1
    out = run / "eval" / "render"
    assert len(list((out / "frames").glob("frame_*.png"))) == render["frames"]
    assert (out / "contact_sheet.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(out / "run.gif") as gif:
        assert gif.size == (480, 360) and gif.n_frames == render["gif_frames"] >= 2
    assert render["reference"] is True and render["clip"] == "stand"


@pytest.mark.slow  # a real-time daemon run (1 s) and its replay
def test_sim2sim_eval_saves_pelvis_samples_and_renders_the_run(stand_env, gl: None, tmp_path: Path) -> None:
    import torch

    from g1stack.train.eval import sim2sim_eval
    from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
    from g1stack.train.training import export_policy

    torch.manual_seed(0)
    policy = ActorCritic(stand_env.obs_dim, stand_env.critic_obs_dim, stand_env.num_actions, PolicyConfig((32,), (32,)))
    export_policy(policy, stand_env, tmp_path / "export")
    report = sim2sim_eval(tmp_path / "export", duration_s=1.0, report_dir=tmp_path / "sim", plots=False, render=True)
    with np.load(tmp_path / "sim" / PELVIS_FILE) as data:
        t, pos = data["t"], data["pos"]
    assert report["pelvis_samples"] == str(tmp_path / "sim" / PELVIS_FILE)
    assert t.size >= 20 and t[0] >= 0.0 and np.all(np.diff(t) > 0.0)  # 50 Hz over ~1 s, after the daemon's start
    assert 0.6 < pos[0, 2] < 0.9  # m: the G1 stands at the start (0.75 m)
    render = report["render"]
    assert "error" not in render, render
    # One frame every 0.1 s from the first to the last pelvis sample.
    assert render["frames"] == int(np.floor((t[-1] - t[0]) * 10.0 + 1e-9)) + 1
    assert (tmp_path / "sim" / "render" / "run.gif").is_file()
    assert (tmp_path / "sim" / "render" / "contact_sheet.png").is_file()
