"""Data-parallel PPO: the Chan merge of normaliser statistics, the single-process context, and a real 2-rank run
under torchrun (Gloo, loopback only) that must keep both ranks' networks bit-identical."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import torch.distributed as torch_dist

from g1stack.contract.errors import G1StackError, SpecError
from g1stack.train.ppo.checkpoint import load_checkpoint
from g1stack.train.ppo.distributed import (
    DistributedContext,
    batch_moments,
    merge_into_normalizer,
    merge_moments,
)
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.ppo.normalizer import EmpiricalNormalizer

HERE = Path(__file__).resolve().parent


def _col(*values: float) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)[:, None]


# -- Chan merge, no process group ---------------------------------------------------------------------------------


def test_merging_two_batches_gives_the_moments_of_one_batch() -> None:
    a, b = batch_moments(_col(1, 2, 3)), batch_moments(_col(4, 5))
    # a: m 3, mean 2, var 2/3; b: m 2, mean 4.5, var 0.25
    assert (a[0].item(), a[1].item(), a[2].item()) == pytest.approx((3.0, 2.0, 2.0 / 3.0), abs=1e-15)
    counts, means, variances = (torch.stack([x, y]) for x, y in zip(a, b, strict=True))
    count, mean, var = merge_moments(counts, means, variances)
    # M = 5, mean = (3·2 + 2·4.5) / 5 = 3, var = (3·(2/3 + 1²) + 2·(0.25 + 1.5²)) / 5 = (5 + 5) / 5 = 2,
    # the moments of [1, 2, 3, 4, 5]
    assert count.item() == 5.0
    assert mean.item() == pytest.approx(3.0, abs=1e-15)
    assert var.item() == pytest.approx(2.0, abs=1e-15)


def test_merge_of_uneven_batches_matches_the_concatenation() -> None:
    rng = np.random.default_rng(2)
    # Large offset, small spread (as in test_normalizer): a sum-of-squares merge would lose the variance here.
    batches = [torch.from_numpy(1e4 + rng.normal(size=(n, 3)) * [1.0, 0.1, 5.0]) for n in (7, 0, 40)]
    stats = [batch_moments(x) for x in batches]
    assert stats[1][0].item() == 0.0  # an empty rank batch has weight 0
    count, mean, var = merge_moments(*(torch.stack(column) for column in zip(*stats, strict=True)))
    data = torch.cat(batches).numpy()
    assert count.item() == 47
    np.testing.assert_allclose(mean.numpy(), data.mean(axis=0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(var.numpy(), data.var(axis=0), rtol=1e-9)
    zero = merge_moments(torch.zeros(2, dtype=torch.float64), torch.ones(2, 3), torch.ones(2, 3))
    assert zero[0].item() == 0.0 and zero[1].tolist() == [0.0] * 3  # nothing seen: nothing to merge


def test_merge_into_normalizer_equals_update_on_all_ranks_data() -> None:
    rng = np.random.default_rng(3)
    first, rank0, rank1 = (torch.from_numpy(rng.normal(2.0, 3.0, size=(n, 2))) for n in (5, 6, 4))
    reference = EmpiricalNormalizer(2)
    reference.update(first)
    reference.update(torch.cat([rank0, rank1]))
    merged = EmpiricalNormalizer(2)
    merged.update(first)
    stats = [batch_moments(rank0), batch_moments(rank1)]
    merge_into_normalizer(merged, *merge_moments(*(torch.stack(c) for c in zip(*stats, strict=True))))
    assert merged.count.item() == reference.count.item() == 15
    torch.testing.assert_close(merged.mean64, reference.mean64, rtol=0, atol=1e-14)
    torch.testing.assert_close(merged.var64, reference.var64, rtol=1e-13, atol=0)
    torch.testing.assert_close(merged.std, reference.std)  # the float32 buffers forward uses are refreshed too


# -- the single-process context -----------------------------------------------------------------------------------


def test_without_torchrun_the_context_is_a_single_process(monkeypatch: pytest.MonkeyPatch) -> None:
    for value in (None, "1"):
        if value is None:
            monkeypatch.delenv("WORLD_SIZE", raising=False)
        else:
            monkeypatch.setenv("WORLD_SIZE", value)  # torchrun --nproc_per_node=1: still no process group
        ctx = DistributedContext.from_env("cpu")
        assert (ctx.rank, ctx.world_size, ctx.backend, ctx.enabled, ctx.is_main) == (0, 1, None, False, True)
    assert not torch_dist.is_initialized()
    assert ctx.broadcast_object({"a": 1}) == {"a": 1} and ctx.all_gather_object(3) == [3]
    kl = ctx.all_reduce_mean(torch.tensor(0.25, dtype=torch.float32))
    assert kl.dtype == torch.float64 and kl.item() == 0.25
    assert ctx.resolve_device("cuda:3") == torch.device("cuda", 3)  # a single process keeps the device it is given
    # update_normalizers delegates to the policy: the same statistics as policy.update_normalizers
    cfg = PolicyConfig(actor_hidden=(4,), critic_hidden=(4,))
    a, b = ActorCritic(1, 2, 1, cfg), ActorCritic(1, 2, 1, cfg)
    obs, critic = torch.tensor([[1.0], [3.0]]), torch.tensor([[0.0, 2.0], [4.0, 2.0]])
    ctx.update_normalizers(a, obs, critic)
    b.update_normalizers(obs, critic)
    assert a.actor_normalizer.count.item() == 2 and a.actor_normalizer.mean.item() == 2.0  # mean of 1 and 3
    assert torch.equal(a.critic_normalizer.var64, b.critic_normalizer.var64)  # var (4, 0)


def test_bad_torchrun_environment_and_devices_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WORLD_SIZE", "two")
    with pytest.raises(ValueError, match="WORLD_SIZE='two' is not an integer"):
        DistributedContext.from_env()
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.delenv("RANK", raising=False)
    with pytest.raises(ValueError, match="torchrun"):
        DistributedContext.from_env()
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.delenv("MASTER_ADDR", raising=False)
    monkeypatch.delenv("MASTER_PORT", raising=False)
    with pytest.raises(ValueError, match="MASTER_ADDR, MASTER_PORT is not set"):
        DistributedContext.from_env("cpu")
    if not torch.cuda.is_available():
        with pytest.raises(G1StackError, match="needs GPU 1"):
            DistributedContext.from_env("cuda")
    assert not torch_dist.is_initialized()
    # rank 1 of 2 on a machine with GPUs: "cuda" means its own GPU, another index is a config error
    ctx = DistributedContext(rank=1, world_size=2, local_rank=1, backend="nccl")
    assert ctx.resolve_device("cuda") == torch.device("cuda", 1) and ctx.resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(SpecError, match="device"):
        ctx.resolve_device("cuda:0")
    with pytest.raises(SpecError, match="rank"):
        DistributedContext(rank=2, world_size=2, backend="gloo")
    with pytest.raises(SpecError, match="backend"):
        DistributedContext(rank=0, world_size=2)


# -- two ranks under torchrun -------------------------------------------------------------------------------------

_WORKER = """
import dataclasses, os, sys
from pathlib import Path
sys.path.insert(0, {here!r})
import numpy as np
import torch
from ppo_toy_env import PointMassEnv
from g1stack.train.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig


