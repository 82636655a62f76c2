"""Data-parallel PPO through ``torch.distributed``: K workers launched by torchrun train one policy.

Each worker (rank) owns a full copy of the env (``num_envs`` envs each, so K·N envs in total), collects its own
rollout and runs the same PPO update on it; the workers stay in lock-step through four collectives (rsl_rl's
multi-GPU scheme):

1. at start (after an optional resume) rank 0's parameters and buffers — normaliser statistics and a fixed log-std
   included — are broadcast, so every rank starts from the same network whatever its own seed;
2. every observation batch fed to the empirical normalisers is merged across ranks (an all-gather of each rank's
   count / mean / variance, combined with Chan's formula), so the statistics, and hence the normalisation, are the
   same on every rank and equal those of all ranks' data together;
3. in every minibatch the KL estimate of the adaptive learning-rate rule is averaged over ranks, so all ranks keep
   the same learning rate;
4. after ``backward`` the gradients are averaged over ranks (one all-reduce of a flat buffer) before the norm clip
   and the Adam step, so every rank takes the same step and the parameters stay identical without re-broadcasting.

Only rank 0 writes ``metrics.jsonl``, TensorBoard events and checkpoints, and shows the progress bar. Rank r seeds
its torch/numpy RNGs, its own generators and its env with ``seed + r`` (so the workers explore differently); a
checkpoint holds every rank's generator states (``rng_ranks``), and on resume every rank loads the checkpoint rank 0
picked, so a resumed run continues each rank's streams. ``env_steps`` and ``fps`` count all ranks' transitions;
rewards, episode and PPO statistics in the logs are rank 0's own. With ``WORLD_SIZE`` unset or 1 nothing is
initialised and training is bit-identical to a plain single process.

Why hand-written all-reduces rather than ``DistributedDataParallel``: DDP reduces gradients from hooks armed by the
wrapped module's ``forward``, but the PPO update goes through ``ActorCritic.evaluate`` (actor and critic, no single
forward), and the update needs collectives DDP does not provide anyway (the KL mean for the learning rate, the
normaliser merge). One flat all-reduce per minibatch costs the same as DDP's bucketed reduction for networks this
size (a few MB), keeps ``ActorCritic`` unwrapped for export and checkpoints, and clipping the averaged gradient is
what DDP would do too.

How to run: launch any training entry point with torchrun; there is no launcher of ours. On one machine with 4 GPUs::

    torchrun --standalone --nproc_per_node=4 -m g1stack train --motion walk --run runs/walk --set runner.device=cuda

Give ``--run`` explicitly so every worker names the same run folder. Each worker uses GPU ``LOCAL_RANK`` (give the
device as ``"cuda"``, without an index) and NCCL; on the CPU (device ``"cpu"``) the workers use Gloo. Across machines
start the same command on each with ``--nnodes=M --node_rank=i --master_addr=<host of rank 0> --master_port=<port>``
(or a ``--rdzv_endpoint``); resuming then needs the run folder on a filesystem every machine sees. ``num_envs`` is per
worker, so K workers with the same config collect K times the samples per iteration (the minibatch size per worker
is unchanged). If one worker fails, torchrun stops the others.
"""

from __future__ import annotations

import atexit
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.distributed as torch_dist

from g1stack.contract.errors import G1StackError, SpecError
from g1stack.train.ppo.networks import ActorCritic
from g1stack.train.ppo.normalizer import EmpiricalNormalizer

BACKEND_CUDA = "nccl"
"""Process-group backend for CUDA devices."""
BACKEND_CPU = "gloo"
"""Process-group backend for every other device."""


# -- normaliser statistics (pure functions, no process group) ------------------------------------------------------


