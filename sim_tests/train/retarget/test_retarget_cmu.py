"""Retarget a 1.5 s slice of the real CMU walk onto the G1: feet on the floor, no sliding, limits, tracking, valid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.motion import load_motion, save_motion, validate_against_robot
from g1stack.train.motion.cli import validation_report
from g1stack.train.motion.fk import MotionKinematics
from g1stack.train.retarget.bvh import read_bvh
from g1stack.train.retarget.mapping import load_map
from g1stack.train.retarget.pipeline import retarget
from g1stack.train.retarget.quality import measure

ROOT = Path(__file__).resolve().parents[3]
CMU_MAP = ROOT / "configs" / "retarget" / "cmu.yaml"


@pytest.fixture(scope="module")
def walk(g1_model, robot, cmu_dir: Path):
    cfg = load_map(CMU_MAP)
    # 4.3–5.8 s: two steps of the straight walk (the clip also holds a crouch and a high knee raise)
    source = read_bvh(cmu_dir / "131_01_walk.bvh", unit_m=cfg.unit_m, up=cfg.up).to_source().slice_time(4.3, 5.8)
    kin = MotionKinematics(g1_model, robot)
    result = retarget(source, cfg, kin=kin)
    report, _ = measure(result, g1_model, robot, tolerance_m=cfg.ground_tolerance_m)
    return cfg, kin, result, report


@pytest.mark.slow
def test_retargeted_walk_quality(walk, robot) -> None:
    cfg, _, result, report = walk
    clip = result.clip
    # 180 source frames at 1/0.0083333 Hz span 1.49999 s → ⌊1.49999·50⌋ + 1 = 75 frames at 50 fps
    assert clip.fps == 50.0 and clip.num_frames == 75
    assert 0.78 < report["scale"] < 0.86  # G1 leg ≈ 0.66 m over the CMU subject's ≈ 0.80 m
    # feet on the ground: no penetration beyond 5 mm, stance soles within 5 mm of the floor
    assert report["ground"]["penetration_max_m"] <= cfg.ground_tolerance_m
    assert report["ground"]["stance_float_max_m"] <= cfg.ground_tolerance_m
    # both feet have stance phases, and a stance foot does not slide (mean < 1 cm/s, worst < 5 cm/s)
    assert all(0.2 < f < 0.9 for f in report["stance_fraction"].values())
    assert report["foot_skating_m_s"]["all"]["mean"] < 0.01
    assert report["foot_skating_m_s"]["all"]["max"] < 0.05
    # joints inside the soft limits (the IK's constraint), so inside the hard limits by ≥ 10 % of half the range
    assert report["joint_limits"]["soft"]["min_rad"] >= 0.0
    assert report["joint_limits"]["hard"]["frames_beyond"] == 0
    # mapped keypoints tracked: mean 5 cm (body-origin offsets between a human and the G1 are several cm), feet 2 cm
    assert report["tracking_m"]["mean"] < 0.05
    for foot in ("left_ankle_roll_link", "right_ankle_roll_link"):
        assert report["tracking_m"]["per_body"][foot]["mean"] < 0.02
    assert report["self_collision"]["frames"] == 0
    # the root follows the source: ≈ 1.5 m of forward travel scaled by s, pelvis upright and at walking height
    travel = np.linalg.norm(clip.root_pos[-1, :2] - clip.root_pos[0, :2])
    src_travel = np.linalg.norm(np.diff(result.source.joint("Hips")[[0, -1], :2], axis=0))
    assert travel == pytest.approx(src_travel * report["scale"], rel=0.1)
    assert clip.root_pos[:, 2].min() > 0.6 and clip.root_pos[:, 2].max() < 0.8
    assert not [i for i in validate_against_robot(clip, robot) if i.severity == "error"]


@pytest.mark.slow
def test_retargeted_walk_validates_as_a_file(walk, tmp_path: Path) -> None:
    _, kin, result, _ = walk
    path = save_motion(result.clip, tmp_path / "walk.npz")
    clip = load_motion(path)
    report = validation_report(clip, kin)
    assert report["ok"], report["errors"]
    assert report["fk"]["ok"]


@pytest.mark.slow
def test_the_tracking_env_trains_on_the_retargeted_walk(walk, tmp_path: Path) -> None:
    """The trainers accept the file: a TrackingEnv on it starts every env on the reference (reference state
    initialisation) and a policy step gives finite rewards and observations."""
    from g1stack.train.env.config import TrackingEnvConfig
    from g1stack.train.env.randomization import DomainRandomizationConfig
    from g1stack.train.env.tracking_env import TrackingEnv

    _, _, result, _ = walk
    path = save_motion(result.clip, tmp_path / "walk.npz")
    cfg = TrackingEnvConfig(
        motions=(str(path),),
        num_envs=2,
        physics_backend="serial",
        num_threads=1,
        start_mode="start",
        reset_noise=None,
        randomization=DomainRandomizationConfig.none(),
    )
    env = TrackingEnv(cfg)
    try:
        env.reset(seed=0)
        # Started at frame 0 without noise: the robot is the retargeted first frame, joint for joint.
        np.testing.assert_allclose(env.robot_state_now.joint_pos, result.clip.joint_pos[[0, 0]], atol=1e-6)
        step = env.step(np.zeros((2, env.num_actions), dtype=np.float32))
        assert np.all(np.isfinite(step.obs)) and np.all(np.isfinite(step.reward))
        assert env.reference.num_ticks[0] == result.clip.num_frames  # 50 fps clip at the 50 Hz policy rate
    finally:
        env.close()