class RecordingEnv(PointMassEnv):
    '''Keeps every observation batch it returns (those the runner feeds to the normalisers).'''

    def __init__(self, n):
        super().__init__(n)
        self.seen = []

    def reset(self, seed=None):
        obs, critic = super().reset(seed)
        self.seen.append((obs.copy(), critic.copy()))
        return obs, critic

    def step(self, actions):
        result = super().step(actions)
        self.seen.append((result.obs.copy(), result.critic_obs.copy()))
        return result


def params(runner):
    return {{k: v.clone() for k, v in runner.policy.state_dict().items()}}


rank = int(os.environ["RANK"])
out = Path({out!r})
policy = PolicyConfig(actor_hidden=(16, 16), critic_hidden=(16, 16), learn_std=True)  # log_std gets gradients too
ppo = PPOConfig(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2)
cfg = RunnerConfig(seed=0, num_iterations=3, save_interval=2, torch_threads=1)
env = RecordingEnv(16)
runner = OnPolicyRunner(env, policy, ppo, cfg, out / f"run{{rank}}", tensorboard=True)  # rank-own folders
result = {{"seed": torch.initial_seed(), "initial": params(runner)}}
rows = runner.learn(progress=False)
runner.close()
fed = env.seen[: 3 * 8]  # reset + 23 steps fed the normalisers; the 24th step's obs would start iteration 4
result.update(
    final=params(runner),
    obs=np.concatenate([o for o, _ in fed]),
    critic_obs=np.concatenate([c for _, c in fed]),
    kl=[row["ppo/kl"] for row in rows],
    learning_rate=runner.ppo.learning_rate,
    env_steps=runner.env_steps,
    generators=(runner.generator.get_state(), runner.action_generator.get_state()),
)