def batch_moments(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sample count, mean and population variance of a batch, in float64.

    Shape: (B, *S) -> (), S, S. An empty batch gives count 0 and zero mean and variance (weight 0 in a merge).
    """
    xb = x.detach().to(torch.float64)
    count = torch.tensor(float(xb.shape[0]), dtype=torch.float64, device=xb.device)
    if xb.shape[0] == 0:
        zeros = torch.zeros(xb.shape[1:], dtype=torch.float64, device=xb.device)
        return count, zeros, zeros.clone()
    return count, xb.mean(dim=0), xb.var(dim=0, unbiased=False)


def merge_moments(
    counts: torch.Tensor, means: torch.Tensor, variances: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Count, mean and population variance of the union of K batches, given each batch's (Chan et al.).

    With M = sum m_k: mean = sum m_k mean_k / M and var = sum m_k (var_k + (mean_k - mean)²) / M, the K-way form of
    Chan's pairwise merge (deviations are taken after the mean, so no large-offset cancellation).
    Shapes: counts (K,), means (K, *S), variances (K, *S) -> (), S, S. All zero counts give (0, 0, 0).
    """
    total = counts.sum()
    if total.item() == 0.0:
        return total, torch.zeros_like(means[0]), torch.zeros_like(variances[0])
    weights = (counts / total).reshape(-1, *([1] * (means.dim() - 1)))  # (K, 1, ...)
    mean = (weights * means).sum(dim=0)
    var = (weights * (variances + (means - mean).square())).sum(dim=0)
    return total, mean, var


@torch.no_grad()
def merge_into_normalizer(
    normalizer: EmpiricalNormalizer, count: torch.Tensor, mean: torch.Tensor, var: torch.Tensor
) -> None:
    """Merge a batch summarised by (count, mean, population variance) into ``normalizer``'s running statistics.

    The same Chan merge as ``EmpiricalNormalizer.update`` (which takes the raw batch), ignoring its mode checks:
    callers check ``frozen`` / ``training`` / ``until`` first. Shapes: (), ``normalizer.shape``, ``normalizer.shape``.
    """
    m = count.to(normalizer.count.dtype)
    if m.item() == 0.0:
        return
    n = normalizer.count
    tot = n + m
    delta = mean.to(normalizer.mean64.dtype) - normalizer.mean64
    normalizer.var64.copy_((n * normalizer.var64 + m * var + delta.square() * (n * m / tot)) / tot)
    normalizer.mean64.add_(delta * (m / tot))
    normalizer.count.copy_(tot)
    normalizer.mean.copy_(normalizer.mean64)
    normalizer.std.copy_(normalizer.var64.sqrt())


def _takes_updates(normalizer: EmpiricalNormalizer) -> bool:
    """Whether ``EmpiricalNormalizer.update`` would merge a batch now (the same on every rank: shared state)."""
    if normalizer.frozen or not normalizer.training:
        return False
    return normalizer.until is None or normalizer.count.item() < normalizer.until


# -- the context ---------------------------------------------------------------------------------------------------


def _env_int(name: str) -> int | None:
    raw = os.environ.get(name)
    if raw is None or raw.strip() == "":
        return None
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"environment variable {name}={raw!r} is not an integer (torchrun sets it)") from None


