"""sim2sim: the exported policy in the deploy daemon on the MuJoCo sim backend, optionally on a perturbed robot.

:func:`sim2sim_eval` runs the ONNX in the daemon (real time, headless: STAND, then RUN), optionally on a robot the
policy never saw (:data:`PERTURBATION_KEYS`: heavier links, other foot friction, other motor gains and strength,
command latency), and returns the daemon's sim2sim report; :func:`parse_perturbation` reads ``--perturb``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from g1stack.contract.dataclass_io import Range, check_number, parse_float
from g1stack.train.eval.errors import EvalError
from g1stack.train.eval.policy_files import resolve_policy
from g1stack.train.eval.recorder import render_or_error

if TYPE_CHECKING:
    from g1stack.deploy.config import DeployConfig

PERTURBATION_KEYS: dict[str, str] = {
    "mass": "mass_scale",
    "friction": "foot_friction",
    "kp": "kp_scale",
    "kd": "kd_scale",
    "effort": "effort_scale",
    "latency": "latency_s",
}
"""sim2sim perturbation key → sim backend option: ``mass`` (× every body's mass and inertia), ``friction`` (foot
friction coefficient, absolute), ``kp`` / ``kd`` (× the gains the motors apply), ``effort`` (× the torque limits),
``latency`` (command latency, s, rounded up to whole 5 ms physics steps)."""


def parse_perturbation(text: str) -> dict[str, float]:
    """``"mass=1.1,friction=0.6,kp=0.9,latency=0.02"`` → a perturbation mapping (keys of
    :data:`PERTURBATION_KEYS`); EvalError naming the bad item."""
    out: dict[str, float] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in PERTURBATION_KEYS:
            raise EvalError(
                f"--perturb: {item!r} is not KEY=VALUE with KEY one of {', '.join(PERTURBATION_KEYS)} "
                "(e.g. mass=1.1,friction=0.6,kp=0.9,kd=1.2,effort=0.8,latency=0.02)"
            )
        if key in out:
            raise EvalError(f"--perturb: {key} is given twice")
        number = parse_float(value)
        if number is None:
            raise EvalError(f"--perturb: {key}={value.strip()!r} is not a number")
        if not math.isfinite(number):
            raise EvalError(f"--perturb: {key} must be a finite number, got {value.strip()!r}")
        out[key] = number
    return out


def _eval_error(field: str, message: str) -> EvalError:
    return EvalError(f"{field}: {message}")


def perturbation_options(perturbation: Mapping[str, float] | None) -> dict[str, float]:
    """The sim backend options of a perturbation mapping, checked now (EvalError naming the bad value)."""
    from g1stack.hw_drivers.mujoco_plant import ModelPerturbation

    options: dict[str, float] = {}
    for key, value in (perturbation or {}).items():
        if key not in PERTURBATION_KEYS:
            raise EvalError(f"unknown perturbation {key!r}; known: {', '.join(PERTURBATION_KEYS)}")
        options[PERTURBATION_KEYS[key]] = float(value)
    check_number(options.get("latency_s", 0.0), Range(ge=0.0, le=1.0, unit="s"), "perturbation latency", _eval_error)
    try:
        ModelPerturbation(**{k: v for k, v in options.items() if k != "latency_s"})
    except ValueError as exc:
        raise EvalError(str(exc)) from None
    return options


def sim2sim_config(
    policy_path: str | os.PathLike[str], perturbation: Mapping[str, float] | None = None
) -> DeployConfig:
    """The DeployConfig of :func:`sim2sim_eval`: ``g1stack deploy --backend sim --policy P --headless`` (free robot,
    no control socket), with the perturbation's options merged into the sim backend's."""
    from g1stack.deploy.config import ControlConfig, PolicyConfig, StartupConfig, default_sim_config

    onnx_path, _ = resolve_policy(policy_path)
    config = default_sim_config(hold="none", **perturbation_options(perturbation))
    return config.replace(
        policy=PolicyConfig(path=str(onnx_path)),
        startup=StartupConfig(state="run"),
        keyboard=False,
        control=ControlConfig(enabled=False),
    )


def sim2sim_eval(
    policy_path: str | os.PathLike[str],
    *,
    duration_s: float | None = None,
    report_dir: str | os.PathLike[str],
    perturbation: Mapping[str, float] | None = None,
    plots: bool = True,
    render: bool = False,
) -> dict[str, Any]:
    """Run the policy in the deploy daemon against the MuJoCo backend (real time, headless: STAND then RUN) and
    return the sim2sim report (``deploy.sim2sim``: ``ok``, ``fell``, ``max_tilt_deg``, ``tracking`` with the
    joint error to the reference motion, ``safety_events``, …) plus ``perturbation`` (the mapping applied).

    ``duration_s``: None = the STAND time + the clip + 1 s. The session outputs go into ``report_dir``.
    ``render``: replay the run (pelvis samples + blackbox joints) into ``report_dir/render``
    (:func:`g1stack.sim.replay.render_sim2sim`); ``report["render"]`` holds its dict or ``{"error": …}``.
    """
    if render:
        from g1stack.sim.render import choose_gl_backend

        choose_gl_backend()  # before the sim backend imports mujoco (no effect once it has)
    from g1stack.deploy.policy_runtime import read_policy_spec
    from g1stack.deploy.sim2sim import run_sim2sim

    config = sim2sim_config(policy_path, perturbation)
    if duration_s is None:
        spec = read_policy_spec(config.policy.path)
        clip_s = (spec.motion.num_frames - 1) / spec.motion.fps if spec.motion is not None else 0.0
        if spec.onnx_reference is not None:  # a clip inside the graph: one frame per policy tick
            clip_s = spec.onnx_reference.duration_s(spec.control_dt)
        duration_s = config.stand.duration_s + clip_s + 1.0
    check_number(duration_s, Range(gt=0.0, unit="s"), "sim2sim duration", _eval_error)
    report = run_sim2sim(config, duration_s=duration_s, report_dir=report_dir, plots=plots)
    report["perturbation"] = dict(perturbation or {})
    if render:
        from g1stack.sim.replay import render_sim2sim

        report["render"] = render_or_error(lambda: render_sim2sim(report_dir))
    return report