# Every rank resumes rank 0's run (checkpoint 3) and trains one more iteration.
more = dataclasses.replace(cfg, num_iterations=4)
resumed = OnPolicyRunner(RecordingEnv(16), policy, ppo, more, out / "run0", tensorboard=False, resume=True)
result.update(
    resumed_from=str(resumed.resumed_from),
    resumed_generators=(resumed.generator.get_state(), resumed.action_generator.get_state()),
)
resumed.learn(progress=False)
result["after_resume"] = params(resumed)
torch.save(result, out / f"rank{{rank}}.pt")
"""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


@pytest.mark.slow  # three Python processes each importing torch (~3 s apiece on a 2-core machine): ~15 s
def test_two_torchrun_ranks_train_one_policy(tmp_path: Path) -> None:
    script = tmp_path / "worker.py"
    script.write_text(textwrap.dedent(_WORKER).format(here=str(HERE), out=str(tmp_path)))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if Path("/sys/class/net/lo").exists():
        env["GLOO_SOCKET_IFNAME"] = "lo"  # Gloo on the loopback interface only
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(name, None)
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nnodes=1",
        "--nproc_per_node=2",
        "--master_addr=127.0.0.1",
        f"--master_port={_free_port()}",
        str(script),
    ]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    r0: dict[str, Any] = torch.load(tmp_path / "rank0.pt", weights_only=False)
    r1: dict[str, Any] = torch.load(tmp_path / "rank1.pt", weights_only=False)

    # seeds differ (seed + rank), yet both start from rank 0's network (broadcast) and stay identical
    assert (r0["seed"], r1["seed"]) == (0, 1)
    _assert_same(r0["initial"], r1["initial"])
    _assert_same(r0["final"], r1["final"])
    assert not torch.equal(r0["final"]["actor.0.weight"], r0["initial"]["actor.0.weight"])
    assert not torch.equal(r0["final"]["log_std"], r0["initial"]["log_std"])
    # the KL the learning rate adapts on is the mean over ranks: the same on both, and so is the rate
    assert r0["kl"] == r1["kl"] and r0["learning_rate"] == r1["learning_rate"]
    assert r0["env_steps"] == r1["env_steps"] == 3 * 8 * 16 * 2  # iterations × T × N per rank × ranks

    # the ranks saw different data; the normalisers hold the moments of both ranks' observations together
    assert not np.array_equal(r0["obs"], r1["obs"])
    for name, key in (("obs", "actor_normalizer"), ("critic_obs", "critic_normalizer")):
        data = np.concatenate([r0[name], r1[name]]).astype(np.float64)
        count = r0["final"][f"{key}.count"].item()
        assert count == r1["final"][f"{key}.count"].item() == 2 * 3 * 8 * 16  # 2 × one rank's 384 samples
        np.testing.assert_allclose(r0["final"][f"{key}.mean64"].numpy(), data.mean(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(r0["final"][f"{key}.var64"].numpy(), data.var(axis=0), rtol=1e-10)

    # only rank 0 wrote logs and checkpoints (into its own folder, then on in it after the resume)
    run0, run1 = tmp_path / "run0", tmp_path / "run1"
    assert sorted(p.name for p in (run0 / "checkpoints").iterdir()) == [
        "ckpt_000002.pt",
        "ckpt_000003.pt",
        "ckpt_000004.pt",
    ]
    lines = (run0 / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 4 and all(f'"iteration": {i}' in line for i, line in enumerate(lines, 1))  # no double rows
    assert any((run0 / "tb").glob("events.out.tfevents.*"))
    assert run1.is_dir() and list(run1.iterdir()) == []

    # resume: every rank loaded checkpoint 3 and continued its own generator streams, then stayed in step
    ckpt3 = run0 / "checkpoints" / "ckpt_000003.pt"
    assert r0["resumed_from"] == r1["resumed_from"] == str(ckpt3)
    assert len(load_checkpoint(ckpt3)["rng_ranks"]) == 2
    for r in (r0, r1):
        for saved, restored in zip(r["generators"], r["resumed_generators"], strict=True):
            assert torch.equal(saved, restored)
    assert not torch.equal(r0["generators"][0], r1["generators"][0])
    _assert_same(r0["after_resume"], r1["after_resume"])
    assert not torch.equal(r0["after_resume"]["actor.0.weight"], r0["final"]["actor.0.weight"])
