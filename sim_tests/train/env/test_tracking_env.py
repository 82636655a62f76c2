"""TrackingEnv behaviour: shapes and observation layout, determinism, reference state initialisation, truncation at
the clip's end + hold, early terminations and auto-reset, action latency, encoder bias, pushes, multi-clip
(weights, composite reward, skill input) and the task-reward hook.

Speed: building the tracking model costs ~1.8 s (mostly MjSpec.delete in physics_only_model), so the module builds
it once and hands the same read-only model to every env (the env copies it per env before randomising); clips are
loaded once too. Envs are small (2–4), on the serial backend (one test on rollout with one thread), runs ≤ 45 steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence

import numpy as np
import pytest

import g1stack.train.env.tracking_env as tracking_env_module
from g1stack.contract.motion import MotionClip
from g1stack.contract.robot_spec import RobotSpec
from g1stack.contract.rotations import projected_gravity, quat_apply_inverse
from g1stack.sim.physics import PhysicsSettings
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import DomainRandomizationConfig, IntRange, PushConfig, Range
from g1stack.train.env.rewards import imitation_reward
from g1stack.train.env.tracking_env import TaskReward, TrackingEnv, load_clips
from g1stack.train.env.tracking_model import TRACKED_BODIES, TrackingModel, build_tracking_model
from g1stack.train.warm_start import reference_actions

NJ = 29  # G1 joints = actions
FRAME_DIM = 2 * NJ + 6 + 3 + 3 + NJ + NJ + NJ + 2  # 159: actor terms, see observations.ACTOR_TERMS
CRITIC_DIM = FRAME_DIM + 3 + 1 + 6 * len(TRACKED_BODIES)  # 159 + lin vel 3 + root z 1 + 2·14·3 = 247
NO_DR = DomainRandomizationConfig.none()


def _only(**terms: object) -> DomainRandomizationConfig:
    """Randomisation with the master switch on and only ``terms`` active (obs noise off unless named)."""
    return dataclasses.replace(NO_DR, enabled=True, **terms)


@pytest.fixture(scope="module", autouse=True)
def _shared_tracking_model() -> Iterator[None]:
    """Build the tracking model once per module. Safe to share: the env only reads its base model (clone_models
    copies it per env, ModelRandomizer and the reference's COM pass read it)."""
    cache: dict[tuple, TrackingModel] = {}

    def cached(
        robot: RobotSpec | None = None,
        body_names: Sequence[str] = TRACKED_BODIES,
        physics: PhysicsSettings | None = None,
    ) -> TrackingModel:
        key = (None if robot is None else robot.variant, tuple(body_names), physics)
        if key not in cache:
            cache[key] = build_tracking_model(robot, body_names, physics)
        return cache[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tracking_env_module, "build_tracking_model", cached)
        yield


@pytest.fixture(scope="module")
def clips() -> dict[str, MotionClip]:
    """Bundled clips at 50 fps: stand 151 frames (3 s), squat and arm_wave 201 frames (4 s)."""
    loaded, names = load_clips(["stand", "squat", "arm_wave"])
    return dict(zip(names, loaded, strict=True))


def make_env(
    clips: dict[str, MotionClip],
    names: tuple[str, ...] = ("stand",),
    task_reward: TaskReward | None = None,
    **cfg: object,
) -> TrackingEnv:
    """A small deterministic env: 2 envs, serial physics, start at frame 0, no reset noise, no randomisation."""
    values: dict[str, object] = {
        "motions": names,
        "num_envs": 2,
        "physics_backend": "serial",
        "num_threads": 1,
        "start_mode": "start",
        "reset_noise": None,
        "randomization": NO_DR,
        "seed": 0,
    }
    values.update(cfg)
    return TrackingEnv(
        TrackingEnvConfig(**values),  # type: ignore[arg-type]
        clips=[clips[n] for n in names],
        clip_names=names,
        task_reward=task_reward,
    )


def slot(env: TrackingEnv, name: str) -> slice:
    """Columns of actor term ``name`` (every history length is 1)."""
    (s,) = [s for s in env.obs_spec.layout() if s.term == name]
    return slice(s.start, s.stop)


@pytest.fixture(scope="module")
def wave_env(clips) -> Iterator[TrackingEnv]:
    """3 envs on arm_wave with uniform start ticks (each test resets it with its own seed)."""
    env = make_env(clips, ("arm_wave",), num_envs=3, start_mode="uniform", seed=1)
    yield env
    env.close()


@pytest.fixture(scope="module")
def stand_env(clips) -> Iterator[TrackingEnv]:
    """2 envs on stand, every episode starting at frame 0."""
    env = make_env(clips, ("stand",))
    yield env
    env.close()


# -- 1. shapes, dtypes and the observation layout ---------------------------------------------------------------


def test_reset_and_step_shapes_dtypes_and_finite_values(wave_env: TrackingEnv) -> None:
    env, n = wave_env, 3
    assert env.obs_dim == env.obs_spec.dim == FRAME_DIM == 159
    assert env.critic_obs_dim == CRITIC_DIM == 247
    obs, critic = env.reset(seed=0)
    assert obs.shape == (n, 159) and obs.dtype == np.float32
    assert critic.shape == (n, 247) and critic.dtype == np.float32
    assert np.isfinite(obs).all() and np.isfinite(critic).all()
    result = env.step(np.zeros((n, NJ), dtype=np.float32))
    assert result.obs.shape == (n, 159) and result.obs.dtype == np.float32
    assert result.critic_obs.shape == (n, 247) and result.critic_obs.dtype == np.float32
    assert result.final_critic_obs.shape == (n, 247)
    assert result.reward.shape == (n,) and result.reward.dtype == np.float32
    assert result.terminated.shape == result.truncated.shape == (n,)
    assert result.terminated.dtype == result.truncated.dtype == np.bool_
    assert np.isfinite(result.obs).all() and np.isfinite(result.reward).all()
    # Right after a reference start the DeepMimic reward is near its maximum Σw = 1 (tracking is near perfect).
    assert np.all(result.reward > 0.8) and np.all(result.reward <= 1.0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((n, NJ - 1)))


def test_observation_terms_sit_at_their_layout_slots(wave_env: TrackingEnv, clips: dict[str, MotionClip]) -> None:
    env = wave_env
    wave = clips["arm_wave"]
    k_rows = 201  # arm_wave at 50 fps: the reference has K = 201 rows
    obs, _ = env.reset(seed=4)
    ticks = env.ticks.copy()
    assert len(set(ticks.tolist())) == 3, "uniform starts should differ between the 3 envs for this seed"
    for i, k in enumerate(ticks):
        np.testing.assert_array_equal(obs[i, slot(env, "motion_joint_pos")], wave.joint_pos[k].astype(np.float32))
        np.testing.assert_allclose(obs[i, slot(env, "motion_joint_vel")], 0.05 * wave.joint_vel[k], atol=1e-6)
        angle = 2.0 * math.pi * k / k_rows
        np.testing.assert_allclose(obs[i, slot(env, "phase")], [math.sin(angle), math.cos(angle)], atol=1e-6)
    # No reset noise: the robot is exactly at the reference pelvis pose, so the relative anchor rotation is the
    # identity, whose first two matrix columns flattened row by row are [1, 0, 0, 1, 0, 0].
    np.testing.assert_allclose(obs[:, slot(env, "motion_anchor_ori_b")], [[1, 0, 0, 1, 0, 0]] * 3, atol=1e-6)
    q = env.physics.get_qpos()[:, env.idx.qpos_adr]
    default = np.asarray(env.robot.default_pos)
    np.testing.assert_allclose(obs[:, slot(env, "joint_pos_rel")], q - default, atol=1e-6)
    root_quat = env.physics.get_qpos()[:, 3:7]
    np.testing.assert_allclose(obs[:, slot(env, "projected_gravity")], projected_gravity(root_quat), atol=1e-6)
    np.testing.assert_array_equal(obs[:, slot(env, "last_action")], 0.0)

    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (3, NJ)).astype(np.float32)
    result = env.step(actions)
    assert not result.terminated.any() and not result.truncated.any()
    obs = result.obs
    np.testing.assert_array_equal(obs[:, slot(env, "last_action")], actions)
    qvel = env.physics.get_qvel()
    np.testing.assert_allclose(obs[:, slot(env, "base_ang_vel")], qvel[:, 3:6], atol=1e-5)  # gyro: pelvis frame
    np.testing.assert_allclose(obs[:, slot(env, "joint_vel")], 0.05 * qvel[:, env.idx.qvel_adr], atol=1e-5)
    for i, k in enumerate(ticks + 1):  # every env advanced one reference row
        np.testing.assert_array_equal(obs[i, slot(env, "motion_joint_pos")], wave.joint_pos[k].astype(np.float32))
        angle = 2.0 * math.pi * k / k_rows
        np.testing.assert_allclose(obs[i, slot(env, "phase")], [math.sin(angle), math.cos(angle)], atol=1e-6)
    # The critic starts with the noise-free actor frame, then the root height (column 159 + 3).
    np.testing.assert_array_equal(result.critic_obs[:, :FRAME_DIM], obs)
    np.testing.assert_allclose(result.critic_obs[:, FRAME_DIM + 3], env.physics.get_qpos()[:, 2], atol=1e-6)


