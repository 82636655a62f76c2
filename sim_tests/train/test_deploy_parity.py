"""Parity test 2 of the training issue: the deploy runtime, given the RobotState of a training env, builds the
training observation bit for bit — and the exported ONNX then gives it the action torch gives the env.

The env runs with encoder bias on (so the RobotState carries biased joint positions, as a robot's encoders do) and
the observation noise off (deploy never adds noise). Each step the ONNX action deploy computes drives the env, so
``last_action`` agrees too; 25 steps cover the motion reference rows, the phase and the heading-aligned anchor.

Twice: on the bundled 50 fps clip, and on the same clip at 30 fps, where training resamples it to the 50 Hz control
rate and export writes it at its source rate, so deploy resamples it too (one rule for both:
contract.motion.frame_blend; deploy once used lerp + nlerp, rounded otherwise, and disagreed at 30 fps).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import DomainRandomizationConfig
from g1stack.train.env.tracking_env import TrackingEnv
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.training import export_policy

STEPS = 25


@pytest.fixture(scope="module", params=["arm_wave", "arm_wave_30fps"])
def parity_setup(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    dr = dataclasses.replace(DomainRandomizationConfig(), obs_noise=False, push=None)
    motion = request.param
    if motion.endswith("_30fps"):
        from g1stack.contract.motion import resample, save_motion
        from g1stack.train.motion.generate import generate

        clip = resample(generate("arm_wave"), 30.0, velocities="interpolate")
        assert clip.fps == 30.0
        motion = str(save_motion(clip, tmp_path_factory.mktemp("clip30") / "arm_wave_30fps.npz"))
    cfg = TrackingEnvConfig(
        motions=(motion,),
        num_envs=2,
        physics_backend="serial",
        start_mode="start",
        reset_noise=None,
        randomization=dr,
        seed=3,
    )
    env = TrackingEnv(cfg)
    torch.manual_seed(0)
    policy = ActorCritic(env.obs_dim, env.critic_obs_dim, env.num_actions, PolicyConfig((64, 32), (32,)))
    policy.eval()
    with torch.no_grad():  # a non-trivial normaliser, as after training
        policy.actor_normalizer.mean.uniform_(-0.5, 0.5)
        policy.actor_normalizer.std.uniform_(0.5, 2.0)
    onnx_path = export_policy(policy, env, tmp_path_factory.mktemp("parity"))
    yield env, policy, onnx_path
    env.close()


def test_deploy_observation_equals_training_observation_bit_for_bit(parity_setup, load_on_g1) -> None:
    env, policy, onnx_path = parity_setup
    runtime = load_on_g1(onnx_path, control_dt=env.cfg.control_dt)
    obs, _ = env.reset(seed=5)
    assert np.any(env.joint_offsets != 0.0), "the encoder bias must be exercised"
    mismatched_steps = []
    for k in range(STEPS):
        runtime.step(env.robot_state(0))
        if not np.array_equal(runtime.obs[0], obs[0]):
            mismatched_steps.append((k, float(np.max(np.abs(runtime.obs[0] - obs[0])))))
        actions = np.zeros((env.num_envs, env.num_actions), dtype=np.float32)
        actions[0] = runtime.raw_action[0]
        with torch.no_grad():
            torch_action = policy.act_inference(torch.from_numpy(obs[:1])).numpy()
        np.testing.assert_allclose(runtime.raw_action[0], torch_action[0], atol=1e-5, rtol=1e-5)
        result = env.step(actions)
        assert not (result.terminated[0] or result.truncated[0]), f"env 0 finished at step {k}; pick a calmer case"
        obs = result.obs
    assert mismatched_steps == [], f"(step, max |Δobs|) where deploy differs from training: {mismatched_steps}"
    assert runtime.tick == STEPS
    # the reference rows did advance: the phase term is k/K, not constant
    assert 0.0 < obs[0, -1] < 1.0 or 0.0 < obs[0, -2] < 1.0


@pytest.mark.parametrize("fps", [30.0, 60.0, 50.0])
def test_the_reference_deploy_resamples_is_trainings_bit_for_bit(tmp_path, fps: float) -> None:
    """The float64 tables themselves, before any float32 cast hides an ulp: a clip whose pelvis turns (the anchor
    orientation changes every frame), at a rate that is not the control rate, is resampled by training (what
    ReferenceMotion does) and by deploy from the file export writes; joint positions, velocities and the anchor's
    position and orientation must agree to the bit."""
    from g1stack.contract.motion import quat_mul, resample
    from g1stack.deploy.policy_runtime import load_motion
    from g1stack.train.export import write_motion_for_policy
    from g1stack.train.motion.generate import generate

    clip = resample(generate("step_in_place"), fps, velocities="interpolate")
    yaw = np.linspace(0.0, 1.2, clip.num_frames)  # rad: the whole clip turns about world z
    turn = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    pelvis = clip.body_names.index("pelvis")
    body_quat = clip.body_quat_w.copy()
    body_quat[:, pelvis] = quat_mul(turn, body_quat[:, pelvis])
    clip = clip.replace(body_quat_w=body_quat)
    control_dt = 0.02
    trained = resample(clip, 1.0 / control_dt, velocities="interpolate")  # train/env/reference.py's call
    path, ref = write_motion_for_policy(clip, tmp_path, "turning_step", "pelvis")
    deployed = load_motion(path, ref, clip.joint_names, control_dt)
    assert deployed.num_ticks == trained.num_frames
    np.testing.assert_array_equal(deployed.joint_pos, trained.joint_pos)
    np.testing.assert_array_equal(deployed.joint_vel, trained.joint_vel)
    np.testing.assert_array_equal(deployed.anchor_pos_w, trained.body_pos_w[:, pelvis])
    np.testing.assert_array_equal(deployed.anchor_quat_w, trained.body_quat_w[:, pelvis])
