"""TrackingEnv with ``start_mode: psi``: slot 0 holds the reference states, episodes feed the buffer with states the
robot visited, resets restore buffer states exactly (reference and simulated), and the buffer survives a runner
checkpoint and resume.

Speed: one 4-env stand env on the serial backend (~2 s to build the model), 1-s episodes, 300 zero-action steps.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.psi import PSIConfig
from g1stack.train.env.randomization import DomainRandomizationConfig
from g1stack.train.env.start_states import ResetNoiseConfig
from g1stack.train.env.tracking_env import TrackingEnv, load_clips
from g1stack.train.ppo.checkpoint import CheckpointError
from g1stack.train.ppo.networks import PolicyConfig
from g1stack.train.ppo.ppo import PPOConfig
from g1stack.train.ppo.runner import OnPolicyRunner, RunnerConfig

STEPS = 300  # 6 s of policy time: ~6 episodes of 1 s per env
PSI = PSIConfig(horizon_s=2.0, min_rollout_s=0.2, margin_s=0.1, frame0_prob=0.0)


def _env(**overrides: object) -> TrackingEnv:
    clips, names = load_clips(["stand"])
    values: dict[str, object] = {
        "motions": ("stand",),
        "num_envs": 4,
        "physics_backend": "serial",
        "num_threads": 1,
        "start_mode": "psi",
        "psi": PSI,
        "reset_noise": None,
        "randomization": DomainRandomizationConfig.none(),
        "max_episode_s": 1.0,
        "seed": 0,
    }
    values.update(overrides)
    return TrackingEnv(TrackingEnvConfig(**values), clips=clips, clip_names=names)  # type: ignore[arg-type]


def _state(env: TrackingEnv) -> np.ndarray:
    """(qpos, qvel) of every env now. Shape: (N, nq + nv)."""
    return np.concatenate([env.physics.get_qpos(), env.physics.get_qvel()], axis=1)


@pytest.fixture(scope="module")
def ran() -> Iterator[tuple[TrackingEnv, dict[int, list[np.ndarray]], list[tuple[int, int]]]]:
    """The env after STEPS zero-action steps; every state seen per frame; (env, slot) of every reset checked."""
    env = _env()
    env.reset()
    seen: dict[int, list[np.ndarray]] = {}
    resets: list[tuple[int, int]] = []
    zero = np.zeros((env.num_envs, env.num_actions))

    def check_reset(i: int) -> None:
        # the physics holds exactly the buffer state of the env's (clip, start frame, slot)
        slot = int(env._psi_slots[i])
        want = env.psi.states[env.clip_ids[i], env.start_ticks[i], slot]
        np.testing.assert_array_equal(_state(env)[i], want)
        resets.append((i, slot))

    for i in range(env.num_envs):
        check_reset(i)
    for _ in range(STEPS):
        result = env.step(zero)
        now = _state(env)
        for i in np.flatnonzero(result.terminated | result.truncated):
            check_reset(i)
        for i in np.flatnonzero(~(result.terminated | result.truncated)):
            seen.setdefault(int(env.ticks[i]), []).append(now[i].copy())
    yield env, seen, resets
    env.close()


def test_slot_zero_is_the_reference_state_of_each_frame(ran) -> None:
    env, _, _ = ran
    base, idx = env.base_model, env.idx
    ticks = np.array([0, 40, env.reference.num_ticks[0] - 1])
    qpos, qvel = env.reference.qpos_qvel(
        np.zeros(3, np.int64), ticks, base.nq, base.nv, idx.root_qpos_adr, idx.root_qvel_adr, idx.qpos_adr,
        idx.qvel_adr, base.qpos0,
    )  # fmt: skip
    np.testing.assert_array_equal(env.psi.states[0, ticks, 0], np.concatenate([qpos, qvel], axis=1))
    assert env.psi.states.shape == (1, env.reference.num_ticks[0], 3, base.nq + base.nv)
    assert env.psi.scores[0, :, 0].tolist() == [1.0] * env.reference.num_ticks[0]


def test_episodes_fill_the_buffer_with_visited_states_and_resets_draw_them(ran) -> None:
    env, seen, resets = ran
    assert env.psi.num_updates > 0
    filled = np.argwhere(env.psi.scores[0, :, 1:] > 0.0)
    assert filled.size and env.psi.filled_fraction() > 0.05
    # every stored simulated state is a state an env really had at that frame
    for frame, slot in filled:
        stored = env.psi.states[0, frame, 1 + slot]
        assert any(np.array_equal(stored, s) for s in seen[int(frame)]), (frame, slot)
        assert not np.array_equal(stored, env.psi.states[0, frame, 0])  # physical, not the mocap frame
    # the first resets start from the reference (nothing else yet); later ones from simulated states too
    assert all(slot == 0 for _, slot in resets[: env.num_envs])
    assert any(slot > 0 for _, slot in resets), resets


def test_psi_complementing_adaptive_sampling_with_noise_on_reference_starts_only() -> None:
    psi = PSIConfig(horizon_s=1.0, min_rollout_s=0.2, margin_s=0.1, frame0_prob=0.0, frames="adaptive")
    env = _env(psi=psi, reset_noise=ResetNoiseConfig(), max_episode_s=0.6, num_envs=3)
    try:
        env.reset()
        assert env.start_sampler.mode == "adaptive"
        zero = np.zeros((env.num_envs, env.num_actions))
        slots = []
        for _ in range(150):
            result = env.step(zero)
            for i in np.flatnonzero(result.terminated | result.truncated):
                slot = int(env._psi_slots[i])
                stored = env.psi.states[env.clip_ids[i], env.start_ticks[i], slot]
                # a simulated start is restored exactly; a reference start carries the reset noise
                assert np.array_equal(_state(env)[i], stored) == (slot > 0), slot
                slots.append(slot)
        assert 0 in slots and any(s > 0 for s in slots), slots
    finally:
        env.close()


def test_the_buffer_survives_a_checkpoint_and_resume(ran, tmp_path: Path) -> None:
    env, _, _ = ran
    tiny = PolicyConfig(actor_hidden=(16, 16), critic_hidden=(16, 16))
    ppo = PPOConfig(num_steps_per_env=4, num_learning_epochs=1, num_mini_batches=1)
    runner = OnPolicyRunner(env, tiny, ppo, RunnerConfig(seed=0, num_iterations=1), tmp_path, tensorboard=False)
    runner.save()
    runner.close()
    fresh = _env()
    try:
        assert fresh.psi.filled_fraction() == 0.0
        again = OnPolicyRunner.resume(fresh, tmp_path, tensorboard=False)
        again.close()
        np.testing.assert_array_equal(fresh.psi.scores, env.psi.scores)
        np.testing.assert_array_equal(fresh.psi.states, env.psi.states)
        assert fresh.psi.num_updates == env.psi.num_updates
        # a checkpoint without a PSI buffer cannot resume a PSI env silently with an empty one
        plain = OnPolicyRunner(_PlainEnv(env), tiny, ppo, RunnerConfig(seed=0), tmp_path / "plain", tensorboard=False)
        plain.save()
        plain.close()
        with pytest.raises(CheckpointError, match="holds no PSI buffer"):
            OnPolicyRunner.resume(fresh, tmp_path / "plain", tensorboard=False)
    finally:
        fresh.close()


class _PlainEnv:
    """The same env seen without its state_dict (a run whose env keeps no state)."""

    def __init__(self, env: TrackingEnv) -> None:
        self._env = env
        self.num_envs, self.num_actions = env.num_envs, env.num_actions
        self.obs_dim, self.critic_obs_dim = env.obs_dim, env.critic_obs_dim

    def reset(self, seed: int | None = None):
        return self._env.reset(seed)

    def step(self, actions):
        return self._env.step(actions)