# -- 2. determinism -------------------------------------------------------------------------------------------------


def test_same_seed_same_trajectory_other_seed_other_draws(clips: dict[str, MotionClip]) -> None:
    # Everything random on: default DR (model terms, latency, bias, obs noise, pushes) and default reset noise.
    cfg = {
        "num_envs": 2,
        "physics_backend": "rollout",
        "randomization": DomainRandomizationConfig(),
        "reset_noise": TrackingEnvConfig().reset_noise,
        "start_mode": "uniform",
        "seed": 7,
    }
    a = make_env(clips, ("arm_wave",), **cfg)
    b = make_env(clips, ("arm_wave",), **cfg)
    c = make_env(clips, ("arm_wave",), **{**cfg, "seed": 8})
    try:
        actions = np.random.default_rng(3).uniform(-0.2, 0.2, (12, 2, NJ)).astype(np.float32)
        obs_a, critic_a = a.reset()
        obs_b, critic_b = b.reset()
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(critic_a, critic_b)
        for act in actions:
            ra, rb = a.step(act), b.step(act)
            np.testing.assert_array_equal(ra.obs, rb.obs)
            np.testing.assert_array_equal(ra.critic_obs, rb.critic_obs)
            np.testing.assert_array_equal(ra.reward, rb.reward)
            np.testing.assert_array_equal(ra.terminated, rb.terminated)
        for key, value in a.randomizer.params.items():
            np.testing.assert_array_equal(value, b.randomizer.params[key], err_msg=key)
        c.reset()
        for key in ("friction", "body_mass_scale", "torso_com_offset", "kp_scale", "kd_scale", "effort_scale"):
            assert not np.array_equal(a.randomizer.params[key], c.randomizer.params[key]), key
        assert not np.array_equal(a.joint_offsets, c.joint_offsets)
        # The draws reach the per-env models: env 1's foot friction is its drawn value.
        geoms = c.randomizer.friction_geom_ids
        np.testing.assert_array_equal(c.models[1].geom_friction[geoms, 0], c.randomizer.params["friction"][1])
    finally:
        for env in (a, b, c):
            env.close()


