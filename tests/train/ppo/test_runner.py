"""OnPolicyRunner: learns the toy task, is reproducible, logs and checkpoints, bootstraps time-outs, resumes."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from ppo_toy_env import PointMassEnv

from g1stack.contract.errors import G1StackError
from g1stack.train.ppo.checkpoint import CheckpointError, latest_checkpoint, load_checkpoint
from g1stack.train.ppo.networks import PolicyConfig
from g1stack.train.ppo.ppo import PPOConfig
from g1stack.train.ppo.runner import OnPolicyRunner, RunnerConfig, policy_from_checkpoint
from g1stack.train.ppo.vec_env import StepResult

HERE = Path(__file__).resolve().parent
TINY = PolicyConfig(actor_hidden=(16, 16), critic_hidden=(16, 16))
FAST = PPOConfig(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2)


def _runner(run_dir: Path, seed: int = 0, envs: int = 16, **kwargs: Any) -> OnPolicyRunner:
    runner_cfg = RunnerConfig(seed=seed, num_iterations=4, save_interval=2)
    return OnPolicyRunner(PointMassEnv(envs), TINY, FAST, runner_cfg, run_dir, tensorboard=False, **kwargs)


def _rows(run_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _params(runner: OnPolicyRunner) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in runner.policy.state_dict().items()}


def _assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


@pytest.mark.slow
def test_learns_to_hold_the_point_mass_at_zero(tmp_path: Path) -> None:
    policy_cfg = PolicyConfig(actor_hidden=(64, 64), critic_hidden=(64, 64))
    runner_cfg = RunnerConfig(seed=0, num_iterations=20, save_interval=100)
    runner = OnPolicyRunner(PointMassEnv(64), policy_cfg, PPOConfig(), runner_cfg, tmp_path, tensorboard=False)
    rows = runner.learn(progress=False)
    rewards = [row["mean_reward"] for row in rows]
    # a near-zero random walk from x0 ~ U(-2, 2) scores about -E[x²] ≈ -1.4 per step; steering to 0 in at most
    # 4 steps (0.5 m per step) and holding it scores about -0.1
    assert rewards[0] < -1.0
    assert np.mean(rewards[-3:]) > -0.3
    assert len(rows) == 20 and runner.env_steps == 20 * 24 * 64


def test_same_seed_same_parameters_after_two_iterations(tmp_path: Path) -> None:
    a, b, c = _runner(tmp_path / "a", seed=5), _runner(tmp_path / "b", seed=5), _runner(tmp_path / "c", seed=6)
    rows_a, rows_b = a.learn(2, progress=False), b.learn(2, progress=False)
    c.learn(2, progress=False)
    _assert_same(_params(a), _params(b))
    assert [r["mean_reward"] for r in rows_a] == [r["mean_reward"] for r in rows_b]
    assert not torch.equal(a.policy.actor[0].weight, c.policy.actor[0].weight)


def test_metrics_checkpoints_and_callbacks(tmp_path: Path) -> None:
    runner = _runner(tmp_path, extra_payload={"contract": {"joint_names": ["a", "b"]}})
    seen: list[tuple[int, float]] = []
    runner.iteration_callbacks.append(lambda it, row: seen.append((it, row["mean_reward"])))
    returned = runner.learn(5, progress=False)  # save_interval 2: checkpoints after 2, 4 and the last, 5
    assert [it for it, _ in seen] == [1, 2, 3, 4, 5]
    rows = _rows(tmp_path)
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4, 5]
    assert [r["env_steps"] for r in rows] == [8 * 16 * i for i in range(1, 6)]  # T·N per iteration
    assert rows[-1]["mean_reward"] == pytest.approx(returned[-1]["mean_reward"]) == pytest.approx(seen[-1][1])
    expected_keys = [
        "wall_time",
        "elapsed_s",
        "collection_s",
        "learn_s",
        "fps",
        "episode_return",
        "episode_length",
        "episodes",
        "env/abs_x",
        "ppo/kl",
        "ppo/value_loss",
        "ppo/surrogate_loss",
        "ppo/entropy",
        "ppo/clip_fraction",
        "ppo/learning_rate",
    ]
    assert set(expected_keys) <= set(rows[0]), set(expected_keys) - set(rows[0])
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["ckpt_000002.pt", "ckpt_000004.pt", "ckpt_000005.pt"]
    payload = load_checkpoint(tmp_path / "checkpoints" / "ckpt_000005.pt")  # weights_only: plain data only
    assert payload["iteration"] == 5 and payload["env_steps"] == 5 * 8 * 16
    assert payload["config"]["policy"] == dataclasses.asdict(TINY)
    assert payload["config"]["ppo"] == dataclasses.asdict(FAST)
    assert payload["config"]["runner"]["save_interval"] == 2
    assert payload["extra"] == {"contract": {"joint_names": ["a", "b"]}}
    assert payload["dims"] == {"obs_dim": 1, "critic_obs_dim": 2, "num_actions": 1}
    assert set(payload["rng"]) >= {"torch", "numpy", "shuffle"}
    assert payload["normalizers"]["actor"]["count"].item() == 5 * 8 * 16  # every collected obs was merged
    _assert_same(payload["model"], _params(runner))
    # the exportable policy rebuilt from the file acts like the trained one on raw observations
    exported = policy_from_checkpoint(tmp_path / "checkpoints" / "ckpt_000005.pt").inference_policy()
    raw = torch.linspace(-3.0, 3.0, 7)[:, None]
    torch.testing.assert_close(exported(raw), runner.policy.act_inference(raw), rtol=1e-5, atol=1e-6)
    with pytest.raises(CheckpointError, match="not a runner checkpoint"):
        policy_from_checkpoint({"model": {}})
    assert runner.learn(5, progress=False) == []  # the total is reached: nothing more to do


def test_resume_restores_the_state_and_continues_reproducibly(tmp_path: Path) -> None:
    first = _runner(tmp_path / "run")
    first.learn(3, progress=False)  # checkpoints 2 and 3
    saved = load_checkpoint(tmp_path / "run" / "checkpoints" / "ckpt_000003.pt")
    shutil.copytree(tmp_path / "run", tmp_path / "copy")

    resumed = _runner(tmp_path / "run", resume=True)
    assert resumed.resumed_from == tmp_path / "run" / "checkpoints" / "ckpt_000003.pt"
    assert (resumed.iteration, resumed.env_steps) == (3, 3 * 8 * 16)
    _assert_same(_params(resumed), saved["model"])
    assert resumed.ppo.learning_rate == saved["learning_rate"] == first.ppo.learning_rate
    rows = resumed.learn(6, progress=False)
    assert [r["iteration"] for r in rows] == [4, 5, 6]
    assert [r["iteration"] for r in _rows(tmp_path / "run")] == [1, 2, 3, 4, 5, 6]

    # the same checkpoint resumed again (configs read back from it) continues identically: RNG states restored
    again = OnPolicyRunner.resume(PointMassEnv(16), tmp_path / "copy", tensorboard=False)
    assert again.runner_cfg == RunnerConfig(seed=0, num_iterations=4, save_interval=2)
    assert again.extra_payload is None
    again.learn(6, progress=False)
    _assert_same(_params(again), _params(resumed))


def test_resume_without_checkpoint_starts_fresh_and_mismatches_are_refused(tmp_path: Path) -> None:
    fresh = _runner(tmp_path, resume=True)
    assert fresh.resumed_from is None and fresh.iteration == 0
    with pytest.raises(CheckpointError, match="no checkpoint"):
        OnPolicyRunner.resume(PointMassEnv(16), tmp_path / "empty", tensorboard=False)
    fresh.learn(2, progress=False)
    other = dataclasses.replace(TINY, actor_hidden=(8,))
    with pytest.raises(CheckpointError, match="policy config"):
        OnPolicyRunner(PointMassEnv(16), other, FAST, RunnerConfig(), tmp_path, resume=True, tensorboard=False)


def test_resume_cuts_metrics_back_to_the_checkpoint(tmp_path: Path) -> None:
    _runner(tmp_path).learn(2, progress=False)
    with open(tmp_path / "metrics.jsonl", "a") as f:  # rows written after the checkpoint, then a torn line (kill)
        f.write(json.dumps({"iteration": 3}) + "\n" + json.dumps({"iteration": 4}) + "\n" + '{"iterat')
    resumed = _runner(tmp_path, resume=True)
    assert [r["iteration"] for r in _rows(tmp_path)] == [1, 2]
    resumed.learn(3, progress=False)
    assert [r["iteration"] for r in _rows(tmp_path)] == [1, 2, 3]


class ScriptedEnv:
    """3 envs; step k gives reward k+1 and obs k+1. At step 1: env 0 times out (final critic obs 10, and the next
    obs is 10 too), env 1 fails, env 2 is both (failure wins). info {"k": k}."""

    num_envs, obs_dim, critic_obs_dim, num_actions = 3, 1, 1, 1

    def __init__(self) -> None:
        self.k = 0

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        self.k = 0
        zeros = np.zeros((3, 1), dtype=np.float32)
        return zeros, zeros.copy()

    def step(self, actions: np.ndarray) -> StepResult:
        k = self.k
        self.k += 1
        obs = np.full((3, 1), k + 1, dtype=np.float32)
        if k == 1:
            obs[0] = 10.0  # so V(10) also appears as the stored value of the next step
        ended = np.array([k == 1, k == 1, k == 1])
        return StepResult(
            obs=obs,
            critic_obs=obs.copy(),
            reward=np.full(3, k + 1, dtype=np.float32),
            terminated=ended & np.array([False, True, True]),
            truncated=ended & np.array([True, False, True]),
            final_critic_obs=np.array([[10.0], [20.0], [30.0]], dtype=np.float32),
            info={"k": float(k)},
        )


def test_time_outs_are_bootstrapped_failures_are_not_and_episode_stats(tmp_path: Path) -> None:
    policy_cfg = dataclasses.replace(TINY, normalize_obs=False)  # V of a given obs fixed during the rollout
    ppo_cfg = dataclasses.replace(FAST, num_steps_per_env=3)
    runner = OnPolicyRunner(ScriptedEnv(), policy_cfg, ppo_cfg, RunnerConfig(), tmp_path, tensorboard=False)
    (row,) = runner.learn(1, progress=False)
    s = runner.storage
    assert s.dones.tolist() == [[False] * 3, [True] * 3, [False] * 3]
    # env 0 timed out at step 1: bootstrap = V(final critic obs 10) = the value stored for obs 10 at step 2
    assert s.bootstrap[1, 0].item() == s.values[2, 0].item() != 0.0
    assert s.bootstrap[1, 1:].tolist() == [0.0, 0.0]  # failure, and failure + time-out: no bootstrap
    assert s.bootstrap[0].tolist() == s.bootstrap[2].tolist() == [0.0] * 3
    # rewards 1, 2, 3 per env: mean 2; each env finished one episode of 2 steps with return 1 + 2 = 3
    assert row["mean_reward"] == pytest.approx(2.0)
    assert (row["episodes"], row["episode_return"], row["episode_length"]) == (3, 3.0, 2.0)
    assert row["env/k"] == pytest.approx(1.0)  # (0 + 1 + 2) / 3


class BrokenEnv(PointMassEnv):
    def __init__(self, mode: str) -> None:
        super().__init__(4)
        self.mode = mode

    def step(self, actions: np.ndarray) -> StepResult:
        result = super().step(actions)
        if self.mode == "nan":
            result.reward[2] = np.nan
        else:
            result.obs = np.zeros((4, 3), dtype=np.float32)
        return result


@pytest.mark.parametrize(("mode", "message"), [("nan", "rewards contains NaN"), ("shape", r"obs of shape \(4, 3\)")])
def test_bad_env_output_fails_loudly(tmp_path: Path, mode: str, message: str) -> None:
    runner = OnPolicyRunner(BrokenEnv(mode), TINY, FAST, RunnerConfig(), tmp_path, tensorboard=False)
    with pytest.raises(G1StackError, match=message):
        runner.learn(1, progress=False)


def test_step_result_checks_shapes() -> None:
    obs = np.zeros((2, 1), dtype=np.float32)
    flags = np.zeros(2, dtype=bool)
    with pytest.raises(ValueError, match="terminated"):
        StepResult(obs, obs, np.zeros(2, np.float32), np.zeros(2), flags, obs)
    with pytest.raises(ValueError, match="final_critic_obs"):
        StepResult(obs, obs, np.zeros(2, np.float32), flags, flags, np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="obs"):
        StepResult(np.zeros((3, 1), np.float32), obs, np.zeros(2, np.float32), flags, flags, obs)


def test_tensorboard_threads_and_progress_bar(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    cfg = RunnerConfig(torch_threads=1, num_iterations=2)
    runner = OnPolicyRunner(PointMassEnv(8), TINY, FAST, cfg, tmp_path, tensorboard=True)
    assert calls == [1]
    runner.learn(progress=True)
    runner.close()
    events = list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert len(events) == 1 and events[0].stat().st_size > 0


def test_tensorboard_curves_do_not_double_after_a_resume(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = RunnerConfig(num_iterations=3, save_interval=2)
    OnPolicyRunner(PointMassEnv(8), TINY, FAST, cfg, tmp_path).learn(progress=False)  # checkpoints 2 and 3
    (tmp_path / "checkpoints" / "ckpt_000003.pt").unlink()  # as if killed after logging iteration 3
    resumed = OnPolicyRunner(PointMassEnv(8), TINY, FAST, cfg, tmp_path, resume=True)
    assert resumed.iteration == 2
    resumed.learn(progress=False)
    resumed.close()
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    assert [e.step for e in events.Scalars("mean_reward")] == [1, 2, 3]


_CHILD = """
import sys, time
sys.path.insert(0, {here!r})
from ppo_toy_env import PointMassEnv
from g1stack.train.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig
runner = OnPolicyRunner(PointMassEnv(16), PolicyConfig(actor_hidden=(16, 16), critic_hidden=(16, 16)),
                        PPOConfig(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2),
                        RunnerConfig(seed=0, num_iterations=1_000_000, save_interval=2, torch_threads=1),
                        {run_dir!r}, tensorboard=False)
