"""``g1stack bench train``: what the training env costs over bare physics, how fast a run learned, sim2sim figures.

``run(...) -> dict`` (JSON-ready; ratios measured side by side in one process, never one absolute time: the
machines are shared and noisy):

1. **Env throughput** (``env_throughput``): the full :class:`TrackingEnv` policy step — action latency, PD targets,
   physics (``decimation`` substeps), domain randomisation, observations, rewards, terminations and auto-resets;
   actions are small Gaussian noise (σ = ``ACTION_NOISE`` raw units) so envs fall and reset as in early training —
   against bare :class:`RolloutPhysics` stepping of the SAME models (the env's own per-env randomised models: G1 +
   tracking sensors) with the same N, threads and substeps, replaying the states and ctrls the env's physics call
   received (recorded during the env's block, ~50 kB copied per step), so both sides simulate the same motion —
   falls, contacts and resets included — and the ratio isolates what the env adds around the physics (actions,
   randomisation, observations, rewards, terminations, resets). The two sides run interleaved in blocks
   of ``BLOCK_STEPS`` steps (A, B, A, B, …), the same number of steps each, until their timed steps add up to
   ``seconds``; every step is timed. Reported per side:
   ``median_ms`` and ``p99_ms`` of the per-step time, ``policy_steps_per_s`` = N / median; and
   ``ratio_of_medians`` = bare median / env median = env steps/s ÷ bare steps/s (goal ≥ ``GOAL_RATIO``). The env
   side also reports ``physics_mean_ms`` (its own physics call per step) and ``physics_share`` (that call's share
   of the env step time), which split the ratio into dynamics (the env's states — moving, falling, resetting —
   may step slower than a standing robot) and the env's own work around the physics; ``resets`` counts the envs
   that finished (terminated or truncated) during the timed steps.
2. **Learning** (``learning``, with ``run_dir``): from ``RUN/eval.jsonl`` (rows ``{iteration, env_steps,
   elapsed_s, success_rate, body_pos_error_m, ...}``, written during training by the evaluation callback), the
   first row with success_rate ≥ ``SUCCESS_RATE_MIN`` and body_pos_error_m ≤ ``BODY_POS_ERROR_MAX_M``: its
   iteration, env_steps and elapsed_s (null when never reached, with the best figures so far).
3. **sim2sim** (``sim2sim``, with ``compare``): for two runs (typically with and without the actuator + latency
   randomisation terms), the figures of every ``RUN/sim2sim/*.json``, ``RUN/sim2sim/*/report.json``,
   ``RUN/eval*.json``, ``RUN/eval/*.json`` and ``RUN/eval/sim2sim/report.json`` (where ``g1stack eval RUN
   [--sim2sim]`` and ``g1stack deploy --report RUN/sim2sim`` write) flattened to dotted keys, side by side for the
   files and keys both runs have. Nothing is evaluated here: run the evaluations first (docs/train.md).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.contract.timing_stats import median_p99

GOAL_RATIO = 0.85
"""Env policy steps/s over bare physics steps/s that the issue asks for."""
BLOCK_STEPS = 20
"""Steps per interleaved block (each side): long enough to amortise the switch, short enough to share the noise."""
WARMUP_STEPS = 5
"""Untimed steps per side before the first block (first touch of buffers, thread pool start)."""
ACTION_NOISE = 0.1
"""Standard deviation of the random raw actions, raw action units (≈ 0.1 of a joint's action scale)."""
SUCCESS_RATE_MIN = 0.9
"""Learning criterion: fraction of evaluation episodes that track the clip to its end without a termination."""
BODY_POS_ERROR_MAX_M = 0.05
"""Learning criterion: mean tracked-body position error, m."""
EVAL_LOG = "eval.jsonl"
"""Evaluation rows written during training, in the run folder."""


def _stats_ms(ns: np.ndarray) -> dict[str, float]:
    return median_p99(ns, "ms")


# -- 1. env throughput ----------------------------------------------------------------------------------------------


def measure_env_throughput(
    num_envs: int = 64,
    threads: int | None = None,
    seconds: float = 10.0,
    *,
    motion: str = "arm_wave",
    seed: int = 0,
    policy: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Full TrackingEnv steps vs bare RolloutPhysics steps of the same model, interleaved (see the module text).

    ``seconds``: timed steps of both sides together, s (plus a few seconds to build the env).
    ``policy``: an exported ONNX policy that picks the actions (its own motion) instead of noise — the regime of
    late training, where episodes run long and resets are rare; its inference is not timed.
    """
    from g1stack.train.env.config import TrackingEnvConfig
    from g1stack.train.env.physics import RolloutPhysics
    from g1stack.train.env.tracking_env import TrackingEnv

    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if not (math.isfinite(seconds) and seconds > 0.0):
        raise ValueError(f"seconds must be a positive duration, got {seconds}")
    nthread = threads if threads is not None else (os.cpu_count() or 1)
    act = None
    if policy is not None:
        import onnxruntime as ort

        from g1stack.deploy.policy_runtime import read_policy_spec

        spec = read_policy_spec(policy)
        if spec.motion is None:
            raise ValueError(f"{policy}: not a tracking policy (no MotionRef); give a policy with a motion")
        motion = str(Path(policy).parent / f"{spec.motion.id}.npz")
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        session = ort.InferenceSession(str(policy), options, providers=["CPUExecutionProvider"])

        def act(obs: np.ndarray) -> np.ndarray:
            return session.run([spec.onnx_output_name], {spec.onnx_input_name: obs})[0]

    cfg = TrackingEnvConfig(motions=(motion,), num_envs=num_envs, num_threads=nthread, seed=seed)
    env = TrackingEnv(cfg)
    # The bare side steps the env's own (randomised) models, from the very states and with the very ctrls the
    # env's physics call got, recorded as the env ran: the same dynamics (falls and contacts included), so the
    # ratio measures only what the env adds around the physics. (Stepping never writes into a model.)
    bare = RolloutPhysics(list(env.models), nthread=nthread)
    try:
        rng = np.random.default_rng(seed)
        # A pool of noise actions drawn up front: the draw is not part of the env's cost.
        pool = rng.normal(0.0, ACTION_NOISE, size=(16, num_envs, env.num_actions))
        obs, _ = env.reset(seed=seed)

        def next_action(k: int) -> np.ndarray:
            return pool[k % len(pool)] if act is None else act(obs)

        decimation = cfg.decimation
        clock = time.perf_counter_ns
        inner_step = env.physics.step
        physics_ns = [0]
        recorded: list[tuple[np.ndarray, np.ndarray]] = []

        def recording_step(ctrl_: np.ndarray, nstep: int) -> None:
            recorded.append((env.physics.state, ctrl_.copy()))  # ~50 kB copied: µs against a ms-long step
            t = clock()
            inner_step(ctrl_, nstep)
            physics_ns[0] += clock() - t

        env.physics.step = recording_step  # type: ignore[method-assign]
        for i in range(WARMUP_STEPS):
            obs = env.step(next_action(i)).obs
        for state, ctrl in recorded:
            bare.restore_state(state)
            bare.step(ctrl, decimation)
        recorded.clear()
        physics_ns[0] = 0

        budget_ns = seconds * 1e9
        env_ns: list[int] = []
        bare_ns: list[int] = []
        env_total = bare_total = 0
        resets = 0
        k = 0
        # Equal step counts on both sides, interleaved to the end: the noise of the machine hits both alike.
        while env_total + bare_total < budget_ns:
            for _ in range(BLOCK_STEPS):
                action = next_action(k)  # not timed: the policy's inference is not the env's cost
                t0 = clock()
                result = env.step(action)
                dt = clock() - t0
                obs = result.obs
                env_ns.append(dt)
                env_total += dt
                resets += int(np.count_nonzero(result.terminated | result.truncated))
                k += 1
            for state, ctrl in recorded:
                bare.restore_state(state)
                t0 = clock()
                bare.step(ctrl, decimation)
                dt = clock() - t0
                bare_ns.append(dt)
                bare_total += dt
            recorded.clear()
        env_arr, bare_arr = np.asarray(env_ns), np.asarray(bare_ns)
    finally:
        bare.close()
        env.close()
    env_stats, bare_stats = _stats_ms(env_arr), _stats_ms(bare_arr)
    env_stats.update(steps=int(env_arr.size), policy_steps_per_s=num_envs / (env_stats["median_ms"] / 1e3),
                     resets=resets, physics_share=physics_ns[0] / max(int(env_arr.sum()), 1),
                     physics_mean_ms=physics_ns[0] / max(env_arr.size, 1) / 1e6)  # fmt: skip
    bare_stats.update(steps=int(bare_arr.size), policy_steps_per_s=num_envs / (bare_stats["median_ms"] / 1e3))
    ratio = bare_stats["median_ms"] / env_stats["median_ms"]
    return {
        "num_envs": num_envs,
        "threads": int(min(nthread, num_envs)),
        "decimation": decimation,
        "seconds": seconds,
        "block_steps": BLOCK_STEPS,
        "actions": "noise" if policy is None else f"policy {Path(policy).name} (motion {motion})",
        "action_noise": ACTION_NOISE if policy is None else None,
        "env": env_stats,
        "bare_physics": bare_stats,
        "ratio_of_medians": ratio,
        "goal_ratio": GOAL_RATIO,
        "meets_goal": bool(ratio >= GOAL_RATIO),
    }


# -- 2. learning ----------------------------------------------------------------------------------------------------


def read_eval_log(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of an ``eval.jsonl`` (a last line cut short by a kill is ignored; any other bad line raises)."""
    from g1stack.contract.errors import G1StackError

    path = Path(path)
    if not path.is_file():
        raise G1StackError(
            f"{path}: no evaluation log; it is written during training by the evaluation callback (docs/train.md)"
        )
    lines = path.read_text(encoding="utf-8").splitlines()
    rows: list[dict[str, Any]] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):
                break  # torn by a kill while appending
            raise G1StackError(f"{path}:{number}: not a JSON line") from None
        if not isinstance(row, dict):
            raise G1StackError(f"{path}:{number}: expected a JSON object, got {type(row).__name__}")
        rows.append(row)
    return rows


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def time_to_criterion(
    rows: Sequence[dict[str, Any]],
    success_rate_min: float = SUCCESS_RATE_MIN,
    body_pos_error_max_m: float = BODY_POS_ERROR_MAX_M,
) -> dict[str, Any]:
    """The first evaluation row that meets both criteria (rows in file order; rows lacking a figure never meet).

    Returns ``reached``, ``iteration``, ``env_steps``, ``elapsed_s`` (None when never reached), ``evaluations``
    (rows read), the criterion, and ``best``: the highest success_rate and lowest body_pos_error_m of any row,
    with the iteration of each.
    """
    first = None
    best_sr: tuple[float, Any] | None = None
    best_err: tuple[float, Any] | None = None
    for row in rows:
        sr, err = _finite(row.get("success_rate")), _finite(row.get("body_pos_error_m"))
        if sr is not None and (best_sr is None or sr > best_sr[0]):
            best_sr = (sr, row.get("iteration"))
        if err is not None and (best_err is None or err < best_err[0]):
            best_err = (err, row.get("iteration"))
        meets = sr is not None and err is not None and sr >= success_rate_min and err <= body_pos_error_max_m
        if first is None and meets:
            first = row
    return {
        "criterion": {"success_rate_min": success_rate_min, "body_pos_error_m_max": body_pos_error_max_m},
        "evaluations": len(rows),
        "reached": first is not None,
        "iteration": None if first is None else first.get("iteration"),
        "env_steps": None if first is None else first.get("env_steps"),
        "elapsed_s": None if first is None else first.get("elapsed_s"),
        "best": {
            "success_rate": None if best_sr is None else best_sr[0],
            "success_rate_iteration": None if best_sr is None else best_sr[1],
            "body_pos_error_m": None if best_err is None else best_err[0],
            "body_pos_error_m_iteration": None if best_err is None else best_err[1],
        },
    }


def learning_report(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """:func:`time_to_criterion` of ``run_dir/eval.jsonl``, with the run folder."""
    run_dir = Path(run_dir)
    return {"run": str(run_dir), **time_to_criterion(read_eval_log(run_dir / EVAL_LOG))}


# -- 3. sim2sim comparison ------------------------------------------------------------------------------------------


def flatten_figures(data: Any, prefix: str = "", depth: int = 4) -> dict[str, float | bool]:
    """Numeric and boolean leaves of a JSON document as ``{"a.b.c": value}`` (lists and strings are skipped;
    non-finite numbers too). Nesting deeper than ``depth`` levels is cut."""
    out: dict[str, float | bool] = {}
    if isinstance(data, dict) and depth > 0:
        for key, value in data.items():
            out.update(flatten_figures(value, f"{prefix}.{key}" if prefix else str(key), depth - 1))
    elif isinstance(data, bool):
        out[prefix] = data
    elif (number := _finite(data)) is not None:
        out[prefix] = number
    return out


def run_figures(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The evaluation and sim2sim JSON files of one run, flattened (see the module text), and its DR terms."""
    from g1stack.contract.errors import G1StackError

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise G1StackError(f"{run_dir}: no such run folder")
    patterns = ("sim2sim/*.json", "sim2sim/*/report.json", "eval*.json", "eval/*.json", "eval/sim2sim/report.json")
    files: dict[str, dict[str, float | bool]] = {}
    for pattern in patterns:
        for path in sorted(run_dir.glob(pattern)):
            try:
                files[path.relative_to(run_dir).as_posix()] = flatten_figures(json.loads(path.read_text()))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise G1StackError(f"{path}: not a JSON file ({exc})") from None
    terms = None
    if (run_dir / "config.yaml").is_file():
        from g1stack.train.training import load_config

        terms = list(load_config(run_dir / "config.yaml").env.randomization.active_terms())
    return {"run": str(run_dir), "randomization_terms": terms, "files": files}


def compare_runs(run_a: str | os.PathLike[str], run_b: str | os.PathLike[str]) -> dict[str, Any]:
    """Both runs' figures and a table ``{file: {key: [a, b]}}`` of the files and keys both have."""
    a, b = run_figures(run_a), run_figures(run_b)
    table: dict[str, dict[str, list[float | bool]]] = {}
    for name, fa in a["files"].items():
        fb = b["files"].get(name)
        if fb is None:
            continue
        common = {key: [fa[key], fb[key]] for key in fa if key in fb}
        if common:
            table[name] = common
    if not a["files"] and not b["files"]:
        note = "neither run has sim2sim or evaluation JSON yet: run the evaluations first (docs/train.md)"
    elif not table:
        note = "the two runs share no evaluation file name: nothing to put side by side"
    else:
        note = None
    return {"a": a, "b": b, "table": table, "note": note}


# -- everything -----------------------------------------------------------------------------------------------------


def run(
    *,
    num_envs: int = 64,
    threads: int | None = None,
    seconds: float = 10.0,
    run_dir: str | os.PathLike[str] | None = None,
    compare: Sequence[str | os.PathLike[str]] | None = None,
    throughput: bool = True,
    policy: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """The whole benchmark as a JSON-ready dict (``g1stack bench train --json``); the file sections are read
    before the seconds-long throughput measurement, so a missing file fails at once."""
    report: dict[str, Any] = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "env_throughput": None,
        "learning": None,
        "sim2sim": None,
    }
    if run_dir is not None:
        report["learning"] = learning_report(run_dir)
    if compare is not None:
        if len(compare) != 2:
            raise ValueError(f"compare needs two run folders, got {len(compare)}")
        report["sim2sim"] = compare_runs(compare[0], compare[1])
    if throughput:
        report["env_throughput"] = measure_env_throughput(num_envs, threads, seconds)
        if policy is not None:
            report["env_throughput_trained_policy"] = measure_env_throughput(num_envs, threads, seconds, policy=policy)
    return report