def test_a_seeded_reset_repeats_the_episode(clips: dict[str, MotionClip]) -> None:
    # Every random draw on (model terms, latency, bias, obs noise, pushes, reset noise): the seed passed to reset
    # fixes the whole episode, whatever the env did before.
    env = make_env(
        clips,
        ("arm_wave",),
        randomization=DomainRandomizationConfig(),
        reset_noise=TrackingEnvConfig().reset_noise,
        start_mode="uniform",
    )
    try:
        actions = np.random.default_rng(6).uniform(-0.2, 0.2, (4, 2, NJ)).astype(np.float32)
        runs = []
        for _ in range(2):
            obs, _ = env.reset(seed=5)
            params = {k: v.copy() for k, v in env.randomizer.params.items()}
            trace = [obs.copy()] + [env.step(a).obs.copy() for a in actions]
            runs.append((params, env.ticks.copy(), np.stack(trace)))
        (p0, t0, o0), (p1, t1, o1) = runs
        for key, value in p0.items():
            np.testing.assert_array_equal(p1[key], value, err_msg=key)
        np.testing.assert_array_equal(t1, t0)
        np.testing.assert_array_equal(o1, o0)
    finally:
        env.close()


# -- 3. reference state initialisation ------------------------------------------------------------------------------


def test_start_mode_start_puts_every_env_at_the_first_reference_frame(
    stand_env: TrackingEnv, clips: dict[str, MotionClip]
) -> None:
    env, stand = stand_env, clips["stand"]
    env.reset(seed=0)
    np.testing.assert_array_equal(env.ticks, [0, 0])
    np.testing.assert_array_equal(env.episode_steps, [0, 0])
    qpos, qvel = env.physics.get_qpos(), env.physics.get_qvel()
    r, idx = env.idx.root_qpos_adr, env.idx
    np.testing.assert_array_equal(qpos[:, r : r + 3], [stand.root_pos[0]] * 2)
    np.testing.assert_array_equal(qpos[:, r + 3 : r + 7], [stand.root_quat[0]] * 2)
    np.testing.assert_array_equal(qpos[:, idx.qpos_adr], [stand.joint_pos[0]] * 2)
    np.testing.assert_array_equal(qvel[:, idx.qvel_adr], [stand.joint_vel[0]] * 2)