@dataclass(frozen=True)
class DistributedContext:
    """Where this process stands in a data-parallel run, and the collectives the runner and PPO use.

    The default (``DistributedContext()``) is a single process: every collective is a no-op. Build a real one with
    :meth:`from_env` inside a process started by torchrun.
    """

    rank: int = 0
    """Global rank of this process, 0 .. world_size - 1 (torchrun's RANK)."""
    world_size: int = 1
    """Number of processes training the policy (torchrun's WORLD_SIZE)."""
    local_rank: int = 0
    """Rank on this machine (torchrun's LOCAL_RANK): the CUDA device index of this process."""
    backend: str | None = None
    """Process-group backend ("nccl" or "gloo"), None for a single process."""
    comm_device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    """Device the collectives' tensors live on: cuda:<local_rank> for NCCL, the CPU for Gloo."""
    owns_group: bool = False
    """Whether :meth:`from_env` initialised the process group (and :meth:`shutdown` destroys it)."""

    def __post_init__(self) -> None:
        for name in ("rank", "world_size", "local_rank"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise SpecError(name, f"must be an integer, got {value!r}")
        if self.world_size < 1:
            raise SpecError("world_size", f"must be >= 1, got {self.world_size}")
        if not 0 <= self.rank < self.world_size:
            raise SpecError("rank", f"must be in 0..{self.world_size - 1}, got {self.rank}")
        if self.local_rank < 0:
            raise SpecError("local_rank", f"must be >= 0, got {self.local_rank}")
        if self.world_size > 1 and self.backend not in (BACKEND_CUDA, BACKEND_CPU):
            raise SpecError("backend", f"must be {BACKEND_CUDA!r} or {BACKEND_CPU!r} when world_size > 1")

    @classmethod
    def from_env(cls, device: str | torch.device = "cpu") -> DistributedContext:
        """The context of this process from torchrun's RANK / WORLD_SIZE / LOCAL_RANK environment variables.

        WORLD_SIZE unset or 1: a single process, nothing initialised. Otherwise the default process group is
        initialised (``env://``: MASTER_ADDR / MASTER_PORT from the environment) with NCCL when ``device`` is a CUDA
        device — this process then uses, and makes current, GPU ``LOCAL_RANK`` — and Gloo otherwise; a group that is
        already initialised is reused if it matches. The group is destroyed at interpreter exit (or by
        :meth:`shutdown`).
        """
        world = _env_int("WORLD_SIZE")
        if world is None or world == 1:
            return cls()
        if world < 1:
            raise ValueError(f"environment variable WORLD_SIZE={world} must be >= 1")
        rank, local_rank = _env_int("RANK"), _env_int("LOCAL_RANK")
        if rank is None or local_rank is None:
            raise ValueError(
                f"WORLD_SIZE={world} but RANK or LOCAL_RANK is not set; launch data-parallel training with torchrun"
            )
        if not torch_dist.is_available():
            raise G1StackError("this torch build has no torch.distributed; data-parallel training needs it")
        dev = torch.device(device)
        if dev.type == "cuda":
            backend = BACKEND_CUDA
            if not torch.cuda.is_available() or local_rank >= torch.cuda.device_count():
                raise G1StackError(
                    f"rank {rank} needs GPU {local_rank} (LOCAL_RANK) but {torch.cuda.device_count()} are visible; "
                    "start at most one worker per GPU (--nproc_per_node)"
                )
            if dev.index is not None and dev.index != local_rank:
                raise SpecError(
                    "device",
                    f"{str(dev)!r} pins every worker to one GPU; give 'cuda' so worker LOCAL_RANK={local_rank} "
                    f"uses cuda:{local_rank}",
                )
            comm_device = torch.device("cuda", local_rank)
            torch.cuda.set_device(comm_device)
        else:
            backend = BACKEND_CPU
            comm_device = torch.device("cpu")
        owns = False
        if torch_dist.is_initialized():
            found = (torch_dist.get_rank(), torch_dist.get_world_size())
            if found != (rank, world):
                raise G1StackError(
                    f"the process group is already initialised as (rank, world_size) {found}, the environment "
                    f"says {(rank, world)}"
                )
            backend = str(torch_dist.get_backend())
        else:
            missing = [name for name in ("MASTER_ADDR", "MASTER_PORT") if not os.environ.get(name)]
            if missing:
                raise ValueError(f"WORLD_SIZE={world} but {', '.join(missing)} is not set; launch with torchrun")
            torch_dist.init_process_group(
                backend=backend, rank=rank, world_size=world, device_id=comm_device if backend == BACKEND_CUDA else None
            )
            owns = True
            atexit.register(_destroy_process_group)
        return cls(rank, world, local_rank, backend, comm_device, owns)

    # -- where this process stands ---------------------------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """True when more than one process trains (the collectives do something)."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """True on rank 0, the only rank that writes logs and checkpoints."""
        return self.rank == 0

    def resolve_device(self, device: str | torch.device) -> torch.device:
        """The training device of this rank: ``device`` itself for a single process, cuda:<local_rank> for "cuda"
        in a data-parallel run (an index other than LOCAL_RANK is refused)."""
        dev = torch.device(device)
        if not self.enabled or dev.type != "cuda":
            return dev
        if dev.index is not None and dev.index != self.local_rank:
            raise SpecError("device", f"{str(dev)!r} on worker LOCAL_RANK={self.local_rank}; give 'cuda' without index")
        return torch.device("cuda", self.local_rank)

    def shutdown(self) -> None:
        """Destroy the process group if :meth:`from_env` created it (also done at interpreter exit)."""
        if self.owns_group:
            _destroy_process_group()

    # -- collectives (all ranks must call them, in the same order) -------------------------------------------------

    def barrier(self) -> None:
        """Wait until every rank gets here."""
        if self.enabled:
            torch_dist.barrier()

    def broadcast_object(self, obj: Any) -> Any:
        """Rank 0's ``obj`` (picklable) on every rank."""
        if not self.enabled:
            return obj
        box = [obj]
        torch_dist.broadcast_object_list(box, src=0, device=self.comm_device)
        return box[0]

    def all_gather_object(self, obj: Any) -> list[Any]:
        """Every rank's ``obj`` (picklable), in rank order, on every rank."""
        if not self.enabled:
            return [obj]
        out: list[Any] = [None] * self.world_size
        torch_dist.all_gather_object(out, obj)
        return out

    @torch.no_grad()
    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Overwrite every parameter and buffer of ``module`` with rank 0's, in place."""
        if not self.enabled:
            return
        for tensor in module.state_dict().values():  # detached aliases of the parameters and buffers
            torch_dist.broadcast(tensor, src=0)

    def all_reduce_mean(self, value: torch.Tensor) -> torch.Tensor:
        """The mean over ranks of a tensor, in float64 (a new tensor). Shape: unchanged."""
        out = value.detach().to(torch.float64).clone()
        if self.enabled:
            torch_dist.all_reduce(out, op=torch_dist.ReduceOp.SUM)
            out /= self.world_size
        return out

    @torch.no_grad()
    def all_reduce_gradients(self, parameters: Iterable[torch.nn.Parameter]) -> None:
        """Replace each parameter's gradient by its mean over ranks (one all-reduce of a flat buffer).

        Parameters without a gradient are skipped; they are the same on every rank because every rank evaluates the
        same loss graph.
        """
        if not self.enabled:
            return
        grads = [p.grad for p in parameters if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        torch_dist.all_reduce(flat, op=torch_dist.ReduceOp.SUM)
        flat /= self.world_size
        offset = 0
        for g in grads:  # per parameter tensor (a handful), not per element
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()

    @torch.no_grad()
    def update_normalizers(self, policy: ActorCritic, obs: torch.Tensor, critic_obs: torch.Tensor) -> None:
        """``policy.update_normalizers`` with the batch statistics merged over ranks: every rank's normalisers take
        in all ranks' observations of this step (one all-gather for both normalisers).

        A single process calls ``policy.update_normalizers`` itself. Shapes: (B, obs_dim), (B, critic_obs_dim).
        """
        if not self.enabled:
            policy.update_normalizers(obs, critic_obs)
            return
        pairs = [
            (norm, x)
            for norm, x in ((policy.actor_normalizer, obs), (policy.critic_normalizer, critic_obs))
            if isinstance(norm, EmpiricalNormalizer) and _takes_updates(norm)
        ]
        if not pairs:
            return
        parts: list[torch.Tensor] = []
        for norm, x in pairs:
            if x.shape[1:] != norm.shape:
                raise ValueError(f"EmpiricalNormalizer expects samples of shape {norm.shape}, got {tuple(x.shape)}")
            count, mean, var = batch_moments(x)
            parts += [count.reshape(1), mean.reshape(-1), var.reshape(-1)]
        local = torch.cat(parts).to(self.comm_device)  # [m, mean (D), var (D)] per normaliser, float64
        gathered = [torch.empty_like(local) for _ in range(self.world_size)]
        torch_dist.all_gather(gathered, local)
        stacked = torch.stack(gathered).to(obs.device)  # (K, L)
        offset = 0
        for norm, _ in pairs:
            d = math.prod(norm.shape)
            counts = stacked[:, offset]
            means = stacked[:, offset + 1 : offset + 1 + d].reshape(-1, *norm.shape)
            variances = stacked[:, offset + 1 + d : offset + 1 + 2 * d].reshape(-1, *norm.shape)
            offset += 1 + 2 * d
            merge_into_normalizer(norm, *merge_moments(counts, means, variances))


def _destroy_process_group() -> None:
    if torch_dist.is_available() and torch_dist.is_initialized():
        torch_dist.destroy_process_group()
