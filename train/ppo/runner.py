"""The on-policy training loop: collect a rollout, GAE, PPO update, log, checkpoint; resumable after a kill.

One iteration = ``num_steps_per_env`` batched env steps (T·N samples) followed by one PPO update. Per iteration the
runner appends one JSON line to ``<run_dir>/metrics.jsonl``, writes the same numbers as TensorBoard scalars to
``<run_dir>/tb`` and shows them on a tqdm bar; every ``save_interval`` iterations and at the end it writes
``<run_dir>/checkpoints/ckpt_<iteration:06d>.pt`` atomically (see ``checkpoint.py``).

Resuming (``resume=True`` or :meth:`OnPolicyRunner.resume`) restores the model, optimiser, normalisers, counters and
RNG states from the latest checkpoint, cuts ``metrics.jsonl`` (and the TensorBoard event stream) back to that
iteration so no curve doubles, and continues. A resumed run starts fresh episodes (env seeded with ``seed +
iteration``); episodes in flight at the kill are lost. What the env itself has learnt is kept when it offers
``state_dict``/``load_state_dict`` (TrackingEnv: its PSI start-state buffer), under ``"env"`` (numpy arrays as tensors);
in a data-parallel run rank 0's is saved and every rank resumes from it.

Launched by torchrun with WORLD_SIZE > 1, the runner trains data-parallel (``distributed.py``): each rank steps its
own env copy, seeded with ``seed + rank``; only rank 0 writes logs and checkpoints; ``save`` and resuming are
collective (every rank calls them).

An adversarial reward (``reward_hook``, AMP's style reward or ADD's, ``g1stack.train.adversarial``) adds its term to
each step's env reward before the reward is stored, trains its discriminator after each PPO update (figures under
``disc/…``) and is saved in every checkpoint under ``"reward_hook"``.

Distillation (``distiller``, InterMimic's teacher → student loop, ``g1stack.train.distill``) picks per step whether
the student's or the teachers' action is stepped, stores the teachers' actions and which was stepped beside the
rollout, weights the update's losses by its schedule (figures under ``distill/…``) and saves its RNG under
``"distiller"``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from g1stack.contract.dataclass_io import json_safe
from g1stack.contract.errors import G1StackError, SpecError
from g1stack.train.adversarial.protocol import AdversarialReward
from g1stack.train.ppo.checkpoint import (
    CheckpointError,
    checkpoint_path,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from g1stack.train.ppo.distributed import DistributedContext
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.ppo.ppo import PPO, PPOConfig
from g1stack.train.ppo.storage import RolloutStorage
from g1stack.train.ppo.vec_env import VecEnv
from g1stack.train.run_log import keep_rows_through

CHECKPOINT_FORMAT = 1
"""Version of the checkpoint payload layout written by the runner."""

METRICS_FILE = "metrics.jsonl"
"""Per-iteration metrics, one JSON object per line, in the run folder."""

TENSORBOARD_DIR = "tb"
"""TensorBoard event files, in the run folder."""


@dataclass(frozen=True)
class RunnerConfig:
    """Length, seeding, logging and checkpoint cadence of a training run."""

    seed: int = 0
    """Seeds torch's global RNG (network init), numpy's global RNG, the runner's own generators (exploration noise:
    seed + 1, minibatch shuffle: seed) and ``env.reset``; data-parallel rank r uses seed + r in its place."""
    num_iterations: int = 1000
    """Total iterations the run should reach (a resumed run continues up to the same total)."""
    save_interval: int = 50
    """Checkpoint every this many iterations (and always after the last)."""
    log_interval: int = 1
    """Write a metrics.jsonl row and TensorBoard scalars every this many iterations (and after the last)."""
    torch_threads: int | None = None
    """``torch.set_num_threads`` value; None leaves torch's default."""
    device: str = "cpu"
    """Torch device for the networks and rollout storage; env data crosses as numpy. Under torchrun give "cuda"
    (no index): each worker then uses GPU LOCAL_RANK."""

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise SpecError("seed", f"must be an integer >= 0, got {self.seed!r}")
        for name in ("num_iterations", "save_interval", "log_interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SpecError(name, f"must be an integer >= 1, got {value!r}")
        threads = self.torch_threads
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise SpecError("torch_threads", f"must be an integer >= 1 or None, got {threads!r}")
        try:
            torch.device(self.device)
        except (RuntimeError, TypeError) as err:
            raise SpecError("device", f"is not a torch device: {self.device!r}") from err


class OnPolicyRunner:
    """Trains ``env`` with PPO, logging and checkpointing into ``run_dir``.

    Args:
        env: the batched environment.
        policy_cfg, ppo_cfg, runner_cfg: the configurations (stored in every checkpoint).
        run_dir: the run folder (created).
        extra_payload: plain data stored under ``"extra"`` in every checkpoint (e.g. the env/contract snapshot the
            exporter needs); keep it to dicts, lists, tuples, str, numbers, None and tensors so the checkpoint loads
            with ``weights_only=True``.
        resume: load the latest checkpoint in ``run_dir`` if there is one (a fresh start if there is none; see
            ``resumed_from``). The configs given here are used; the policy config must match the checkpoint's.
        tensorboard: write TensorBoard scalars to ``run_dir/tb`` (the writer is created on the first log).
        dist: the data-parallel context; None reads it from torchrun's environment
            (``DistributedContext.from_env``), a single process when WORLD_SIZE is unset or 1.
        reward_hook: an adversarial reward term (AMP, ADD): called after every env step (its reward is added to the
            env's), updated after every PPO update, saved in the checkpoint. Single-process only for now.
        distiller: a ``g1stack.train.distill.distiller.Distiller`` (teacher → student distillation), or None.
            Single-process only for now.

    Constructing seeds torch's and numpy's global RNGs with ``runner_cfg.seed`` (+ rank in a data-parallel run).
    """

    def __init__(
        self,
        env: VecEnv,
        policy_cfg: PolicyConfig,
        ppo_cfg: PPOConfig,
        runner_cfg: RunnerConfig,
        run_dir: str | os.PathLike[str],
        extra_payload: dict[str, Any] | None = None,
        *,
        resume: bool = False,
        tensorboard: bool = True,
        dist: DistributedContext | None = None,
        reward_hook: AdversarialReward | None = None,
        distiller: Any = None,
    ) -> None:
        if extra_payload is not None and not isinstance(extra_payload, dict):
            raise TypeError(f"extra_payload must be a dict or None, got {type(extra_payload).__name__}")
        self.env = env
        self.policy_cfg = policy_cfg
        self.ppo_cfg = ppo_cfg
        self.runner_cfg = runner_cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.extra_payload = extra_payload
        self.tensorboard = tensorboard
        self.dist = DistributedContext.from_env(runner_cfg.device) if dist is None else dist
        """Rank and world size of a data-parallel run (a single process by default); callbacks that write files
        should check ``dist.is_main``."""
        if reward_hook is not None and self.dist.enabled:
            raise G1StackError(
                f"{reward_hook.name}: adversarial training runs in a single process for now (the discriminator's "
                "gradients are not averaged over ranks); launch without torchrun"
            )
        self.reward_hook = reward_hook
        """The adversarial reward term, or None (DeepMimic)."""
        if distiller is not None and self.dist.enabled:
            raise G1StackError("distillation runs in a single process for now; launch without torchrun")
        self.distiller = distiller
        """Teacher → student distillation, or None."""
        self.device = self.dist.resolve_device(runner_cfg.device)
        if runner_cfg.torch_threads is not None:
            torch.set_num_threads(runner_cfg.torch_threads)

        self.seed = runner_cfg.seed + self.dist.rank
        """This rank's seed: ``runner_cfg.seed`` + rank, so data-parallel workers explore differently."""
        torch.manual_seed(self.seed)
        # numpy's global RNG is seeded and checkpointed for code that uses it (the env itself should own a
        # np.random.Generator seeded through reset(seed)).
        np.random.seed(self.seed)  # noqa: NPY002
        # Own generators, so a runner's noise and shuffles do not depend on other users of the global RNG.
        self.generator = torch.Generator().manual_seed(self.seed)
        """CPU generator of the minibatch shuffle (its state is checkpointed)."""
        self.action_generator = torch.Generator(device=self.device).manual_seed(self.seed + 1)
        """Generator of the exploration noise, on the training device (its state is checkpointed)."""

        self.policy = ActorCritic(env.obs_dim, env.critic_obs_dim, env.num_actions, policy_cfg).to(self.device)
        self.ppo = PPO(self.policy, ppo_cfg, self.dist)
        self.storage = RolloutStorage(
            ppo_cfg.num_steps_per_env,
            env.num_envs,
            env.obs_dim,
            env.critic_obs_dim,
            env.num_actions,
            self.device,
            distill=distiller is not None,
        )
        self.iteration = 0
        """Completed iterations."""
        self.env_steps = 0
        """Total env transitions collected by all ranks (iterations × T × N × world_size)."""
        self.elapsed_s = 0.0
        """Collection + learning seconds over the whole run, resumed parts included."""
        self.iteration_callbacks: list[Callable[[int, dict[str, Any]], None]] = []
        """Called as ``callback(iteration, metrics_row)`` after each iteration (after its checkpoint, if any)."""
        self.resumed_from: Path | None = None
        """The checkpoint this runner was restored from, or None."""

        self._obs: torch.Tensor | None = None  # current observations; None: the env must be reset
        self._critic_obs: torch.Tensor | None = None
        n = env.num_envs
        self._ep_return = torch.zeros(n, dtype=torch.float64, device=self.device)  # running return per env
        self._ep_length = torch.zeros(n, dtype=torch.int64, device=self.device)  # running length per env, steps
        self._writer: Any = None
        self._purge_step: int | None = None

        if resume:
            path = self._agreed_checkpoint(latest_checkpoint(self.run_dir))
            if path is not None:
                self.load(path)
        # Every rank starts from rank 0's network and normaliser statistics (a no-op in a single process).
        self.dist.broadcast_module(self.policy)

    @classmethod
    def resume(
        cls,
        env: VecEnv,
        run_dir: str | os.PathLike[str],
        extra_payload: dict[str, Any] | None = None,
        *,
        tensorboard: bool = True,
        dist: DistributedContext | None = None,
        reward_hook: AdversarialReward | None = None,
        distiller: Any = None,
    ) -> OnPolicyRunner:
        """A runner rebuilt from the configs stored in ``run_dir``'s latest checkpoint, restored from it.

        ``extra_payload`` defaults to the checkpoint's. Raises CheckpointError when ``run_dir`` has no checkpoint.
        In a data-parallel run every rank restores the checkpoint rank 0 found.
        """
        path = latest_checkpoint(run_dir)
        if path is None:
            raise CheckpointError(f"no checkpoint to resume from in {Path(run_dir) / 'checkpoints'}")
        payload = load_checkpoint(path)
        try:
            configs = payload["config"]
            policy_cfg = PolicyConfig(**configs["policy"])
            ppo_cfg = PPOConfig(**configs["ppo"])
            runner_cfg = RunnerConfig(**configs["runner"])
        except (KeyError, TypeError) as err:
            raise CheckpointError(f"checkpoint {path} has no usable 'config' section: {err!r}") from err
        extra = payload.get("extra") if extra_payload is None else extra_payload
        runner = cls(
            env,
            policy_cfg,
            ppo_cfg,
            runner_cfg,
            run_dir,
            extra,
            tensorboard=tensorboard,
            dist=dist,
            reward_hook=reward_hook,
            distiller=distiller,
        )
        agreed = runner._agreed_checkpoint(path)
        assert agreed is not None
        if agreed != path:  # this rank saw another latest checkpoint than rank 0 (e.g. one being written)
            path, payload = agreed, load_checkpoint(agreed)
        runner._restore(path, payload)
        runner.dist.broadcast_module(runner.policy)
        return runner

    # -- training loop --------------------------------------------------------------------------------------------

    def learn(self, num_iterations: int | None = None, progress: bool = True) -> list[dict[str, Any]]:
        """Train until ``num_iterations`` iterations are complete in total (default ``runner_cfg.num_iterations``).

        Returns the metrics row of every iteration run by this call (empty when the total is already reached).
        """
        target = self.runner_cfg.num_iterations if num_iterations is None else num_iterations
        if isinstance(target, bool) or not isinstance(target, int) or target < 0:
            raise ValueError(f"num_iterations must be an integer >= 0, got {target!r}")
        rows: list[dict[str, Any]] = []
        if self.iteration >= target:
            return rows
        if self._obs is None:
            self._reset_env()
        self.policy.train()
        steps_per_iter = self.ppo_cfg.num_steps_per_env * self.env.num_envs * self.dist.world_size
        show = progress and self.dist.is_main
        bar = tqdm(total=target, initial=self.iteration, disable=not show, unit="it", dynamic_ncols=True)
        try:
            while self.iteration < target:
                t0 = time.perf_counter()
                rollout = self._collect()
                t1 = time.perf_counter()
                if self.distiller is None:
                    ppo_stats = self.ppo.update(self.storage, self.generator)
                else:
                    steps = self.ppo_cfg.num_learning_epochs * self.ppo_cfg.num_mini_batches
                    ppo_stats = self.ppo.update(
                        self.storage,
                        self.generator,
                        loss_weights=self.distiller.loss_weights(self.iteration, steps),
                        imitation_kind=self.distiller.cfg.imitation_loss,
                    )
                    distill_keys = ("imitation_loss", "student_frac", "w_ppo", "w_imitation", "w_value")
                    ppo_stats.update({f"distill/{k}": ppo_stats.pop(k) for k in distill_keys})
                disc_stats = self.reward_hook.update() if self.reward_hook is not None else {}
                t2 = time.perf_counter()

                self.iteration += 1
                self.env_steps += steps_per_iter
                self.elapsed_s += t2 - t0
                row: dict[str, Any] = {
                    "iteration": self.iteration,
                    "env_steps": self.env_steps,
                    "wall_time": time.time(),
                    "elapsed_s": self.elapsed_s,
                    "collection_s": t1 - t0,
                    "learn_s": t2 - t1,
                    "fps": steps_per_iter / max(t2 - t0, 1e-9),
                    **rollout,
                    **{k if k.startswith("distill/") else f"ppo/{k}": v for k, v in ppo_stats.items()},
                    **{f"disc/{k}": v for k, v in disc_stats.items()},
                }
                rows.append(row)
                last = self.iteration == target
                if self.iteration % self.runner_cfg.log_interval == 0 or last:
                    self._log(row)
                bar.update(1)
                postfix = {
                    "reward": f"{row['mean_reward']:.3f}",
                    "ep_len": _fmt(row["episode_length"], ".1f"),
                    "fps": f"{row['fps']:.0f}",
                    "kl": f"{row['ppo/kl']:.4f}",
                }
                if "disc/d_data" in row:  # D on data / on policy, and the adversarial reward before weighting
                    postfix["D"] = f"{row['disc/d_data']:+.2f}/{row['disc/d_policy']:+.2f}"
                    postfix["r_disc"] = f"{row['disc/reward']:.3f}"
                bar.set_postfix(postfix, refresh=False)
                if self.iteration % self.runner_cfg.save_interval == 0 or last:
                    self.save()
                for callback in self.iteration_callbacks:
                    callback(self.iteration, row)
        finally:
            bar.close()
            if self._writer is not None:
                self._writer.flush()
        return rows

    def _reset_env(self) -> None:
        # A resumed run gets a fresh but reproducible env stream.
        obs, critic_obs = self.env.reset(seed=self.seed + self.iteration)
        self._obs = self._tensor(obs, "obs", self.env.obs_dim)
        self._critic_obs = self._tensor(critic_obs, "critic_obs", self.env.critic_obs_dim)
        self._ep_return.zero_()
        self._ep_length.zero_()
        if self.reward_hook is not None:
            self.reward_hook.reset(self.env)
        if self.distiller is not None:
            self.distiller.reset(self.env)

    def _tensor(self, array: np.ndarray, name: str, dim: int) -> torch.Tensor:
        """A float32 copy on the device (the env may reuse its buffers). Shape: (N, dim)."""
        expected = (self.env.num_envs, dim)
        if array.shape != expected:
            raise G1StackError(f"env returned {name} of shape {array.shape}, expected {expected}")
        return torch.tensor(array, dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def _collect(self) -> dict[str, Any]:
        """Fill the storage with one rollout and compute its returns. Returns the rollout's reward/episode stats."""
        assert self._obs is not None and self._critic_obs is not None
        env, policy, storage, cfg = self.env, self.policy, self.storage, self.ppo_cfg
        obs, critic_obs = self._obs, self._critic_obs
        reward_sum = torch.zeros((), dtype=torch.float64, device=self.device)
        finished_returns: list[torch.Tensor] = []
        finished_lengths: list[torch.Tensor] = []
        info_sums: dict[str, float] = {}
        info_counts: dict[str, int] = {}
        storage.clear()
        for _ in range(cfg.num_steps_per_env):
            # The statistics see each observation before it is used (all ranks' observations, when data-parallel).
            self.dist.update_normalizers(policy, obs, critic_obs)
            actions, log_probs, means = policy.act(obs, self.action_generator)
            teacher = stepped = None
            if self.distiller is not None:  # the student's action where u <= p(t), else the teachers'
                teacher = torch.tensor(self.distiller.teacher_actions(), dtype=torch.float32, device=self.device)
                actions, stepped = self.distiller.mix(actions, teacher, self.iteration)
                log_probs = policy.log_prob(actions, means)  # of the action stepped, under the behaviour student
            values = policy.value(critic_obs)
            # A copy: on the CPU .numpy() shares memory, and an env clipping in place would corrupt the stored actions.
            result = env.step(actions.cpu().numpy().copy())
            step_reward = result.reward
            if self.reward_hook is not None:  # the style / ADD term of this step, before the reward is stored
                step_reward = step_reward + self.reward_hook.reward(env, result)

            reward = torch.tensor(step_reward, dtype=torch.float32, device=self.device)
            terminated = torch.tensor(result.terminated, dtype=torch.bool, device=self.device)
            truncated = torch.tensor(result.truncated, dtype=torch.bool, device=self.device)
            dones = terminated | truncated
            timeout = truncated & ~terminated  # terminated wins: a failure is never bootstrapped
            if bool(timeout.any()):
                final = self._tensor(result.final_critic_obs, "final_critic_obs", env.critic_obs_dim)
                bootstrap = torch.where(timeout, policy.value(final), 0.0)
            else:
                bootstrap = torch.zeros_like(reward)
            storage.add(
                obs, critic_obs, actions, log_probs, means, values, reward, dones, bootstrap,
                teacher_actions=teacher, student_mask=stepped,
            )  # fmt: skip
            if self.distiller is not None:
                self.distiller.observe(env, (result.terminated | result.truncated))

            reward_sum += reward.sum()
            self._ep_return += reward
            self._ep_length += 1
            if bool(dones.any()):
                finished_returns.append(self._ep_return[dones])
                finished_lengths.append(self._ep_length[dones])
                self._ep_return.masked_fill_(dones, 0.0)
                self._ep_length.masked_fill_(dones, 0)
            for key, value in result.info.items():
                info_sums[key] = info_sums.get(key, 0.0) + float(value)
                info_counts[key] = info_counts.get(key, 0) + 1

            obs = self._tensor(result.obs, "obs", env.obs_dim)
            critic_obs = self._tensor(result.critic_obs, "critic_obs", env.critic_obs_dim)
        self._obs, self._critic_obs = obs, critic_obs

        for name in ("obs", "critic_obs", "rewards", "bootstrap"):
            if not bool(torch.isfinite(getattr(storage, name)).all()):
                raise G1StackError(f"rollout {name} contains NaN or inf at iteration {self.iteration + 1}")
        storage.compute_returns(policy.value(critic_obs), cfg.gamma, cfg.lam, cfg.normalize_advantage)

        stats: dict[str, Any] = {
            "mean_reward": reward_sum.item() / (cfg.num_steps_per_env * env.num_envs),
            "episodes": 0,
            "episode_return": None,
            "episode_length": None,
        }
        if finished_returns:
            returns = torch.cat(finished_returns)
            stats["episodes"] = int(returns.numel())
            stats["episode_return"] = returns.mean().item()
            stats["episode_length"] = torch.cat(finished_lengths).double().mean().item()
        stats.update({f"env/{key}": info_sums[key] / info_counts[key] for key in info_sums})
        return stats

    # -- logging --------------------------------------------------------------------------------------------------

    def _log(self, row: dict[str, Any]) -> None:
        if not self.dist.is_main:
            return  # one writer of the run's logs
        clean = json_safe(row)  # NaN/inf → null: strict JSON has no NaN
        with open(self.run_dir / METRICS_FILE, "a", encoding="utf-8") as f:
            f.write(json.dumps(clean) + "\n")
        if self.tensorboard:
            writer = self._tensorboard_writer()
            for key, value in clean.items():
                if key != "iteration" and isinstance(value, (int, float)) and not isinstance(value, bool):
                    writer.add_scalar(key, value, self.iteration)

    def _tensorboard_writer(self) -> Any:
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter  # lazy: imports TensorBoard (seconds)

            # purge_step drops events past the resumed iteration left by the killed run.
            self._writer = SummaryWriter(log_dir=str(self.run_dir / TENSORBOARD_DIR), purge_step=self._purge_step)
            self._purge_step = None  # once only: a later writer must not purge what this run wrote
        return self._writer

    def close(self) -> None:
        """Flush and close the TensorBoard writer (training can continue; a new writer is opened lazily)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    # -- checkpoints ----------------------------------------------------------------------------------------------

    def checkpoint_payload(self) -> dict[str, Any]:
        """Everything needed to continue or export the run, as plain data (loads with ``weights_only=True``)."""
        normalizers = None
        if self.policy_cfg.normalize_obs:
            normalizers = {
                "actor": _cpu_state(self.policy.actor_normalizer),
                "critic": _cpu_state(self.policy.critic_normalizer),
            }
        rng: dict[str, Any] = {
            "torch": torch.get_rng_state(),
            "numpy": _numpy_rng_state(),
            "shuffle": self.generator.get_state(),
            "action": self.action_generator.get_state(),
        }
        if self.device.type == "cuda":
            rng["cuda"] = torch.cuda.get_rng_state(self.device)
        return {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "elapsed_s": self.elapsed_s,
            "model": _cpu_state(self.policy),
            "optimizer": self.ppo.optimizer.state_dict(),
            "learning_rate": self.ppo.learning_rate,
            "normalizers": normalizers,
            "rng": rng,
            "dims": {
                "obs_dim": self.env.obs_dim,
                "critic_obs_dim": self.env.critic_obs_dim,
                "num_actions": self.env.num_actions,
            },
            "config": {
                "policy": dataclasses.asdict(self.policy_cfg),
                "ppo": dataclasses.asdict(self.ppo_cfg),
                "runner": dataclasses.asdict(self.runner_cfg),
            },
            "extra": self.extra_payload,
            "reward_hook": self.reward_hook.state_dict() if self.reward_hook is not None else None,
            "distiller": self.distiller.state_dict() if self.distiller is not None else None,
            "env": _to_tensors(self.env.state_dict()) if hasattr(self.env, "state_dict") else None,
        }

    def save(self) -> Path:
        """Write ``checkpoints/ckpt_<iteration>.pt`` for the current state. Returns its path.

        Data-parallel: collective (call it on every rank); rank 0 writes the file, adding every rank's RNG states
        under ``rng_ranks``, and no rank returns before the file is complete.
        """
        path = checkpoint_path(self.run_dir, self.iteration)
        payload = self.checkpoint_payload()
        if self.dist.enabled:
            payload["rng_ranks"] = self.dist.all_gather_object(payload["rng"])
        if self.dist.is_main:
            save_checkpoint(path, payload)
        self.dist.barrier()
        return path

    def _agreed_checkpoint(self, path: Path | None) -> Path | None:
        """Rank 0's choice of checkpoint, on every rank (collective); ``path`` itself in a single process."""
        if not self.dist.enabled:
            return path
        chosen = self.dist.broadcast_object(None if path is None else str(path))
        return None if chosen is None else Path(chosen)

    def load(self, path: str | os.PathLike[str]) -> None:
        """Restore the state saved in checkpoint ``path`` and continue from its iteration (see module docstring)."""
        path = Path(path)
        self._restore(path, load_checkpoint(path))

    def _restore(self, path: Path, payload: dict[str, Any]) -> None:
        try:
            dims = payload["dims"]
            saved_policy = PolicyConfig(**payload["config"]["policy"])
        except (KeyError, TypeError) as err:
            raise CheckpointError(f"checkpoint {path} is not a runner checkpoint: {err!r}") from err
        if payload.get("format") != CHECKPOINT_FORMAT:
            found = payload.get("format")
            raise CheckpointError(f"checkpoint {path} has format {found!r}, this code reads {CHECKPOINT_FORMAT}")
        ours = {
            "obs_dim": self.env.obs_dim,
            "critic_obs_dim": self.env.critic_obs_dim,
            "num_actions": self.env.num_actions,
        }
        for key, value in ours.items():
            if dims.get(key) != value:
                raise CheckpointError(f"checkpoint {path} was trained with {key}={dims.get(key)}, this env has {value}")
        if saved_policy != self.policy_cfg:
            raise CheckpointError(f"checkpoint {path} has policy config {saved_policy}, this runner {self.policy_cfg}")
        hook_state = payload.get("reward_hook")
        if self.reward_hook is not None and (
            not isinstance(hook_state, dict) or hook_state.get("name") != self.reward_hook.name
        ):
            found = hook_state.get("name") if isinstance(hook_state, dict) else None
            raise CheckpointError(
                f"checkpoint {path} holds no {self.reward_hook.name} discriminator (found: {found}); "
                "resume it with the method it was trained with"
            )

        distill_state = payload.get("distiller")
        if self.distiller is not None and not isinstance(distill_state, dict):
            raise CheckpointError(
                f"checkpoint {path} holds no distillation state; resume it with the method it was trained with"
            )
        self.policy.load_state_dict(payload["model"])
        if self.distiller is not None:
            self.distiller.load_state_dict(distill_state)
        self.ppo.load_state_dict({"optimizer": payload["optimizer"], "learning_rate": payload["learning_rate"]})
        if self.reward_hook is not None:
            self.reward_hook.load_state_dict(hook_state)
        if hasattr(self.env, "load_state_dict"):
            try:
                self.env.load_state_dict(payload.get("env"))
            except (ValueError, KeyError) as err:
                raise CheckpointError(f"checkpoint {path}: the env's saved state does not fit: {err}") from err
        self.iteration = int(payload["iteration"])
        self.env_steps = int(payload["env_steps"])
        self.elapsed_s = float(payload["elapsed_s"])
        rng: dict[str, Any] | None = payload["rng"]
        if self.dist.enabled:
            # Each rank continues its own streams when the checkpoint has them for this world size; otherwise rank 0
            # takes the saved ones and the others keep their fresh seed + rank streams.
            per_rank = payload.get("rng_ranks")
            if isinstance(per_rank, list) and len(per_rank) == self.dist.world_size:
                rng = per_rank[self.dist.rank]
            elif not self.dist.is_main:
                rng = None
        if rng is not None:
            torch.set_rng_state(rng["torch"])
            np.random.set_state(_numpy_rng_from(rng["numpy"]))  # noqa: NPY002 (the global stream, see __init__)
            self.generator.set_state(rng["shuffle"])
            self.action_generator.set_state(rng["action"])
            if "cuda" in rng and self.device.type == "cuda":
                torch.cuda.set_rng_state(rng["cuda"], self.device)
        self.resumed_from = path
        self._obs = self._critic_obs = None  # fresh episodes on the next learn()
        if self.dist.is_main:
            keep_rows_through(self.run_dir / METRICS_FILE, self.iteration)
        self.close()
        self._purge_step = self.iteration + 1


def policy_from_checkpoint(checkpoint: str | os.PathLike[str] | dict[str, Any]) -> ActorCritic:
    """The ActorCritic stored in a runner checkpoint (a path or an already loaded payload), on the CPU, in eval
    mode; ``.inference_policy()`` of it is what gets exported."""
    payload = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint)
    try:
        dims = payload["dims"]
        cfg = PolicyConfig(**payload["config"]["policy"])
        policy = ActorCritic(dims["obs_dim"], dims["critic_obs_dim"], dims["num_actions"], cfg)
        policy.load_state_dict(payload["model"])
    except (KeyError, TypeError, RuntimeError) as err:
        raise CheckpointError(f"not a runner checkpoint (dims, config.policy and model needed): {err!r}") from err
    return policy.eval()


# -- helpers ------------------------------------------------------------------------------------------------------


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _to_tensors(value: Any) -> Any:
    """numpy arrays inside nested dicts → CPU tensors (a weights-only checkpoint load reads tensors, not arrays)."""
    if isinstance(value, dict):
        return {k: _to_tensors(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.copy())
    return value


def _cpu_state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {key: value.detach().cpu().clone() for key, value in module.state_dict().items()}


def _numpy_rng_state() -> dict[str, Any]:
    """numpy's global (legacy MT19937) state as plain data: the key array becomes an int64 tensor."""
    state = np.random.get_state(legacy=False)  # noqa: NPY002 (the global stream, see OnPolicyRunner.__init__)
    assert isinstance(state, dict)
    return {
        "bit_generator": state["bit_generator"],
        "key": torch.from_numpy(state["state"]["key"].astype(np.int64)),
        "pos": int(state["state"]["pos"]),
        "has_gauss": int(state["has_gauss"]),
        "gauss": float(state["gauss"]),
    }


def _numpy_rng_from(saved: dict[str, Any]) -> dict[str, Any]:
    return {
        "bit_generator": saved["bit_generator"],
        "state": {"key": saved["key"].numpy().astype(np.uint32), "pos": saved["pos"]},
        "has_gauss": saved["has_gauss"],
        "gauss": saved["gauss"],
    }