def test_uniform_starts_spread_over_the_clip_at_the_reference_pose(wave_env: TrackingEnv) -> None:
    env = wave_env
    starts = []
    for seed in range(6):
        env.reset(seed=seed)
        np.testing.assert_array_equal(env.ticks, env.start_ticks)
        starts.extend(env.ticks.tolist())
        # The robot starts exactly at the reference root pose of its tick (no reset noise) ...
        ref = env.reference.state(env.clip_ids, env.ticks)
        qpos = env.physics.get_qpos()
        np.testing.assert_array_equal(qpos[:, 0:3], ref.root_pos)
        np.testing.assert_array_equal(qpos[:, 3:7], ref.root_quat)
        np.testing.assert_array_equal(qpos[:, env.idx.qpos_adr], ref.joint_pos)
        # ... and its forward kinematics (the body sensors after set_state) match the clip's stored bodies.
        np.testing.assert_allclose(env.robot_state_now.body_pos, ref.body_pos, atol=1e-6)
        np.testing.assert_allclose(env.robot_state_now.com_pos, ref.com_pos, atol=1e-6)
    starts = np.array(starts)
    # 18 draws uniform over ticks 0…200 (round(u·4 s / 20 ms)): in range, many distinct, covering most of the clip.
    assert starts.min() >= 0 and starts.max() <= 200
    assert len(set(starts.tolist())) >= 12
    assert starts.max() - starts.min() >= 100


# -- 4. truncation at the clip's end + hold -------------------------------------------------------------------------


def test_truncation_at_last_row_plus_hold(clips: dict[str, MotionClip]) -> None:
    short = clips["stand"].slice(0, 31)  # 31 rows = 0.6 s at 50 fps
    # hold 0.2 s = 10 ticks: truncate when the tick reaches 30 + 10 = 40; an env started at tick s truncates on
    # step 40 − s. Driven by the reference actions (PD towards the next row), stand never fails in 0.8 s.
    env = TrackingEnv(
        TrackingEnvConfig(
            motions=("short",),
            num_envs=2,
            physics_backend="serial",
            start_mode="uniform",
            reset_noise=None,
            randomization=NO_DR,
            hold_after_end_s=0.2,
            seed=2,
        ),
        clips=[short],
        clip_names=["short"],
    )
    try:
        env.reset(seed=2)
        start = env.ticks.copy()
        assert start[0] != start[1], "pick a seed whose two starts differ"
        due = 40 - start  # step (1-based) on which each env must be truncated
        first_truncation = np.zeros(2, dtype=np.int64)
        for step in range(1, int(due.max()) + 1):
            result = env.step(reference_actions(env).astype(np.float32))
            assert not result.terminated.any(), f"step {step}: stand should not fail"
            for i in np.flatnonzero(result.truncated):
                if first_truncation[i] == 0:
                    first_truncation[i] = step
                    # ticks restart at a fresh start tick, the episode counter at 0
                    assert env.ticks[i] == env.start_ticks[i] and 0 <= env.ticks[i] <= 30
                    assert env.episode_steps[i] == 0
                    # the bootstrap obs is the pre-reset one: it differs from the post-reset critic obs and shows
                    # the held last row (30 of K = 31) with phase 30/31
                    final = result.final_critic_obs[i]
                    assert not np.array_equal(final, result.critic_obs[i])
                    np.testing.assert_array_equal(
                        final[slot(env, "motion_joint_pos")], short.joint_pos[30].astype(np.float32)
                    )
                    angle = 2.0 * math.pi * 30 / 31
                    np.testing.assert_allclose(final[slot(env, "phase")], [math.sin(angle), math.cos(angle)], atol=1e-6)
                    assert result.info["episode/length_s"] == pytest.approx(np.mean(due[result.truncated]) * 0.02)
                    assert result.info["episode/terminated_frac"] == 0.0
            for i in np.flatnonzero(~(result.truncated | result.terminated)):
                np.testing.assert_array_equal(result.final_critic_obs[i], result.critic_obs[i])
        np.testing.assert_array_equal(first_truncation, due)
    finally:
        env.close()


def test_max_episode_length_truncates(clips: dict[str, MotionClip]) -> None:
    env = make_env(clips, ("stand",), max_episode_s=0.1)  # 0.1 s / 0.02 s = 5 steps, far before the clip's end
    try:
        env.reset(seed=0)
        flags = [bool(env.step(reference_actions(env).astype(np.float32)).truncated[0]) for _ in range(5)]
        assert flags == [False, False, False, False, True]
        assert env.ticks[0] == 0 and env.episode_steps[0] == 0
    finally:
        env.close()


