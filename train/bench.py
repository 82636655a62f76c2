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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from g1stack.contract.dataclass_io import json_float
from g1stack.contract.timing_stats import median_p99
from g1stack.train.run_log import read_rows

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


SHARES = ("physics", "state", "observation", "reward", "reset", "glue")
"""Where an env step's time goes: the physics call; reading the state into the TrackingStates; observations (actor
and critic); rewards and terminations; resets and pushes (randomisation draws, start states, set_state); the rest
(actions, latency, decode, bookkeeping, info): the Python glue."""
_SECTIONS: dict[str, tuple[str, ...]] = {
    "state": ("_read_state",),
    "observation": ("_observe", "_fill_inputs", "_critic"),
    "reward": ("_reward",),
    "reset": ("_reset_envs", "_apply_pushes"),
}
GOAL_POLICY_STEPS_PER_S = 9000.0
"""The issue's goal for the env on a 2-core machine, idle, 64–128 envs, trained-policy regime (policy steps/s)."""
GOAL_RATIO_TO_PHYSICS_ONLY = 0.6
"""The issue's goal: env policy steps/s over the physics-only G1's standing rate (warm starts kept)."""


class _SectionClock:
    """Times named sections of one env step by wrapping the env's methods (outermost call only, so nested sections
    are not counted twice). ``ns[name]`` accumulates nanoseconds until :meth:`take`."""

    def __init__(self, env: Any) -> None:
        import g1stack.train.env.tracking_env as tracking_env

        self.ns = dict.fromkeys(SHARES, 0)
        self._depth = 0
        self._module = tracking_env
        self._terminations = tracking_env.check_terminations
        for section, names in _SECTIONS.items():
            for name in names:
                setattr(env, name, self._wrap(section, getattr(env, name)))
        tracking_env.check_terminations = self._wrap("reward", self._terminations)

    def _wrap(self, section: str, fn: Any) -> Any:
        clock = time.perf_counter_ns

        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._depth:
                return fn(*args, **kwargs)
            self._depth += 1
            t = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                self.ns[section] += clock() - t
                self._depth -= 1

        return timed

    def add(self, section: str, ns: int) -> None:
        self.ns[section] += ns

    def close(self) -> None:
        self._module.check_terminations = self._terminations


def _physics_only_batch(robot_dt: float, num_envs: int, nthread: int) -> Any:
    """The physics-only G1 (no sensors, no visual geoms) on the batch backend, every env standing in the default
    keyframe with its ctrl: the engine's rate for this robot, warm starts kept."""
    from g1stack.sim.g1_model import build_g1_spec
    from g1stack.sim.physics import PhysicsSettings
    from g1stack.train.env.physics import physics_only_model
    from g1stack.train.env.physics_batch import BatchPhysics

    spec = build_g1_spec(physics=PhysicsSettings(timestep=robot_dt))
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    model = physics_only_model(spec)
    physics = BatchPhysics(model, nthread=nthread, num_envs=num_envs)
    ids = np.arange(num_envs)
    ctrl = np.tile(model.key_ctrl[0], (num_envs, 1))
    physics.set_state(ids, np.tile(model.key_qpos[0], (num_envs, 1)), np.tile(model.key_qvel[0], (num_envs, 1)), ctrl)
    return physics, ctrl


def _policy_actor(policy: str | os.PathLike[str]) -> tuple[str, Callable[[np.ndarray], np.ndarray]]:
    """(its motion file, obs → raw actions on one onnxruntime thread) of an exported tracking policy; ValueError
    for a policy that tracks no motion."""
    import onnxruntime as ort

    from g1stack.deploy.policy_runtime import read_policy_spec

    spec = read_policy_spec(policy)
    if spec.motion is None:
        raise ValueError(f"{policy}: not a tracking policy (no MotionRef); give a policy with a motion")
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(str(policy), options, providers=["CPUExecutionProvider"])

    def act(obs: np.ndarray) -> np.ndarray:
        return session.run([spec.onnx_output_name], {spec.onnx_input_name: obs})[0]

    return str(Path(policy).parent / f"{spec.motion.id}.npz"), act


