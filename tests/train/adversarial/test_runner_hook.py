"""The reward hook in OnPolicyRunner on a toy env: a short AMP run in which the discriminator separates the data
from the policy and the style reward rises, the disc/ figures in metrics.jsonl, and the discriminator in the
checkpoint (saved, restored on resume, refused when it does not match)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from adversarial_toy_env import PointMassEnv, features, standing_data

from g1stack.train.adversarial.add import ADDReward
from g1stack.train.adversarial.amp import AMPReward
from g1stack.train.adversarial.config import ADDConfig, AMPConfig, DiscriminatorConfig
from g1stack.train.adversarial.dataset import ArrayTransitions
from g1stack.train.adversarial.discriminator import amp_style_reward
from g1stack.train.adversarial.protocol import EnvObserver
from g1stack.train.ppo.checkpoint import CheckpointError, latest_checkpoint, load_checkpoint
from g1stack.train.ppo.networks import PolicyConfig
from g1stack.train.ppo.ppo import PPOConfig
from g1stack.train.ppo.runner import OnPolicyRunner, RunnerConfig

POLICY = PolicyConfig(actor_hidden=(32, 32), critic_hidden=(32, 32), noise_std=0.5)
PPO = PPOConfig(num_steps_per_env=16, num_learning_epochs=4, num_mini_batches=2, learning_rate=3e-3)
DISC = DiscriminatorConfig(hidden=(32, 32), learning_rate=3e-3, weight_decay=0.0, batch_size=256, epochs=4.0)


def _amp_setup(style_weight: float = 1.0) -> tuple[PointMassEnv, AMPReward]:
    env = PointMassEnv(32)
    # w_gp 1 instead of the notes' 10: the penalty's cost of a slope is fixed while the distances between data and
    # policy samples shrink with the input dimension, and on this 2-D toy w_gp 10 keeps D within ±0.1 of 0.
    cfg = AMPConfig(discriminator=DISC, style_weight=style_weight, grad_penalty_weight=1.0)
    hook = AMPReward(cfg, features, ArrayTransitions(standing_data()))
    env.task_reward = EnvObserver(hook)  # the pre-reset capture, as training.build_reward_hook seats it
    return env, hook


def _runner(env: PointMassEnv, hook: object, run_dir: Path, iterations: int, **kwargs: object) -> OnPolicyRunner:
    cfg = RunnerConfig(seed=0, num_iterations=iterations, save_interval=iterations)
    return OnPolicyRunner(env, POLICY, PPO, cfg, run_dir, tensorboard=False, reward_hook=hook, **kwargs)  # type: ignore[arg-type]


def test_short_amp_run_separates_data_from_policy_and_the_style_reward_rises(tmp_path: Path) -> None:
    env, hook = _amp_setup()
    rows = _runner(env, hook, tmp_path, iterations=12).learn(progress=False)
    # The data stands still near 0; the policy starts anywhere in U(−2, 2) with σ 0.5 action noise. The only reward
    # is the style reward (w_S = 1), so the mean step reward IS it.
    assert rows[0]["mean_reward"] == pytest.approx(rows[0]["disc/reward"], rel=1e-5)
    assert rows[-1]["disc/d_data"] > rows[-1]["disc/d_policy"]  # the discriminator tells data from policy
    # As D learns, the style reward of the (still random) policy first drops, then rises as PPO learns to hold x
    # still near 0 (seen here: 0.59 → 0.52 → 0.73).
    curve = [row["disc/reward"] for row in rows]
    assert np.mean(curve[-3:]) > min(curve[:3]) + 0.1
    # Under the final discriminator: data scores above the first iteration's transitions (the oldest in the replay
    # buffer, which holds all 12 × 512), and the last iteration's score well above the first's (seen: 0.39 → 0.72).
    per_iteration = 32 * PPO.num_steps_per_env
    data = torch.tensor(standing_data(), dtype=torch.float32)
    with torch.no_grad():
        d_data, d_first = hook.discriminator(data), hook.discriminator(hook.replay.data[:per_iteration])
        r_last = amp_style_reward(hook.discriminator(hook.replay.latest(per_iteration))).mean().item()
    r_data, r_first = amp_style_reward(d_data).mean().item(), amp_style_reward(d_first).mean().item()
    assert d_data.mean().item() > d_first.mean().item() + 0.5
    assert r_data > r_first and r_last > r_first + 0.2
    # The disc/ figures are logged.
    logged = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert {"disc/d_data", "disc/d_policy", "disc/grad_penalty", "disc/reward", "disc/loss"} <= logged[-1].keys()


def test_the_discriminator_is_saved_and_restored_with_the_run(tmp_path: Path) -> None:
    env, hook = _amp_setup()
    runner = _runner(env, hook, tmp_path, iterations=2)
    runner.learn(progress=False)
    path = latest_checkpoint(tmp_path)
    assert path is not None
    saved = load_checkpoint(path)["reward_hook"]
    assert saved["name"] == "amp" and saved["updates"] == hook.updates > 0
    env2, hook2 = _amp_setup()
    resumed = _runner(env2, hook2, tmp_path, iterations=3, resume=True)
    assert resumed.resumed_from == path
    for key, value in hook.discriminator.state_dict().items():
        assert torch.equal(hook2.discriminator.state_dict()[key], value), key
    assert hook2.updates == hook.updates
    resumed.learn(progress=False)  # continues: the hook is reset with the fresh episodes
    assert hook2.updates > hook.updates


def test_resuming_with_another_or_no_discriminator_is_refused(tmp_path: Path) -> None:
    env, hook = _amp_setup()
    _runner(env, hook, tmp_path, iterations=1).learn(progress=False)
    add = ADDReward(ADDConfig(discriminator=DISC), features, 1)
    with pytest.raises(CheckpointError, match="no add discriminator"):
        _runner(PointMassEnv(32), add, tmp_path, iterations=2, resume=True)


def test_a_run_without_a_hook_has_no_disc_figures(tmp_path: Path) -> None:
    rows = _runner(PointMassEnv(8), None, tmp_path, iterations=1).learn(progress=False)
    assert not any(key.startswith("disc/") for key in rows[0])
    assert load_checkpoint(latest_checkpoint(tmp_path))["reward_hook"] is None  # type: ignore[arg-type]