# -- 5. early terminations and auto-reset ---------------------------------------------------------------------------


def test_a_failing_env_terminates_with_its_reason_and_resets(
    stand_env: TrackingEnv, clips: dict[str, MotionClip]
) -> None:
    env, stand = stand_env, clips["stand"]
    env.reset(seed=0)
    for _ in range(3):
        env.step(reference_actions(env).astype(np.float32))
    np.testing.assert_array_equal(env.ticks, [3, 3])
    # Lift env 0 by 0.5 m: its torso then is 0.5 m above the reference torso (threshold 0.25 m), its feet too; it
    # falls only ≈ ½·g·(20 ms)² = 2 mm in the next step. Its root is 0.5 m off (< max_body_error 1 m).
    qpos, qvel = env.physics.get_qpos()[[0]].copy(), env.physics.get_qvel()[[0]].copy()
    qpos[0, env.idx.root_qpos_adr + 2] += 0.5
    lifted_z = float(qpos[0, env.idx.root_qpos_adr + 2])
    env.physics.set_state(np.array([0]), qpos, qvel)
    result = env.step(reference_actions(env).astype(np.float32))
    np.testing.assert_array_equal(result.terminated, [True, False])
    np.testing.assert_array_equal(result.truncated, [False, False])
    info = result.info
    # reasons are averaged over the envs that finished (env 0 alone)
    assert info["termination/anchor_z"] == 1.0
    assert info["termination/end_effector_z"] == 1.0
    assert info["termination/anchor_orientation"] == 0.0
    assert info["termination/body_error"] == 0.0
    assert info["termination/forbidden_contact"] == 0.0
    assert info["episode/terminated_frac"] == 1.0
    assert info["episode/length_s"] == pytest.approx(4 * 0.02)
    # env 0 is back at frame 0 on the ground, env 1 carries on
    np.testing.assert_array_equal(env.ticks, [0, 4])
    np.testing.assert_array_equal(env.episode_steps, [0, 4])
    np.testing.assert_array_equal(env.physics.get_qpos()[0, 0:3], stand.root_pos[0])
    np.testing.assert_array_equal(result.obs[0, slot(env, "last_action")], 0.0)
    # The bootstrap critic obs of env 0 is its lifted last state (root z a few mm below the lifted height after
    # 20 ms of fall), the post-reset one is back at stand's 0.757 m; env 1 did not finish, so both are the same.
    root_z = FRAME_DIM + 3
    assert lifted_z - 0.02 < result.final_critic_obs[0, root_z] < lifted_z
    assert result.critic_obs[0, root_z] == pytest.approx(stand.root_pos[0, 2], abs=1e-6)
    np.testing.assert_array_equal(result.final_critic_obs[1], result.critic_obs[1])
    # The failure counts in the bin where it happened: tick 4 → 0.08 s → bin 0 of the 1-s bins; one EMA step with
    # α = 0.001 on zeros gives 0.001·1.
    ema = env.start_sampler.failure_ema(0)
    assert ema[0] == pytest.approx(0.001) and np.all(ema[1:] == 0.0)


# -- 6. action latency ----------------------------------------------------------------------------------------------


