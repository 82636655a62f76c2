"""The learning benchmark during training: :class:`EvalCallback` evaluates the policy being trained every few
iterations and appends one line per evaluation to ``<run>/eval.jsonl``."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.train.eval.errors import EvalError
from g1stack.train.eval.metrics import eval_env_config, evaluate
from g1stack.train.run_log import keep_rows_through

if TYPE_CHECKING:
    from g1stack.train.env.tracking_env import TrackingEnv
    from g1stack.train.training import TrainConfig

EVAL_FILE = "eval.jsonl"
"""The learning-benchmark log of :class:`EvalCallback`, in the run folder."""

EVAL_SEED_OFFSET = 10_000
""":class:`EvalCallback`'s eval seed is the run's seed + this, so its draws never replay the training env's."""


class EvalCallback:
    """An ``OnPolicyRunner.iteration_callbacks`` entry: every ``every`` iterations, evaluate the current policy.

    The policy's deterministic action (``act_inference``, no grad) runs ``episodes`` episodes on the callback's own
    eval env (:func:`eval_env_config` of ``cfg.env``: the training randomisation, pushes off, seed = run seed +
    :data:`EVAL_SEED_OFFSET`, the same draws at every evaluation so the rows compare). Each evaluation appends a
    row ``{iteration, env_steps, elapsed_s, eval_s, success_rate, fall_rate, body_pos_error_m, root_pos_error_m,
    joint_error_rad}`` (mean errors, m and rad; ``elapsed_s``: the training time so far, evaluations excluded) to
    ``<run>/eval.jsonl`` and, when the runner logs to TensorBoard, scalars ``eval/<key>``. On a resumed run, rows
    past the checkpoint's iteration are dropped first. In a data-parallel run only rank 0 evaluates. Call
    :meth:`close` at the end (frees the env).
    """

    METRICS = ("success_rate", "fall_rate", "body_pos_error_m", "root_pos_error_m", "joint_error_rad")

    def __init__(self, cfg: TrainConfig, runner: Any, every: int, episodes: int, *, seed: int | None = None) -> None:
        for label, value in (("every", every), ("episodes", episodes)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise EvalError(f"EvalCallback {label} must be an integer >= 1, got {value!r}")
        self.cfg = cfg
        self.runner = runner
        self.every = every
        self.episodes = episodes
        self.seed = cfg.runner.seed + EVAL_SEED_OFFSET if seed is None else seed
        self.path = Path(runner.run_dir) / EVAL_FILE
        self.env: TrackingEnv | None = None
        dist = getattr(runner, "dist", None)
        self.is_main = bool(getattr(dist, "is_main", True))
        """Data-parallel runs: only rank 0 evaluates and writes (the other ranks wait for it at the next step)."""
        if self.is_main:
            keep_rows_through(self.path, int(getattr(runner, "iteration", 0)))

    def __call__(self, iteration: int, row: Mapping[str, Any]) -> None:
        if iteration % self.every != 0 or not self.is_main:
            return
        t0 = time.perf_counter()
        report = self.evaluate_now()
        metrics = {
            "success_rate": report["success_rate"],
            "fall_rate": report["fall_rate"],
            "body_pos_error_m": report["body_pos_error_m"]["mean"],
            "root_pos_error_m": report["root_pos_error_m"]["mean"],
            "joint_error_rad": report["joint_error_rad"]["mean"],
        }
        line = {
            "iteration": int(iteration),
            "env_steps": int(row.get("env_steps", getattr(self.runner, "env_steps", 0))),
            "elapsed_s": float(row.get("elapsed_s", getattr(self.runner, "elapsed_s", 0.0))),
            "eval_s": time.perf_counter() - t0,
            **metrics,
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")
        if getattr(self.runner, "tensorboard", False):
            writer = self.runner._tensorboard_writer()
            for key, value in metrics.items():
                if value is not None:
                    writer.add_scalar(f"eval/{key}", value, iteration)

    def evaluate_now(self) -> dict[str, Any]:
        """The :func:`evaluate` report of the runner's current policy on the eval env."""
        import torch

        if self.env is None:
            from g1stack.train.env.tracking_env import TrackingEnv

            self.env = TrackingEnv(eval_env_config(self.cfg.env, num_envs=self.episodes, seed=self.seed))
        policy = self.runner.policy
        param = next(policy.parameters())

        def act(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                x = torch.from_numpy(np.asarray(obs, dtype=np.float32)).to(param.device, param.dtype)
                return policy.act_inference(x).cpu().numpy()

        return evaluate(act, self.env, seed=self.seed)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None