def measure_env_throughput(
    num_envs: int = 64,
    threads: int | None = None,
    seconds: float = 10.0,
    *,
    motion: str = "arm_wave",
    seed: int = 0,
    policy: str | os.PathLike[str] | None = None,
    physics: str = "batch",
) -> dict[str, Any]:
    """Full TrackingEnv steps vs bare physics, interleaved (see the module text).

    ``seconds``: timed steps of all sides together, s (plus a few seconds to build the env).
    ``policy``: an exported ONNX policy that picks the actions (its own motion) instead of noise — the regime of
    late training, where episodes run long and resets are rare; its inference is not timed.
    ``physics``: the env's backend (a name in ``PHYSICS_BACKENDS``).

    Sides, each timed per step, in blocks of ``BLOCK_STEPS`` (env, bare, same-state physics-only, standing
    physics-only, …): ``env``; ``bare_physics`` (RolloutPhysics on the env's models with their sensors, replaying
    the env's full-physics states and ctrls, cold warm start: the old denominator); ``bare_physics_only`` (the
    physics-only G1 on the batch backend, standing, warm starts kept: the goal's denominator);
    ``bare_physics_only_same_states`` (the physics-only G1 on the batch backend replaying the env's integration
    states — warm starts included — and ctrls; only when the env runs on the batch backend, else null).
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
        motion, act = _policy_actor(policy)

    cfg = TrackingEnvConfig(motions=(motion,), num_envs=num_envs, num_threads=nthread, seed=seed,
                            physics_backend=physics)  # fmt: skip
    env = TrackingEnv(cfg)
    # The bare side steps the env's own (randomised) models with their sensors, from the very states and with the
    # very ctrls the env's physics call got, recorded as the env ran (stepping never writes into a model).
    sensors_off = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    bare_models = []
    for i in range(num_envs):
        m = env.physics.get_model(i)
        if m.opt.disableflags & sensors_off:  # the batch backend's copy: its sensors are filled from fields
            m.opt.disableflags &= ~sensors_off
        bare_models.append(m)
    bare = RolloutPhysics(bare_models, nthread=nthread)
    standing, standing_ctrl = _physics_only_batch(cfg.physics_dt, num_envs, nthread)
    replay = None
    if hasattr(env.physics, "integration_state"):
        replay, _ = _physics_only_batch(cfg.physics_dt, num_envs, nthread)
    sections = _SectionClock(env)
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
        record_ns = [0]
        recorded: list[tuple[np.ndarray, np.ndarray | None, np.ndarray]] = []

        def recording_step(ctrl_: np.ndarray, nstep: int) -> None:
            t = clock()
            rows = env.physics.integration_state if replay is not None else None
            recorded.append((env.physics.state, rows, ctrl_.copy()))  # not the env's cost: subtracted below
            t1 = clock()
            inner_step(ctrl_, nstep)
            sections.add("physics", clock() - t1)
            record_ns[0] += t1 - t

        env.physics.step = recording_step  # type: ignore[method-assign]

        def replay_block() -> tuple[list[int], list[int]]:
            bare_out, same_out = [], []
            for state, _rows, ctrl in recorded:
                bare.restore_state(state)
                t0 = clock()
                bare.step(ctrl, decimation)
                bare_out.append(clock() - t0)
            if replay is not None:
                for _, rows, ctrl in recorded:
                    replay.restore_rows(rows)
                    t0 = clock()
                    replay.step(ctrl, decimation)
                    same_out.append(clock() - t0)
            recorded.clear()
            return bare_out, same_out

        def standing_block(k: int) -> list[int]:
            out = []
            for _ in range(k):
                t0 = clock()
                standing.step(standing_ctrl, decimation)
                out.append(clock() - t0)
            return out

        for i in range(WARMUP_STEPS):
            obs = env.step(next_action(i)).obs
        replay_block()
        standing_block(WARMUP_STEPS)
        sections.ns = dict.fromkeys(SHARES, 0)

        budget_ns = seconds * 1e9
        env_ns: list[int] = []
        bare_ns: list[int] = []
        same_ns: list[int] = []
        stand_ns: list[int] = []
        total = 0
        resets = 0
        k = 0
        # Equal step counts on every side, interleaved to the end: the noise of the machine hits all alike.
        while total < budget_ns:
            for _ in range(BLOCK_STEPS):
                action = next_action(k)  # not timed: the policy's inference is not the env's cost
                record_ns[0] = 0
                t0 = clock()
                result = env.step(action)
                dt = clock() - t0 - record_ns[0]
                obs = result.obs
                env_ns.append(dt)
                resets += int(np.count_nonzero(result.terminated | result.truncated))
                k += 1
            b, sm = replay_block()
            bare_ns += b
            same_ns += sm
            stand_ns += standing_block(BLOCK_STEPS)
            total = sum(env_ns) + sum(bare_ns) + sum(same_ns) + sum(stand_ns)
        env_arr = np.asarray(env_ns)
        shares_ns = dict(sections.ns)
    finally:
        sections.close()
        bare.close()
        standing.close()
        if replay is not None:
            replay.close()
        env.close()

    def side(ns: list[int] | np.ndarray) -> dict[str, Any]:
        arr = np.asarray(ns)
        stats = _stats_ms(arr)
        stats.update(steps=int(arr.size), policy_steps_per_s=num_envs / (stats["median_ms"] / 1e3))
        return stats

    env_stats = side(env_arr)
    env_total = max(int(env_arr.sum()), 1)
    env_stats.update(resets=resets, physics_share=shares_ns["physics"] / env_total,
                     physics_mean_ms=shares_ns["physics"] / max(env_arr.size, 1) / 1e6)  # fmt: skip
    shares = {name: shares_ns[name] / env_total for name in SHARES if name != "glue"}
    shares["glue"] = max(0.0, 1.0 - sum(shares.values()))
    bare_stats, stand_stats = side(bare_ns), side(stand_ns)
    same_stats = side(same_ns) if same_ns else None
    ratio = bare_stats["median_ms"] / env_stats["median_ms"]
    to_physics_only = env_stats["policy_steps_per_s"] / stand_stats["policy_steps_per_s"]
    meets = bool(
        env_stats["policy_steps_per_s"] >= GOAL_POLICY_STEPS_PER_S and to_physics_only >= GOAL_RATIO_TO_PHYSICS_ONLY
    )
    return {
        "num_envs": num_envs,
        "threads": int(min(nthread, num_envs)),
        "decimation": decimation,
        "seconds": seconds,
        "block_steps": BLOCK_STEPS,
        "physics_backend": physics,
        "actions": "noise" if policy is None else f"policy {Path(policy).name} (motion {motion})",
        "action_noise": ACTION_NOISE if policy is None else None,
        "env": env_stats,
        "bare_physics": bare_stats,
        "ratio_of_medians": ratio,
        "goal_ratio": GOAL_RATIO,
        "meets_goal": bool(ratio >= GOAL_RATIO),
        "bare_physics_only": {**stand_stats, "regime": "physics-only G1, no sensors, standing, warm starts kept"},
        "bare_physics_only_same_states": None if same_stats is None else {
            **same_stats, "regime": "physics-only G1, no sensors, the env's states (warm starts included) and ctrls"},
        "ratio_to_physics_only": to_physics_only,
        "ratio_to_physics_only_same_states": None if same_stats is None else (
            env_stats["policy_steps_per_s"] / same_stats["policy_steps_per_s"]),
        "time_shares": shares,
        "goal": {"policy_steps_per_s": GOAL_POLICY_STEPS_PER_S, "ratio_to_physics_only": GOAL_RATIO_TO_PHYSICS_ONLY,
                 "meets": meets, "note": "the goal is for an idle 2-core machine; figures on a loaded one are lower"},
    }  # fmt: skip


def _settle_heap() -> None:
    """Collect garbage and return free heap pages to the system (glibc's malloc_trim, where there is one), so a
    resident-memory baseline taken next does not still hold a freed env's pages (which made a later figure
    negative)."""
    import contextlib
    import ctypes
    import gc

    gc.collect()
    with contextlib.suppress(OSError, AttributeError):  # not glibc: the baseline is only collected
        ctypes.CDLL("libc.so.6").malloc_trim(0)


def _rss_mb() -> float:
    """Resident memory of this process, MB (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return 0.0


def measure_scaling(
    env_counts: Sequence[int] = (16, 64, 256, 1024),
    threads: int | None = None,
    seconds: float = 3.0,
    *,
    policy: str | os.PathLike[str] | None = None,
    physics: str = "batch",
    seed: int = 0,
) -> dict[str, Any]:
    """Env policy steps/s (median per-step time) and memory per env at each env count: does the Python cost per
    step grow faster than the physics? Each count builds a fresh env (the shipped policy's motion and actions when
    ``policy`` is given, else small noise actions), steps it for ``seconds`` after 5 untimed steps, and reports
    ``policy_steps_per_s``, ``median_ms``, ``p99_ms``, ``physics_share`` and ``mb_per_env``: the growth of the
    process's resident memory from before building the env to after stepping it, over the env count (models,
    MjData, buffers; the first build also pays for imports, so its figure is an upper bound)."""
    from g1stack.train.env.config import TrackingEnvConfig
    from g1stack.train.env.tracking_env import TrackingEnv

    nthread = threads if threads is not None else (os.cpu_count() or 1)
    act = None
    motion = "arm_wave"
    if policy is not None:
        motion, act = _policy_actor(policy)

    rows = []
    for n in env_counts:
        _settle_heap()  # the previous count's env freed and its pages handed back before the baseline
        before = _rss_mb()
        env = TrackingEnv(TrackingEnvConfig(motions=(motion,), num_envs=int(n), num_threads=nthread, seed=seed,
                                            physics_backend=physics))  # fmt: skip
        try:
            noise = np.random.default_rng(seed).normal(0.0, ACTION_NOISE, size=(4, n, env.num_actions))
            obs, _ = env.reset(seed=seed)
            inner, physics_ns = env.physics.step, [0]

            def timed_physics(ctrl: np.ndarray, nstep: int, inner: Any = inner, acc: list = physics_ns) -> None:
                t = time.perf_counter_ns()
                inner(ctrl, nstep)
                acc[0] += time.perf_counter_ns() - t

            env.physics.step = timed_physics  # type: ignore[method-assign]
            for k in range(WARMUP_STEPS):
                obs = env.step(noise[k % 4] if act is None else act(obs)).obs
            physics_ns[0] = 0
            step_ns: list[int] = []
            while sum(step_ns) < seconds * 1e9 or len(step_ns) < 5:
                action = noise[len(step_ns) % 4] if act is None else act(obs)
                t0 = time.perf_counter_ns()
                obs = env.step(action).obs
                step_ns.append(time.perf_counter_ns() - t0)
            mb = (_rss_mb() - before) / n
        finally:
            env.close()
        stats = _stats_ms(np.asarray(step_ns))
        rows.append({"num_envs": int(n), **stats, "steps": len(step_ns),
                     "policy_steps_per_s": n / (stats["median_ms"] / 1e3),
                     "physics_share": physics_ns[0] / max(sum(step_ns), 1), "mb_per_env": mb})  # fmt: skip
    return {"physics_backend": physics, "threads": nthread, "seconds_per_count": seconds,
            "actions": "noise" if policy is None else f"policy {Path(policy).name}", "rows": rows}  # fmt: skip


# -- 2. learning ----------------------------------------------------------------------------------------------------


def read_eval_log(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of an ``eval.jsonl`` (:func:`g1stack.train.run_log.read_rows`: a last line cut short by a kill is
    ignored; any other bad line raises RunLogError, a G1StackError)."""
    from g1stack.contract.errors import G1StackError

    path = Path(path)
    if not path.is_file():
        raise G1StackError(
            f"{path}: no evaluation log; it is written during training by the evaluation callback (docs/train.md)"
        )
    return read_rows(path)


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
        sr, err = json_float(row.get("success_rate")), json_float(row.get("body_pos_error_m"))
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
    elif (number := json_float(data)) is not None:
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
    physics: str = "batch",
    scaling: Sequence[int] | None = None,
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
        report["env_throughput"] = measure_env_throughput(num_envs, threads, seconds, physics=physics)
        if policy is not None:
            report["env_throughput_trained_policy"] = measure_env_throughput(
                num_envs, threads, seconds, policy=policy, physics=physics
            )
    if scaling:
        report["scaling"] = measure_scaling(scaling, threads, policy=policy, physics=physics)
    return report
