"""An exported policy (ONNX file, run folder or shipped name) evaluated on the training env, batched.

:func:`evaluate_onnx` reads the policy's contract from the ONNX, builds the eval env on its reference motion,
checks the env against the contract and runs :func:`~g1stack.train.eval.metrics.evaluate` with onnxruntime. Its
report adds ``policy``, ``motion``, ``randomization``, ``pushes``, ``seed`` and ``env_config`` (where the env
settings came from) to the metrics.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.contract.compat import collect_mismatches, raise_first
from g1stack.contract.errors import ContractMismatch
from g1stack.train.config_io import ConfigError
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import DR_PRESETS
from g1stack.train.eval.errors import EvalError
from g1stack.train.eval.metrics import eval_env_config, evaluate
from g1stack.train.eval.policy_files import resolve_policy
from g1stack.train.eval.recorder import EpisodeRecorder, render_or_error
from g1stack.train.training import load_config

if TYPE_CHECKING:
    from g1stack.contract.policy_spec import PolicySpec
    from g1stack.train.env.tracking_env import TrackingEnv

RANDOMIZATIONS: tuple[str, ...] = ("trained", *DR_PRESETS)
"""``randomization`` of :func:`evaluate_onnx`: ``trained`` (the run's own domain randomisation; the default preset
for a bare ONNX) or a preset name of ``DR_PRESETS``."""


def check_env_matches_policy(env: TrackingEnv, spec: PolicySpec) -> None:
    """Raise a ContractMismatch naming the first field where the eval env and the policy's contract differ (and how
    many more do): the robot, the periods, the observation (``obs.terms[i].scale`` …) and the action (``action.kp``
    …), through :func:`g1stack.contract.compat.collect_mismatches`."""
    problems = collect_mismatches(
        spec,
        env.robot,
        control_dt=env.cfg.control_dt,
        physics_dt=env.cfg.physics_dt,
        obs=env.obs_spec,
        action=env.action_spec,
        runner="the eval env",
    )
    if not problems and env.obs_dim != spec.obs.dim:
        problems.append(
            ContractMismatch("obs", f"the eval env's observation has {env.obs_dim} values, the policy's {spec.obs.dim}")
        )
    raise_first(problems)


def evaluate_onnx(
    policy_path: str | os.PathLike[str],
    *,
    episodes: int = 32,
    seed: int = 0,
    randomization: str = "trained",
    pushes: bool = False,
    progress: bool = False,
    num_threads: int | None = None,
    render_dir: str | os.PathLike[str] | None = None,
    episode_path: str | os.PathLike[str] | None = None,
    on_row: Callable[[dict[str, np.ndarray]], None] | None = None,
) -> dict[str, Any]:
    """Evaluate an exported policy (an ONNX file or a run folder) on the training env, batched: :func:`evaluate`.

    ``render_dir``: also record env 0's episode and render it there (``report["render"]``: the dict of
    :meth:`EpisodeRecorder.render`, or ``{"error": …}`` when rendering is not possible here). ``episode_path``:
    save env 0's episode there (:meth:`EpisodeRecorder.save`; ``report["episode"]``). ``on_row``: called with
    each of env 0's rows as it is recorded (:attr:`EpisodeRecorder.on_row`).

    Reads the PolicySpec from the ONNX, loads the reference motion next to it (``<MotionRef.id>.npz``, its sha256
    checked), builds a TrackingEnv of ``episodes`` envs on that motion (the run's config.yaml when there is one,
    the defaults otherwise, through :func:`eval_env_config`), checks that the env's robot, periods, observation and
    action equal the policy's contract (ContractMismatch naming the first field that differs) and runs the ONNX
    with onnxruntime on all envs at once. ``randomization``: one of :data:`RANDOMIZATIONS`.
    """
    if render_dir is not None:
        from g1stack.sim.render import choose_gl_backend

        choose_gl_backend()  # before the env imports mujoco (no effect once it has)
    import onnxruntime as ort

    from g1stack.deploy.policy_runtime import read_policy_spec, sha256_file
    from g1stack.train.env.tracking_env import TrackingEnv

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise EvalError(f"episodes must be an integer >= 1, got {episodes!r}")
    if randomization not in RANDOMIZATIONS:
        raise EvalError(f"unknown randomization {randomization!r}; choose one of {', '.join(RANDOMIZATIONS)}")
    onnx_path, config_path = resolve_policy(policy_path)
    spec = read_policy_spec(onnx_path)
    if spec.motion is None:
        raise ContractMismatch(
            "motion", f"{onnx_path} tracks no reference motion; g1stack eval evaluates tracking policies"
        )
    motion_path = onnx_path.parent / f"{spec.motion.id}.npz"
    if not motion_path.is_file():
        raise ContractMismatch(
            "motion", f"the policy tracks {spec.motion.id!r}, but {motion_path} is missing (export writes it there)"
        )
    digest = sha256_file(motion_path)
    if digest != spec.motion.sha256:
        raise ContractMismatch(
            "motion.sha256", f"{motion_path} has sha256 {digest}, the policy was trained on {spec.motion.sha256}"
        )
    if config_path is not None:
        try:
            train_env = load_config(config_path).env
        except ConfigError as exc:
            raise EvalError(f"{config_path}: the run's config does not load ({exc})") from None
    else:
        train_env = TrackingEnvConfig(control_dt=spec.control_dt, physics_dt=spec.physics_dt)
    train_env = dataclasses.replace(
        train_env,
        motions=(str(motion_path),),
        motion_weights=None,
        num_threads=num_threads if num_threads is not None else train_env.num_threads,
    )
    dr = None if randomization == "trained" else randomization
    env = TrackingEnv(eval_env_config(train_env, num_envs=episodes, seed=seed, randomization=dr, pushes=pushes))
    try:
        check_env_matches_policy(env, spec)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1  # small MLP: one thread beats a pool that competes with the physics
        session = ort.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
        in_name, out_name = spec.onnx_input_name, spec.onnx_output_name

        def act(obs: np.ndarray) -> np.ndarray:
            return session.run([out_name], {in_name: np.ascontiguousarray(obs, dtype=np.float32)})[0]

        wanted = render_dir is not None or episode_path is not None or on_row is not None
        recorder = EpisodeRecorder(0) if wanted else None
        if recorder is not None:
            recorder.on_row = on_row
        report = evaluate(act, env, seed=seed, progress=progress, recorder=recorder)
    finally:
        env.close()
    if recorder is not None and episode_path is not None:
        report["episode"] = str(recorder.save(episode_path))
    if recorder is not None and render_dir is not None:
        report["render"] = render_or_error(lambda: recorder.render(render_dir, robot=env.robot))
    report.update(
        policy=str(onnx_path),
        motion=spec.motion.id,
        randomization=randomization,
        pushes=pushes,
        seed=seed,
        env_config=str(config_path) if config_path is not None else "defaults (no run config.yaml beside the policy)",
        title=f"{spec.motion.id}, {episodes} episodes, randomization {randomization}",
    )
    return report
