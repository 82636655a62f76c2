"""The trained policy that ships with the project: it loads through deploy against the G1, its contract is the one
today's training env produces (a change to the observation or action contract must come with a retrained policy),
and it tracks its squat on fresh randomisation draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.policy_runtime import sha256_file
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.tracking_env import TrackingEnv
from g1stack.train.eval import evaluate_onnx

POLICY = Path(__file__).resolve().parents[2] / "policies" / "g1_squat_deepmimic" / "policy.onnx"


def test_the_shipped_policy_arms_on_the_g1(load_on_g1) -> None:
    runtime = load_on_g1(POLICY)
    spec = runtime.spec
    assert spec.motion is not None and spec.motion.id == "squat"
    assert sha256_file(POLICY.parent / "squat.npz") == spec.motion.sha256
    assert spec.motion.anchor_body == "pelvis"
    assert runtime.motion is not None and runtime.motion.num_ticks == 201  # 4 s at 50 Hz


def test_its_contract_is_what_the_training_env_produces_today(load_on_g1) -> None:
    runtime_spec = load_on_g1(POLICY).spec
    env = TrackingEnv(TrackingEnvConfig(motions=("squat",), num_envs=1, physics_backend="serial"))
    try:
        assert runtime_spec.obs == env.obs_spec, "the observation contract changed: retrain the shipped policy"
        assert runtime_spec.action == env.action_spec
        assert (runtime_spec.control_dt, runtime_spec.physics_dt) == (0.02, 0.005)
    finally:
        env.close()


@pytest.mark.slow
def test_it_tracks_the_squat_on_fresh_randomisation_draws() -> None:
    report = evaluate_onnx(POLICY, episodes=8, seed=7, randomization="default", num_threads=2)
    # Measured when it was shipped: see policies/README.md. Margins below those figures.
    assert report["success_rate"] >= 0.75
    assert report["body_pos_error_m"]["mean"] <= 0.06
    assert np.isfinite(report["joint_error_rad"]["mean"]) and report["joint_error_rad"]["mean"] <= 0.08