def test_latency_one_applies_the_previous_action(clips: dict[str, MotionClip]) -> None:
    env = make_env(clips, ("stand",), randomization=_only(action_latency_steps=IntRange(1, 1)))
    try:
        env.reset(seed=0)
        np.testing.assert_array_equal(env.latency, [1, 1])
        spec, act_ids = env.action_spec, env.idx.actuator_ids
        actions = np.random.default_rng(1).uniform(-0.5, 0.5, (5, 2, NJ)).astype(np.float32)
        previous = np.zeros((2, NJ), dtype=np.float32)  # the history is zero right after a reset
        for a in actions:
            result = env.step(a)
            assert not (result.terminated.any() or result.truncated.any())
            # ctrl of step k = decode(a_{k−1}) = default + scale·a_{k−1}; step 0 → the default pose
            np.testing.assert_allclose(env.ctrl[:, act_ids], spec.decode(previous), rtol=0, atol=1e-12)
            # the observation's last_action is the policy's own latest action, as deploy feeds it back
            np.testing.assert_array_equal(result.obs[:, slot(env, "last_action")], a)
            previous = a
        np.testing.assert_allclose(env.ctrl[0, act_ids[0]], env.robot.default_pos[0] + spec.scale[0] * actions[3, 0, 0])
        # An env that resets forgets its pending action: make env 0 fail (lifted 0.5 m), then its first step after
        # the reset applies decode(0) = the default pose, while env 1 applies its previous action.
        qpos, qvel = env.physics.get_qpos()[[0]].copy(), env.physics.get_qvel()[[0]].copy()
        qpos[0, 2] += 0.5
        env.physics.set_state(np.array([0]), qpos, qvel)
        b, c = actions[0], actions[1]
        np.testing.assert_array_equal(env.step(b).terminated, [True, False])
        env.step(c)
        np.testing.assert_allclose(env.ctrl[0, act_ids], env.robot.default_pos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(env.ctrl[1, act_ids], spec.decode(b[1]), rtol=0, atol=1e-12)
    finally:
        env.close()


def test_without_latency_the_current_action_is_applied(stand_env: TrackingEnv) -> None:
    env = stand_env
    env.reset(seed=0)
    np.testing.assert_array_equal(env.latency, [0, 0])
    a = np.random.default_rng(2).uniform(-0.5, 0.5, (2, NJ)).astype(np.float32)
    env.step(a)
    np.testing.assert_allclose(env.ctrl[:, env.idx.actuator_ids], env.action_spec.decode(a), rtol=0, atol=1e-12)


# -- 7. encoder bias --------------------------------------------------------------------------------------------------


def test_encoder_bias_shifts_the_observed_joint_positions(clips: dict[str, MotionClip]) -> None:
    env = make_env(clips, ("stand",), randomization=_only(joint_offset=Range.symmetric(0.01)))
    try:
        obs, _ = env.reset(seed=0)
        off = env.joint_offsets.copy()
        assert off.shape == (2, NJ)
        assert np.all(np.abs(off) <= 0.01) and np.all(off != 0.0) and not np.array_equal(off[0], off[1])
        default = np.asarray(env.robot.default_pos)
        for _ in range(2):
            q = env.physics.get_qpos()[:, env.idx.qpos_adr]
            np.testing.assert_array_equal(obs[:, slot(env, "joint_pos_rel")], (q + off - default).astype(np.float32))
            np.testing.assert_array_equal(env.robot_state(1).q, q[1] + off[1])  # deploy's RobotState: biased too
            obs = env.step(np.zeros((2, NJ), dtype=np.float32)).obs
        # the bias is on the encoders only: the reference rows in the observation are untouched
        np.testing.assert_array_equal(
            obs[:, slot(env, "motion_joint_pos")], env.reference_now.joint_pos.astype(np.float32)
        )
    finally:
        env.close()


def test_observation_noise_stays_within_the_spec_half_widths(clips: dict[str, MotionClip]) -> None:
    env = make_env(clips, ("stand",), randomization=_only(obs_noise=True))
    try:
        obs, critic = env.reset(seed=0)
        result = env.step(np.zeros((2, NJ), dtype=np.float32))
        for actor, frame in ((obs, critic[:, :FRAME_DIM]), (result.obs, result.critic_obs[:, :FRAME_DIM])):
            diff = np.abs(actor.astype(np.float64) - frame)  # the critic's frame is the noise-free actor frame
            # U(−w, w) added in the term's raw units, then scaled: joint_vel 0.5 rad/s × 0.05 = 0.025
            bounds = {
                "motion_joint_pos": 0.0,
                "motion_joint_vel": 0.0,
                "motion_anchor_ori_b": 0.05,
                "base_ang_vel": 0.2,
                "projected_gravity": 0.05,
                "joint_pos_rel": 0.01,
                "joint_vel": 0.025,
                "last_action": 0.0,
                "phase": 0.0,
            }
            for term, w in bounds.items():
                d = diff[:, slot(env, term)]
                assert d.max() <= w + 1e-6, term
                if w > 0.0:
                    assert d.max() > 0.3 * w, f"{term}: no noise applied"  # max of ≥ 6 draws: P(< 0.3·w) = 0.3⁶
    finally:
        env.close()


# -- 8. pushes --------------------------------------------------------------------------------------------------------


def test_pushes_change_the_root_velocity_of_envs_due(clips: dict[str, MotionClip]) -> None:
    # Constant push: +0.3 m/s along world x and +0.5 rad/s about world x, every 0.01 s (so due after every step).
    zero = Range(0.0, 0.0)
    push = PushConfig(
        interval_s=Range(0.01, 0.01),
        lin_vel=(Range(0.3, 0.3), zero, zero),
        ang_vel=(Range(0.5, 0.5), zero, zero),
    )
    pushed = make_env(clips, ("stand",), randomization=_only(push=push), seed=5)
    calm = make_env(clips, ("stand",), randomization=_only(push=None), seed=5)
    try:
        h = math.sqrt(0.5)
        for env in (pushed, calm):
            env.reset()
            # Yaw both robots by +90° (stand's pelvis is upright and unrotated, which would hide a frame mix-up):
            # R maps body y → world −x and body −y → world x, so Rᵀ·(a, 0, 0) = (0, −a, 0).
            qpos = env.physics.get_qpos().copy()
            qpos[:, 3:7] = [h, 0.0, 0.0, h]
            env.physics.set_state(np.arange(2), qpos, env.physics.get_qvel().copy())
        pushed.push_schedule.next_push_s[1] = np.inf  # env 1 is never due
        act = np.zeros((2, NJ), dtype=np.float32)
        rp, rc = pushed.step(act), calm.step(act)
        assert not (rp.terminated.any() or rp.truncated.any())
        dq = pushed.physics.get_qvel()[:, 0:6] - calm.physics.get_qvel()[:, 0:6]
        quat = pushed.physics.get_qpos()[:1, 3:7]
        # env 0: linear +0.3 m/s along world x (MuJoCo keeps it in the world frame) ...
        np.testing.assert_allclose(dq[0, 0:3], [0.3, 0.0, 0.0], rtol=0, atol=1e-12)
        # ... angular in the pelvis frame: Rᵀ·(0.5, 0, 0) ≈ (0, −0.5, 0) for the (still nearly) 90°-yawed pelvis
        body_ang = quat_apply_inverse(quat, np.array([[0.5, 0.0, 0.0]]))[0]
        np.testing.assert_allclose(dq[0, 3:6], body_ang, rtol=0, atol=1e-12)
        np.testing.assert_allclose(body_ang, [0.0, -0.5, 0.0], atol=0.02)
        np.testing.assert_array_equal(dq[1], 0.0)  # not due: untouched
        # The reward of this step was computed before the push; the observation already shows it: the gyro
        # (pelvis frame) and the critic's pelvis-frame linear velocity, Rᵀ·(0.3, 0, 0) ≈ (0, −0.3, 0).
        np.testing.assert_array_equal(rp.reward, rc.reward)
        gyro = slot(pushed, "base_ang_vel")
        np.testing.assert_allclose(rp.obs[0, gyro] - rc.obs[0, gyro], body_ang, atol=1e-5)
        lin_b = slice(FRAME_DIM, FRAME_DIM + 3)
        expected = quat_apply_inverse(quat, np.array([[0.3, 0.0, 0.0]]))[0]
        np.testing.assert_allclose(expected, [0.0, -0.3, 0.0], atol=0.02)
        np.testing.assert_allclose(rp.critic_obs[0, lin_b] - rc.critic_obs[0, lin_b], expected, atol=1e-5)
        np.testing.assert_array_equal(rp.obs[1], rc.obs[1])
        # Rescheduled: env 0's next push is one interval after the push time, 0.02 s + 0.01 s.
        assert pushed.push_schedule.next_push_s[0] == pytest.approx(0.03)
    finally:
        pushed.close()
        calm.close()


# -- 9. multi-clip ----------------------------------------------------------------------------------------------------


def test_clip_weights_one_zero_run_only_the_first_clip(clips: dict[str, MotionClip]) -> None:
    env = make_env(clips, ("stand", "squat"), num_envs=4, start_mode="uniform", motion_weights=(1.0, 0.0))
    try:
        for seed in range(4):
            env.reset(seed=seed)
            np.testing.assert_array_equal(env.clip_ids, 0)
            assert env.ticks.max() <= 150  # stand's rows, not squat's 201
        assert env.obs_dim == FRAME_DIM  # skill_input off: no one-hot
    finally:
        env.close()


def test_composite_reward_is_the_max_over_clips(clips: dict[str, MotionClip]) -> None:
    kw = {"num_envs": 2, "start_mode": "uniform", "motion_weights": (1.0, 0.0), "seed": 3}
    single = make_env(clips, ("stand", "squat"), **kw)
    composite = make_env(clips, ("stand", "squat"), composite_reward=True, **kw)
    try:
        single.reset()
        composite.reset()
        # Every env runs stand (weights 1, 0), but put the robots into the squat's pose at their tick and drive
        # them along the squat: the squat reference then scores higher than the stand one the envs are told to track.
        squat = np.ones(2, dtype=np.int64)
        for env in (single, composite):
            m, idx = env.base_model, env.idx
            qpos, qvel = env.reference.qpos_qvel(
                squat, env.ticks, m.nq, m.nv, idx.root_qpos_adr, idx.root_qvel_adr, idx.qpos_adr, idx.qvel_adr, m.qpos0
            )
            env.physics.set_state(np.arange(2), qpos, qvel)
        spec = composite.action_spec
        gained = 0.0
        for _ in range(6):
            nxt = composite.reference.state(squat, composite.ticks + 1).joint_pos
            a = ((nxt - np.asarray(spec.offset)) / np.asarray(spec.scale)).astype(np.float32)
            rs, rc = single.step(a), composite.step(a)  # the reward does not feed back: same states
            np.testing.assert_array_equal(single.physics.get_qpos(), composite.physics.get_qpos())
            assert np.all(rc.reward >= rs.reward)
            # r = r_I − penalties, so r_composite − r_single = max(r_stand, r_squat) − r_stand, per env
            rob, ticks = composite.robot_state_now, composite.ticks
            per_clip = []
            for c in range(2):
                ref = composite.reference.state(np.full(2, c), ticks)
                per_clip.append(imitation_reward("deepmimic", ref, rob, composite.bodies, composite.cfg.deepmimic)[0])
            expected = np.maximum(per_clip[0], per_clip[1]) - per_clip[0]
            np.testing.assert_allclose(rc.reward - rs.reward, expected, atol=1e-6)
            gained = max(gained, float(np.max(expected)))
            if rc.terminated.any() or rc.truncated.any():
                break
        assert gained > 0.1, "the squat reference should score higher somewhere, else the test shows nothing"
    finally:
        single.close()
        composite.close()


def test_skill_input_appends_the_clip_one_hot(clips: dict[str, MotionClip]) -> None:
    env = make_env(clips, ("stand", "squat"), num_envs=4, start_mode="uniform", skill_input=True, seed=0)
    try:
        assert env.obs_dim == FRAME_DIM + 2 == 161
        assert env.critic_obs_dim == CRITIC_DIM + 2 == 249
        obs, critic = env.reset(seed=1)
        assert obs.shape == (4, 161) and critic.shape == (4, 249)
        assert set(env.clip_ids.tolist()) == {0, 1}, "pick a seed that draws both clips"
        onehot = np.eye(2, dtype=np.float32)[env.clip_ids]
        np.testing.assert_array_equal(obs[:, FRAME_DIM:], onehot)
        np.testing.assert_array_equal(critic[:, FRAME_DIM : FRAME_DIM + 2], onehot)  # right after the frame
        result = env.step(np.zeros((4, NJ), dtype=np.float32))
        np.testing.assert_array_equal(result.obs[:, FRAME_DIM:], np.eye(2, dtype=np.float32)[env.clip_ids])
        with pytest.raises(NotImplementedError, match="skill"):
            env.policy_spec()
    finally:
        env.close()


def test_single_clip_env_exports_its_obs_spec(stand_env: TrackingEnv) -> None:
    spec = stand_env.policy_spec()
    assert spec.obs == stand_env.obs_spec
    assert spec.control_dt == 0.02 and spec.physics_dt == 0.005
    assert spec.action.num_actions == NJ


# -- 10. the task-reward hook -----------------------------------------------------------------------------------------


def test_task_reward_is_added_with_its_weight(clips: dict[str, MotionClip]) -> None:
    calls: list[int] = []

    def root_height(env: TrackingEnv) -> np.ndarray:  # r_G: the pelvis height, m
        calls.append(int(env.episode_steps[0]))
        return env.robot_state_now.root_pos[:, 2]

    with_task = make_env(clips, ("stand",), task_reward=root_height, task_weight=0.5)
    without = make_env(clips, ("stand",), task_reward=root_height, task_weight=0.0)
    try:
        with_task.reset()
        without.reset()
        a = np.zeros((2, NJ), dtype=np.float32)
        for _ in range(3):
            rw, r0 = with_task.step(a), without.step(a)
            z = with_task.robot_state_now.root_pos[:, 2]  # ≈ 0.757 m (stand's pelvis height)
            np.testing.assert_allclose(rw.reward - r0.reward, 0.5 * z, atol=1e-6)
            assert rw.info["reward/task"] == pytest.approx(float(np.mean(z)))
            assert "reward/task" not in r0.info
        assert calls == [1, 2, 3]  # once per step, after the physics step; never for weight 0
        assert 0.7 < z[0] < 0.8
    finally:
        with_task.close()
        without.close()
