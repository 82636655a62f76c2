"""Evaluation of trained tracking policies: batched episodes on the training env, and sim2sim through the daemon.

Two evaluations, one report format each:

- :func:`evaluate` (and :func:`evaluate_onnx` for an exported policy or a run folder) runs ONE episode per env of a
  :class:`~g1stack.train.env.tracking_env.TrackingEnv` built by :func:`eval_env_config`: every episode starts at
  frame 0 in the reference state (no reset noise), the domain randomisation is the training one by default (fresh
  draws from the eval seed, pushes off unless asked), and an episode runs until it terminates or the clip ends
  (+ the env's hold). The env's auto-resets after that first episode are ignored.
- :func:`sim2sim_eval` runs the exported ONNX in the deploy daemon against the MuJoCo sim backend (real time,
  headless: STAND, then RUN), optionally on a robot the policy never saw (:data:`PERTURBATION_KEYS`: heavier
  links, other foot friction, other motor gains and strength, command latency), and returns the daemon's
  sim2sim report.

One module per part (``g1stack eval`` itself is ``train/eval_cli.py``):

==================  ================================================================================================
module              what it holds
==================  ================================================================================================
``metrics``         :func:`eval_env_config`, :func:`evaluate`: the batched episodes and the report (what an episode
                    measures, every report key)
``recorder``        :class:`EpisodeRecorder`: one env's episode kept for a replay, saved or rendered
``policy_files``    :func:`resolve_policy`: the ONNX and config.yaml a policy argument names
``onnx_eval``       :func:`evaluate_onnx`: an exported policy on the training env, checked against its contract
``callback``        :class:`EvalCallback`: the learning benchmark during training (``<run>/eval.jsonl``)
``sim2sim``         :func:`sim2sim_eval`, :func:`parse_perturbation`: the daemon on a (perturbed) MuJoCo robot
``errors``          :class:`EvalError`
==================  ================================================================================================
"""

from __future__ import annotations

from g1stack.train.eval.callback import EVAL_FILE, EVAL_SEED_OFFSET, EvalCallback
from g1stack.train.eval.errors import EvalError
from g1stack.train.eval.metrics import ERROR_KEYS, EVAL_MAX_EPISODE_S, eval_env_config, evaluate
from g1stack.train.eval.onnx_eval import RANDOMIZATIONS, check_env_matches_policy, evaluate_onnx
from g1stack.train.eval.policy_files import resolve_policy
from g1stack.train.eval.recorder import EpisodeRecorder
from g1stack.train.eval.sim2sim import (
    PERTURBATION_KEYS,
    parse_perturbation,
    perturbation_options,
    sim2sim_config,
    sim2sim_eval,
)

__all__ = [
    "ERROR_KEYS",
    "EVAL_FILE",
    "EVAL_MAX_EPISODE_S",
    "EVAL_SEED_OFFSET",
    "PERTURBATION_KEYS",
    "RANDOMIZATIONS",
    "EpisodeRecorder",
    "EvalCallback",
    "EvalError",
    "check_env_matches_policy",
    "eval_env_config",
    "evaluate",
    "evaluate_onnx",
    "parse_perturbation",
    "perturbation_options",
    "resolve_policy",
    "sim2sim_config",
    "sim2sim_eval",
]
