"""``g1stack eval``: evaluate a trained tracking policy (batched episodes on the training env, optional sim2sim).

Mounted by ``g1stack.cli`` through ``register(subparsers)``. Nothing heavy at import time: numpy, MuJoCo,
torch and onnxruntime load inside the handler.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from g1stack.cli_format import HelpFormatter, add_json_flag, add_view_options

RANDOMIZATION_CHOICES = ("trained", "default", "none", "no_actuator_latency")
"""``--randomization``: ``trained`` (the run's own), then the presets of ``train.env.randomization.DR_PRESETS``
(spelled out here so the parser needs no MuJoCo; a test checks they agree with ``train.eval.RANDOMIZATIONS``)."""

EVAL_JSON = "eval.json"
SIM2SIM_DIR = "sim2sim"
RENDER_DIR = "render"
"""``--render``: DIR/render (env 0's episode) and DIR/sim2sim/render (the sim2sim run)."""

_ERROR_ROWS = (
    ("body_pos_error_m", "body position (MPJPE), m"),
    ("body_pos_rel_error_m", "body position, re-anchored, m"),
    ("root_pos_error_m", "root position, m"),
    ("root_rot_error_rad", "root orientation, rad"),
    ("joint_error_rad", "joint angle, rad"),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``eval`` to the g1stack command."""
    p = subparsers.add_parser(
        "eval",
        help="evaluate a trained tracking policy: success rate, tracking errors, optional sim2sim",
        formatter_class=HelpFormatter,
        description=(
            "Evaluate an exported tracking policy (an ONNX file, or a run folder: its export/policy.onnx and\n"
            "config.yaml). Every episode starts at the clip's first frame without reset noise and runs until\n"
            "the robot falls or the clip ends; the ONNX runs batched over --episodes envs of the training env,\n"
            "whose observation and action must equal the policy's contract (else the differing field is named).\n"
            "Prints success rate, fall rate and the tracking errors (mean / median / p90 over episodes) and\n"
            "writes DIR/eval.json with per-joint and per-body errors, plus their bar charts.\n\n"
            "--sim2sim then also runs the policy in the deploy daemon against the MuJoCo backend (real time,\n"
            "headless, the clip + 1 s), optionally on a robot it never saw (--perturb), into DIR/sim2sim/.\n\n"
            "A policy that tracks no motion but reads a velocity command (a walk, e.g. one imported with\n"
            "`g1stack policy import`) is evaluated through the deploy daemon on the sim backend instead, under\n"
            "--schedule: per segment the commanded and measured velocity, the travel, falls, and the smoothness of\n"
            "its targets.\n\n"
            "--render replays env 0's episode offscreen into DIR/render/ (frames/, contact_sheet.png, run.gif;\n"
            "the reference motion as a translucent green ghost) and, with --sim2sim, the sim2sim run into\n"
            "DIR/sim2sim/render/. run.mp4 only when ffmpeg is installed. Needs EGL or OSMesa without a display.\n\n"
            "examples:\n"
            "  g1stack eval --policy g1_squat_deepmimic              # the policy that ships with g1stack\n"
            "  g1stack eval runs/stand_01\n"
            "  g1stack eval runs/stand_01/export/policy.onnx --episodes 64 --seed 3 --randomization none\n"
            "  g1stack eval runs/stand_01 --randomization no_actuator_latency --pushes --json\n"
            "  g1stack eval runs/stand_01 --sim2sim --perturb mass=1.1,friction=0.6,kp=0.9,latency=0.02 -o out/ev\n"
            "  g1stack eval runs/stand_01 --sim2sim --render"
        ),
    )
    p.add_argument(
        "policy",
        nargs="?",
        metavar="POLICY_OR_RUN",
        help="an exported policy.onnx, a training run folder, or the name of a shipped policy (g1_squat_deepmimic)",
    )
    p.add_argument("--policy", dest="policy_option", metavar="NAME_OR_PATH", help="the same, as an option")
    p.add_argument(
        "--episodes", type=int, default=32, metavar="N", help="episodes, run as N parallel envs (default 32)"
    )
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the randomisation draws (default 0)")
    p.add_argument(
        "--randomization",
        choices=RANDOMIZATION_CHOICES,
        default="trained",
        help="domain randomisation of the eval env: trained (the run's own; the default preset for a bare ONNX), "
        "default (every term), none (the nominal robot), no_actuator_latency (default minus kp, kd, effort and "
        "latency). Pushes are off unless --pushes. Example: --randomization none",
    )
    p.add_argument("--pushes", action="store_true", help="keep the random pushes on during the episodes")
    p.add_argument("--threads", type=int, metavar="N", help="physics threads (default: the run's, else all cores)")
    p.add_argument(
        "--sim2sim",
        action="store_true",
        help="also run the policy in the deploy daemon on the MuJoCo backend (real time) into DIR/sim2sim",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="--sim2sim run time, s (default: STAND time + clip + 1 s). Example: --duration 10",
    )
    p.add_argument(
        "--perturb",
        metavar="K=V,...",
        help="--sim2sim on a robot the policy never saw: mass (× masses and inertias), friction (foot friction, "
        "absolute), kp / kd (× the gains the motors apply), effort (× torque limits), latency (command latency, "
        "s). Example: --perturb mass=1.1,friction=0.6,kp=0.9,kd=1.1,effort=0.8,latency=0.02",
    )
    p.add_argument(
        "--render",
        action="store_true",
        help="replay env 0's episode to DIR/render/ (PNG frames, contact_sheet.png, run.gif) and, with --sim2sim, "
        "the sim2sim run to DIR/sim2sim/render/; a rendering failure is reported, the evaluation still counts",
    )
    p.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="output folder (default: <run>/eval for a run or an ONNX in <run>/export, else eval_<stem>/ beside "
        "the ONNX). Example: -o out/eval_stand",
    )
    p.add_argument("--out", dest="output", metavar="DIR", help=argparse.SUPPRESS)  # the old -o, kept one release
    p.add_argument(
        "--schedule",
        metavar="T:VX,VY,WZ;…",
        help="a policy that tracks no motion but a velocity command (a walk) is evaluated through the daemon on the "
        "sim backend under this command schedule (start s: vx, vy m/s, yaw rate rad/s; default "
        "'0:0,0,0;5:0.5,0,0;15:0,0,0': stand 5 s, walk 10 s at 0.5 m/s, stand)",
    )
    add_view_options(
        p,
        "watch env 0's episode in the browser's 3D view (http://127.0.0.1:8080) while it runs, then replay it there "
        "with a timeline until Ctrl-C; the episode is saved as DIR/episode.npz (`g1stack log view` opens it)",
    )
    p.add_argument(
        "--view-for", type=float, metavar="S", help="--view: serve the replay S seconds, then exit (default: Ctrl-C)"
    )
    add_json_flag(p, "print the whole report as JSON instead of the table")
    p.set_defaults(handler=_eval)


def default_out_dir(onnx_path: Path) -> Path:
    """``<run>/eval`` for ``<run>/export/policy.onnx``, ``eval_<name>`` in the working folder for a shipped
    policy (never inside the installed package), else ``eval_<stem>`` beside the ONNX."""
    from g1stack.presets import policies_root

    if onnx_path.parent.name == "export":
        return onnx_path.parent.parent / "eval"
    if onnx_path.resolve().parent.parent == policies_root().resolve():
        return Path(f"eval_{onnx_path.parent.name}")
    return onnx_path.parent / f"eval_{onnx_path.stem}"


def _eval_commanded(args: argparse.Namespace, onnx_path: Path, out: Path, perturbation: dict) -> int:
    """A velocity-commanded policy: the daemon on the sim backend under the command schedule (deploy.command_eval)."""
    from g1stack.deploy.command_eval import default_schedule, evaluate_commands, parse_schedule
    from g1stack.deploy.policy_runtime import read_policy_spec
    from g1stack.train.eval import EvalError, sim2sim_config

    spec = read_policy_spec(onnx_path)
    if "velocity_command" not in {r for t in spec.obs.terms for r in _requires(t.name)}:
        raise EvalError(f"{onnx_path} tracks no reference motion and reads no velocity command: nothing to evaluate")
    schedule = parse_schedule(args.schedule) if args.schedule else default_schedule()
    config = sim2sim_config(onnx_path, perturbation)
    report = evaluate_commands(config, report_dir=out / SIM2SIM_DIR, schedule=schedule, duration_s=args.duration)
    report["perturbation"] = perturbation
    path = _write_report(out / EVAL_JSON, report, default=str)
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print(format_commanded(report))
        print(f"report: {path}")
    return 0 if report.get("ok") else 1


def _eval_graph_reference(args: argparse.Namespace, onnx_path: Path, out: Path, perturbation: dict) -> int:
    """A tracking policy whose clip is in its graph: the sim2sim run through the daemon only (tilt, falls, joint error
    to the reference, target smoothness)."""
    from g1stack.train.eval import sim2sim_eval

    sim = sim2sim_eval(
        onnx_path, duration_s=args.duration, report_dir=out / SIM2SIM_DIR, perturbation=perturbation, render=args.render
    )
    report = {"policy": str(onnx_path), "sim2sim": _sim2sim_summary(sim, out / SIM2SIM_DIR / "report.json")}
    path = _write_report(out / EVAL_JSON, report, default=str)
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        s = report["sim2sim"]
        rms, peak = s.get("motion_rms_error_rad"), s.get("motion_max_error_rad")
        tracking = f"joint error to the reference rms {rms:.3f} rad, max {peak:.3f} rad" if rms is not None else ""
        tilt = s.get("max_tilt_deg")
        print(
            f"sim2sim: {'ok' if s.get('ok') else 'NOT ok'}, fell {s.get('fell')}, max tilt "
            f"{'n/a' if tilt is None else f'{tilt:.1f}'}°, {s.get('safety_event_count')} safety events; {tracking}"
        )
        print(f"report: {path}")
    return 0 if sim.get("ok") else 1


def _write_report(path: Path, report: dict[str, Any], default: Any = None) -> Path:
    """Write ``report`` as indented JSON to ``path`` atomically (a hidden temp file, then a rename); returns path."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(report, indent=2, default=default) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def _requires(term: str) -> tuple[str, ...]:
    from g1stack.contract.obs_terms import get_term

    return get_term(term).requires


def format_commanded(report: dict) -> str:
    """The command-following report as a table: one row per schedule segment, then falls and smoothness."""
    figures = report.get("command_following", {})
    lines = ["segment  command (vx, vy, wz)     measured (fwd, lat, yaw)   travel m"]
    for seg in figures.get("segments", []):
        cmd = ", ".join(f"{v:+.2f}" for v in seg["command"])
        measured = ", ".join(f"{v:+.2f}" for v in seg["measured"]) if "measured" in seg else "n/a"
        travel = f"{seg['travel_m']:.2f}" if "travel_m" in seg else "n/a"
        lines.append(f"{seg['start_s']:5.1f} s  ({cmd})   ({measured})   {travel}")
    smooth = figures.get("smoothness") or {}
    if smooth.get("mean_rad_per_tick") is not None:
        lines.append(
            f"targets: mean |Δq*| {smooth['mean_rad_per_tick']:.4f} rad/tick, p99 {smooth['p99_rad_per_tick']:.3f}, "
            f"max {smooth['max_rad']:.3f} rad, {100 * smooth['share_above_5_hz']:.0f} % of the rate energy above 5 Hz"
        )
    lines.append(
        f"fell: {report.get('fell')}, max tilt {report.get('max_tilt_deg')}°, safety events "
        f"{report.get('safety_event_count')}, ok: {report.get('ok')}"
    )
    return "\n".join(lines)


def _eval(args: argparse.Namespace) -> int:
    from g1stack.train.eval import EvalError, evaluate_onnx, parse_perturbation, perturbation_options, resolve_policy

    if (args.policy is None) == (args.policy_option is None):
        raise EvalError("name the policy once: g1stack eval POLICY_OR_RUN, or g1stack eval --policy NAME_OR_PATH")
    args.policy = args.policy if args.policy is not None else args.policy_option
    if args.episodes < 1:
        raise EvalError(f"--episodes must be >= 1, got {args.episodes}")
    if args.threads is not None and args.threads < 1:
        raise EvalError(f"--threads must be >= 1, got {args.threads}")
    if (args.perturb or args.duration is not None) and not (args.sim2sim or args.schedule):
        raise EvalError("--perturb and --duration apply to the sim2sim run (add --sim2sim) or to a --schedule")
    if args.render:
        from g1stack.sim.render import choose_gl_backend

        choose_gl_backend()  # MuJoCo reads $MUJOCO_GL once, at import: before the env or the daemon loads it
    perturbation = parse_perturbation(args.perturb) if args.perturb else {}
    perturbation_options(perturbation)  # checked before minutes of evaluation, not after
    onnx_path, _ = resolve_policy(args.policy)
    from g1stack.deploy.policy_runtime import read_policy_spec

    spec = read_policy_spec(onnx_path)
    in_graph = spec.onnx_reference is not None  # an imported BeyondMimic/mjlab tracker: its clip is in the graph
    commanded = spec.motion is None and not in_graph  # a walk: evaluated through the daemon (--schedule)
    if args.schedule and not commanded:
        raise EvalError("--schedule applies to policies that track no motion (a velocity-commanded walk)")
    if in_graph and not args.sim2sim:
        raise EvalError(
            f"{onnx_path.name} carries its reference clip inside the graph (an imported tracking policy): the "
            "training-env evaluation needs a motion file; evaluate it through the deploy daemon with --sim2sim"
        )
    out = Path(args.output) if args.output else default_out_dir(onnx_path)
    out.mkdir(parents=True, exist_ok=True)
    if commanded:
        return _eval_commanded(args, onnx_path, out, perturbation)
    if in_graph:
        return _eval_graph_reference(args, onnx_path, out, perturbation)

    live = _LiveEpisodeView(args.view_port) if args.view else None
    try:
        report = evaluate_onnx(
            args.policy,
            episodes=args.episodes,
            seed=args.seed,
            randomization=args.randomization,
            pushes=args.pushes,
            progress=True,
            num_threads=args.threads,
            render_dir=out / RENDER_DIR if args.render else None,
            episode_path=out / EPISODE_FILE if (args.render or args.view) else None,
            on_row=live.add_row if live is not None else None,
        )
    finally:
        if live is not None:
            live.stop()
    status = 0
    if args.sim2sim:
        from g1stack.train.eval import sim2sim_eval

        sim = sim2sim_eval(
            onnx_path,
            duration_s=args.duration,
            report_dir=out / SIM2SIM_DIR,
            perturbation=perturbation,
            render=args.render,
        )
        report["sim2sim"] = _sim2sim_summary(sim, out / SIM2SIM_DIR / "report.json")
        status = 0 if sim.get("ok") else 1
    for render in (report.get("render"), (report.get("sim2sim") or {}).get("render")):
        if render and "error" in render:
            print(f"g1stack: warning: rendering failed (the report is kept): {render['error']}", file=sys.stderr)
    report["plots"] = _plots(report, out)
    path = _write_report(out / EVAL_JSON, report)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
        print(f"report: {path}")
    if args.view:
        from g1stack.sim.view.cli import serve_replay

        serve_replay(out / EPISODE_FILE, port=args.view_port, duration_s=args.view_for)
    return status


EPISODE_FILE = "episode.npz"
"""Env 0's episode, written by --view and --render (g1stack.sim.view.replay_sources reads it)."""


class _LiveEpisodeView:
    """``eval --view`` while the evaluation runs: env 0's rows drawn as they are recorded."""

    def __init__(self, port: int) -> None:
        from g1stack.sim.view.cli import require_viser

        require_viser()
        from g1stack.sim.view.app import ViewApp

        self.recording = None
        self.app = ViewApp(
            lambda: self.recording, live=True, port=port, title="g1stack eval: env 0, live",
            status=lambda: "evaluating: env 0's episode as it runs",
        ).start()  # fmt: skip
        print(f"view: {self.app.url}  (env 0's episode, live; then its replay)", flush=True)

    def add_row(self, row: dict) -> None:
        from g1stack.contract.g1_constants import g1_robot_spec
        from g1stack.sim.view.recording import Recording

        if self.recording is None:
            names = g1_robot_spec().joint_names
            if row["robot_joint_pos"].shape[0] != len(names):
                return  # another variant: only the replay (from episode.npz) knows its names
            self.recording = Recording(names, names)
        self.recording.append(
            float(row["t"]), "EVAL", row["robot_joint_pos"], row["robot_root_quat"],
            root_pos=row["robot_root_pos"], ref_q=row["reference_joint_pos"],
            ref_root_pos=row["reference_root_pos"], ref_root_quat=row["reference_root_quat"],
        )  # fmt: skip

    def stop(self) -> None:
        self.app.stop()


def _plots(report: dict[str, Any], out: Path) -> list[str]:
    from g1stack.train.plots import plot_tracking_errors

    sections = {k: report[k] for k in ("per_joint_error_rad", "per_body_error_m", "title")}
    if any(v is None for k in ("per_joint_error_rad", "per_body_error_m") for v in sections[k].values()):
        return []  # an episode set without a single measured row: nothing to draw
    try:
        return [str(p) for p in plot_tracking_errors(sections, out)]
    except (ImportError, ValueError) as exc:  # no matplotlib: the report still counts
        report["plots_error"] = str(exc)
        return []


def _sim2sim_summary(sim: dict[str, Any], path: Path) -> dict[str, Any]:
    tracking = sim.get("tracking") or {}
    motion = tracking.get("motion") or {}
    keys = ("ok", "fell", "max_tilt_deg", "min_pelvis_height_m", "safety_event_count", "stop_reason", "perturbation")
    summary = {k: sim.get(k) for k in keys}
    summary["motion_rms_error_rad"] = motion.get("rms_rad")
    summary["motion_max_error_rad"] = motion.get("max_rad")
    summary["safety_events"] = [
        {k: e.get(k) for k in ("t_s", "trigger", "reason")} for e in sim.get("safety_events", [])
    ]
    summary["report"] = str(path)
    if "render" in sim:
        summary["render"] = sim["render"]
    return summary


def _num(value: Any, spec: str = ".4f") -> str:
    return format(value, spec) if isinstance(value, (int, float)) and value == value else "-"


def format_report(report: dict[str, Any]) -> str:
    """The human-readable summary of an evaluation report."""
    lines = [
        f"policy       {report.get('policy')}",
        f"motion       {report.get('motion')}   episodes {report['num_episodes']}   randomization "
        f"{report.get('randomization')}{' + pushes' if report.get('pushes') else ''}   seed {report.get('seed')}",
        f"success      {100.0 * report['success_rate']:.1f} %   falls {100.0 * report['fall_rate']:.1f} %   "
        f"mean length {report['mean_episode_length_s']:.2f} s",
        "",
        f"{'error':<32}{'mean':>10}{'median':>10}{'p90':>10}",
    ]
    for key, label in _ERROR_ROWS:
        row = report.get(key) or {}
        lines.append(f"{label:<32}{_num(row.get('mean')):>10}{_num(row.get('median')):>10}{_num(row.get('p90')):>10}")
    joints = {k: v for k, v in (report.get("per_joint_error_rad") or {}).items() if v is not None}
    if joints:
        worst = sorted(joints.items(), key=lambda kv: kv[1], reverse=True)[:3]
        lines.append("worst joints " + ", ".join(f"{name} {value:.3f} rad" for name, value in worst))
    if report.get("render"):
        lines.append(f"render       {_render_line(report['render'])}")
    sim = report.get("sim2sim")
    if sim:
        verdict = "ok" if sim.get("ok") else ("FELL" if sim.get("fell") else "not ok")
        lines += [
            "",
            f"sim2sim      {verdict}   max tilt {_num(sim.get('max_tilt_deg'), '.1f')}°   motion rms "
            f"{_num(sim.get('motion_rms_error_rad'), '.3f')} rad   safety events {sim.get('safety_event_count')}"
            f"   perturbation {sim.get('perturbation') or 'none'}",
            f"             {sim.get('report')}",
        ]
        if sim.get("render"):
            lines.append(f"             render {_render_line(sim['render'])}")
    return "\n".join(lines)


def _render_line(render: dict[str, Any]) -> str:
    """One line about a replay: where its GIF (or frames) went, or why there is none."""
    if "error" in render:
        return f"failed: {render['error']}"
    where = render.get("mp4") or render.get("gif") or render.get("frames_dir")
    return f"{render.get('frames')} frames, {where}, sheet {render.get('contact_sheet')}"