runner.iteration_callbacks.append(lambda it, row: time.sleep(0.05))  # slow enough to be killed mid-run
runner.learn(progress=False)
"""


@pytest.mark.slow
def test_sigkill_then_resume_continues_from_the_last_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(_CHILD).format(here=str(HERE), run_dir=str(run_dir))],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not (run_dir / "checkpoints" / "ckpt_000004.pt").exists():  # the second checkpoint
            assert child.poll() is None, child.stderr.read().decode() if child.stderr else "child exited"
            assert time.monotonic() < deadline, "no second checkpoint within 60 s"
            time.sleep(0.02)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
        if child.stderr:
            child.stderr.close()
    assert child.returncode == -signal.SIGKILL

    latest = latest_checkpoint(run_dir)
    assert latest is not None
    runner_cfg = RunnerConfig(seed=0, num_iterations=1_000_000, save_interval=2)
    runner = OnPolicyRunner(PointMassEnv(16), TINY, FAST, runner_cfg, run_dir, resume=True, tensorboard=False)
    k = runner.iteration
    assert runner.resumed_from == latest and k >= 4 and k % 2 == 0
    assert [r["iteration"] for r in _rows(run_dir)] == list(range(1, k + 1))  # rows after the checkpoint dropped
    runner.learn(k + 3, progress=False)
    assert runner.iteration == k + 3 and runner.env_steps == (k + 3) * 8 * 16
    assert [r["iteration"] for r in _rows(run_dir)] == list(range(1, k + 4))
    assert latest_checkpoint(run_dir) == run_dir / "checkpoints" / f"ckpt_{k + 3:06d}.pt"
