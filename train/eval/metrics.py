"""Batched evaluation on the training env: the eval env's config, one episode per env, and the report.

:func:`evaluate` runs ONE episode per env of a :class:`~g1stack.train.env.tracking_env.TrackingEnv` built by
:func:`eval_env_config`: every episode starts at frame 0 in the reference state (no reset noise), the domain
randomisation is the training one by default (fresh draws from the eval seed, pushes off unless asked), and an
episode runs until it terminates or the clip ends (+ the env's hold). The env's auto-resets after that first
episode are ignored.

What an episode measures (clip of K rows; the tick after policy step k is row k):

- **success**: the episode did not terminate at any row up to the clip's last one (row K − 1) and reached it. A
  termination during the hold after the clip's end is a fall but not a failure.
- **fall**: the episode terminated (any trigger of the env's TerminationConfig), at any time.
- **errors**: the time average, over the rows 1 … min(T, K − 1) the episode reached (T: its last tick; row 0 is
  the reference state itself), of :func:`~g1stack.train.env.rewards.tracking_errors`: the mean body position error
  (MPJPE over the tracked bodies, global, m) and the same against the re-anchored targets (m), the root position
  (m) and orientation (rad) errors, the mean joint-angle error (rad). They are read from the env's
  ``last_errors``, which the env computes before its auto-reset, so the row at which an episode terminates counts.
  The per-joint and per-body breakdowns are read from the env's state after the step, which for an env that has
  just finished is already the next episode's: they leave out that one final row.

The report of :func:`evaluate` (JSON-ready; NaN written as null):

=============================  ==================================================================================
key                            meaning
=============================  ==================================================================================
``num_episodes``               episodes run (= envs)
``success_rate``               fraction of episodes that succeeded
``fall_rate``                  fraction of episodes that terminated
``timeout_rate``               fraction cut by the env's time-out before the clip's end (0 with eval_env_config)
``mean_episode_length_s``      mean episode length, s (also ``mean_episode_length_steps``, policy steps)
``body_pos_error_m``           {mean, median, p90} over episodes of the episode's time-averaged error, m
``body_pos_rel_error_m``       the same against the re-anchored targets (BeyondMimic's relative bodies), m
``root_pos_error_m``           root (pelvis) position error, m
``root_rot_error_rad``         root orientation error, rad
``joint_error_rad``            mean joint-angle error, rad
``per_joint_error_rad``        {joint: mean over episodes of its time-averaged error}, rad (robot joint order)
``per_body_error_m``           {body: the same for each tracked body's position}, m
``per_clip``                   {clip: {episodes, success_rate, fall_rate, body_pos_error_m}} (means)
``episodes``                   one entry per episode: clip, success, fell, length_steps, rows, the five errors
``control_dt``, ``title``      policy period (s); a one-line title (clips, episodes) for the plots
=============================  ==================================================================================

:func:`~g1stack.train.eval.onnx_eval.evaluate_onnx` adds ``policy``, ``motion``, ``randomization``, ``pushes``,
``seed`` and ``env_config`` (where the env settings came from). :class:`~g1stack.train.eval.callback.EvalCallback`
evaluates the policy being trained every few iterations and appends one line per evaluation to ``<run>/eval.jsonl``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.contract.dataclass_io import json_float
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import DomainRandomizationConfig, PushConfig, dr_preset
from g1stack.train.env.rewards import tracking_errors
from g1stack.train.eval.errors import EvalError

if TYPE_CHECKING:
    from g1stack.train.env.tracking_env import TrackingEnv
    from g1stack.train.eval.recorder import EpisodeRecorder

EVAL_MAX_EPISODE_S = 3600.0
"""Time-out of the eval env, s: an evaluation episode ends at the clip's end + hold; the training time-out
(``max_episode_s``, 10 s by default) would cut a longer clip short."""

ERROR_KEYS: dict[str, str] = {
    "body_pos_error_m": "body_pos",
    "body_pos_rel_error_m": "body_pos_rel",
    "root_pos_error_m": "root_pos",
    "root_rot_error_rad": "root_rot",
    "joint_error_rad": "joint_pos",
}
"""Report key → key of :func:`~g1stack.train.env.rewards.tracking_errors` (the (N,) errors)."""


def eval_env_config(
    train_env_cfg: TrackingEnvConfig,
    *,
    num_envs: int,
    seed: int,
    randomization: DomainRandomizationConfig | str | None = None,
    pushes: bool = False,
) -> TrackingEnvConfig:
    """The training env's config as an evaluation config: ``num_envs`` episodes from frame 0, no reset noise.

    ``randomization``: None = as trained, else a DomainRandomizationConfig or a preset name (``DR_PRESETS``); the
    draws come from ``seed``. Pushes are off unless ``pushes`` (then the config's push term, or the default
    PushConfig when it has none). The time-out is :data:`EVAL_MAX_EPISODE_S`: episodes end at the clip's end + hold.
    """
    if isinstance(randomization, str):
        try:
            randomization = dr_preset(randomization)
        except ValueError as exc:
            raise EvalError(str(exc)) from None
    dr = train_env_cfg.randomization if randomization is None else randomization
    if not pushes:
        dr = dataclasses.replace(dr, push=None)
    elif dr.push is None:
        dr = dataclasses.replace(dr, push=PushConfig())
    return dataclasses.replace(
        train_env_cfg,
        num_envs=num_envs,
        seed=seed,
        start_mode="start",
        reset_noise=None,
        randomization=dr,
        max_episode_s=max(train_env_cfg.max_episode_s, EVAL_MAX_EPISODE_S),
    )


def evaluate(
    act: Callable[[np.ndarray], np.ndarray],
    env: TrackingEnv,
    *,
    seed: int | None = None,
    progress: bool = False,
    recorder: EpisodeRecorder | None = None,
) -> dict[str, Any]:
    """One episode per env of ``env`` with the policy ``act``; the report of the module docstring.

    ``act`` maps observations (N, obs_dim) float32 to raw actions (N, num_actions), batched over every env (envs
    whose episode has ended keep being stepped, and their results ignored). ``seed`` reseeds the env's reset draws
    (None: the env's generator as it is). ``progress``: a tqdm bar over the policy steps. ``recorder``: keeps one
    env's episode for a replay (None: nothing recorded, the loop does no extra work).

    The env must start every episode at frame 0 without noise: build its config with :func:`eval_env_config`.
    """
    from tqdm import tqdm

    cfg = env.cfg
    if cfg.start_mode != "start" or cfg.reset_noise is not None:
        raise EvalError(
            f"evaluate needs an env whose episodes start at frame 0 without noise (start_mode 'start', reset_noise "
            f"None), got start_mode {cfg.start_mode!r} and reset_noise {cfg.reset_noise!r}; build its config with "
            "eval_env_config(train_cfg.env, num_envs=..., seed=...)"
        )
    n, num_actions = env.num_envs, env.num_actions
    obs, _ = env.reset(seed=seed)
    clip_ids = env.clip_ids.copy()
    rows = env.reference.num_ticks[clip_ids]  # K per episode. Shape: (N,)
    hold = round(cfg.hold_after_end_s / cfg.control_dt)
    time_out = max(1, round(cfg.max_episode_s / cfg.control_dt))
    max_steps = max(1, min(int(rows.max()) - 1 + hold, time_out))  # the env truncates every episode by then
    joint_names = tuple(env.robot.joint_names)
    body_names = tuple(env.bodies.names)

    running = np.ones(n, dtype=bool)
    length = np.zeros(n, dtype=np.int64)  # policy steps of each episode (its last tick T)
    terminated = np.zeros(n, dtype=bool)
    sums = {key: np.zeros(n) for key in ERROR_KEYS}  # Σ over the rows counted, in each error's unit
    counted = np.zeros(n, dtype=np.int64)
    joint_sum = np.zeros((n, len(joint_names)))  # rad
    body_sum = np.zeros((n, len(body_names)))  # m
    detail_counted = np.zeros(n, dtype=np.int64)
    if recorder is not None:
        recorder.begin(env, max_steps)

    with tqdm(total=max_steps, disable=not progress, unit="step", desc="eval", dynamic_ncols=True) as bar:
        for _ in range(max_steps):
            actions = np.asarray(act(obs))
            if actions.shape != (n, num_actions):
                raise EvalError(f"the policy returned actions of shape {actions.shape}, expected ({n}, {num_actions})")
            result = env.step(actions)
            done = result.terminated | result.truncated
            length += running
            in_clip = running & (length <= rows - 1)
            last = env.last_errors  # computed before the auto-reset: valid for the envs that just finished too
            for key, source in ERROR_KEYS.items():
                sums[key] += np.where(in_clip, last[source], 0.0)
            counted += in_clip
            fresh = in_clip & ~done  # the state is still this episode's
            if fresh.any():
                errors = tracking_errors(env.reference_now, env.robot_state_now, env.bodies)
                joint_sum[fresh] += errors["joint_pos_per_joint"][fresh]
                body_sum[fresh] += errors["body_pos_per_body"][fresh]
                detail_counted += fresh
            if recorder is not None:
                recorder.after_step(env, running, done)
            ended = running & done
            terminated[ended] = result.terminated[ended]
            running &= ~done
            obs = result.obs
            bar.update(1)
            if not running.any():
                break
    if running.any():
        raise EvalError(
            f"{int(running.sum())} of {n} episodes were still running after {max_steps} steps (clip end + hold); "
            "the env did not end them"
        )

    with np.errstate(invalid="ignore", divide="ignore"):
        episode_errors = {key: s / counted for key, s in sums.items()}  # NaN where no row was counted
        joint_mean = joint_sum / detail_counted[:, None]
        body_mean = body_sum / detail_counted[:, None]
    success = np.where(terminated, length > rows - 1, length >= rows - 1)
    timed_out = ~terminated & (length < rows - 1)
    clip_names = [c.name for c in env.reference.clips]
    report: dict[str, Any] = {
        "num_episodes": n,
        "success_rate": float(success.mean()),
        "fall_rate": float(terminated.mean()),
        "timeout_rate": float(timed_out.mean()),
        "mean_episode_length_s": float(length.mean() * cfg.control_dt),
        "mean_episode_length_steps": float(length.mean()),
    }
    for key, values in episode_errors.items():
        report[key] = _summary(values)
    report["per_joint_error_rad"] = {
        name: json_float(v) for name, v in zip(joint_names, _nanmean0(joint_mean), strict=True)
    }
    report["per_body_error_m"] = {name: json_float(v) for name, v in zip(body_names, _nanmean0(body_mean), strict=True)}
    per_clip: dict[str, Any] = {}
    for c, name in enumerate(clip_names):
        mask = clip_ids == c
        if mask.any():
            per_clip[name] = {
                "episodes": int(mask.sum()),
                "success_rate": float(success[mask].mean()),
                "fall_rate": float(terminated[mask].mean()),
                "body_pos_error_m": json_float(_nanmean(episode_errors["body_pos_error_m"][mask])),
            }
    report["per_clip"] = per_clip
    report["episodes"] = [
        {
            "clip": clip_names[int(clip_ids[i])],
            "success": bool(success[i]),
            "fell": bool(terminated[i]),
            "length_steps": int(length[i]),
            "rows": int(rows[i]),
            **{key: json_float(episode_errors[key][i]) for key in ERROR_KEYS},
        }
        for i in range(n)
    ]
    report["control_dt"] = float(cfg.control_dt)
    report["title"] = f"{', '.join(per_clip)}, {n} episodes"
    return report


def _nanmean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else math.nan


def _nanmean0(values: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of the finite entries (NaN where a column has none). Shape: (N, M) → (M,)."""
    ok = np.isfinite(values)
    total = np.where(ok, values, 0.0).sum(axis=0)
    count = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _summary(values: np.ndarray) -> dict[str, float | None]:
    """Mean, median and 90th percentile over the episodes that counted a row (None when none did)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return {"mean": None, "median": None, "p90": None}
    return {
        "mean": float(finite.mean()),
        "median": float(np.median(finite)),
        "p90": float(np.percentile(finite, 90.0)),
    }
