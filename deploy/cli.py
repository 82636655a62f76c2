"""``g1stack deploy``, ``g1stack ctl …`` and ``g1stack log …``: the daemon, its client, its logs.

Mounted by ``g1stack.cli`` through ``register(subparsers)``; ``python -m g1stack.deploy.cli …`` runs the same
commands standalone. Heavy imports (numpy, onnxruntime, the backends) happen inside the handlers only, so
``g1stack ctl status`` on the robot starts in milliseconds.

It stays one module past ~600 lines on purpose: it is only the command line of the deploy area (argument parsers
and thin handlers that call the modules doing the work), and one file shows every flag of the three commands side
by side, with the lazy-import rule kept in one place.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from g1stack.cli_format import (
    HelpFormatter,
    add_json_flag,
    add_view_options,
    command_errors,
    resolve_profile_option,
    run_main,
)

if TYPE_CHECKING:
    from g1stack.deploy.config import DeployConfig

    # generic in typeshed only: at run time argparse's class takes no subscript
    _Subparsers = argparse._SubParsersAction[argparse.ArgumentParser]

CTL_ACTIONS: tuple[tuple[str, str], ...] = (
    ("status", "mode, policy, per-stage latency (median/p99), overruns, safety events, backend health"),
    ("stand", "STAND: blend from the measured pose to the default pose (from PASSIVE, DAMP, RUN)"),
    ("run", "RUN the loaded policy (from a completed STAND)"),
    ("stop", "DAMP (kp = 0, damping only)"),
    ("estop", "ESTOP: damping, latched until `ctl reset`"),
    ("reset", "leave ESTOP for DAMP"),
)


def register(subparsers: _Subparsers) -> None:
    """Add ``deploy``, ``ctl`` and ``log`` to the g1stack command."""
    _register_deploy(subparsers)
    _register_ctl(subparsers)
    _register_log(subparsers)


def _register_deploy(subparsers: _Subparsers) -> None:
    deploy = subparsers.add_parser(
        "deploy",
        help="run the deploy daemon: an ONNX policy on a backend, behind the safety layer",
        formatter_class=HelpFormatter,
        description=(
            "Run the realtime controller: the policy loop at the policy's rate, a 500 Hz command writer, the\n"
            "safety layer, the PASSIVE/DAMP/STAND/RUN/ESTOP state machine, the control socket (`g1stack ctl`)\n"
            "and the blackbox. SIGINT/SIGTERM stop it with the damping command. docs/deploy/daemon.md.\n\n"
            "examples:\n"
            "  g1stack deploy --profile configs/deploy/g1_real.yaml\n"
            "  g1stack deploy --profile configs/deploy/sim_standing.yaml --keyboard\n"
            "  g1stack deploy --sim --headless --duration 60 -o out/sim2sim --report\n"
            "  g1stack deploy --sim --policy walk.onnx --headless --duration 20 -o out/walk --report\n"
            "  g1stack deploy --profile unitree_dds_pair --headless --duration 5 -o out/dds --report"
        ),
    )
    source = deploy.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--profile",
        metavar="NAME_OR_YAML",
        help="deploy profile: a name (configs/deploy/NAME.yaml, shipped) or a path; a hardware profile "
        "(configs/hw/) is refused with a pointer to the deploy profiles",
    )
    source.add_argument(
        "--sim",
        dest="backend",
        action="store_const",
        const="sim",
        help="the MuJoCo G1 in real time, STAND gains that stand unaided, the builtin standing policy",
    )
    # `--backend sim`, the old spelling of --sim (a choice of one): kept for one release.
    source.add_argument("--backend", dest="backend", choices=("sim",), help=argparse.SUPPRESS)
    deploy.add_argument(
        "--policy",
        metavar="ONNX_OR_NAME",
        help="policy to arm (overrides the profile's): an ONNX path or a shipped policy's name (g1_squat_deepmimic)",
    )
    deploy.add_argument(
        "--hold",
        choices=("none", "band", "fixed"),
        help="--sim: how the robot is held (default none: it stands by itself; band: elastic band)",
    )
    deploy.add_argument(
        "--headless",
        action="store_true",
        help="nobody at the terminal: no keyboard; --sim starts straight into STAND → RUN",
    )
    deploy.add_argument("--keyboard", action="store_true", help="keys d/s/r/space/x/q control the daemon")
    deploy.add_argument("--startup", choices=("passive", "damp", "stand", "run"), help="mode to go to by itself")
    deploy.add_argument("--duration", type=float, metavar="S", help="stop (with damping) after S seconds")
    deploy.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="the session folder: config.yaml, session.log, blackbox, and --report's files (default: a new folder "
        "in runs/deploy/)",
    )
    deploy.add_argument("--session-dir", dest="output", metavar="DIR", help=argparse.SUPPRESS)  # old -o, one release
    deploy.add_argument(
        "--report",
        nargs="?",
        action=_ReportAction,
        default=False,
        metavar="DIR",
        help="sim2sim: also write report.json and plots into the session folder (needs --duration); the old "
        "`--report DIR` still means `-o DIR --report`",
    )
    deploy.add_argument("--socket", metavar="PATH", help="control socket path (default: $XDG_RUNTIME_DIR or /tmp)")
    deploy.add_argument("--no-control", action="store_true", help="do not open the control socket")
    deploy.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO (a note says if refused)")
    deploy.add_argument("--quiet", action="store_true", help="session log to the file only, not the console")
    add_view_options(
        deploy,
        "also serve the live 3D view (`g1stack view`, its own process, on 127.0.0.1) of this daemon; needs the view "
        "extra and mujoco on this machine",
    )
    deploy.set_defaults(handler=_deploy)


class _ReportAction(argparse.Action):
    """``--report``: a flag; ``--report DIR`` (the spelling before -o, kept for one release) also sets -o DIR."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        if values is not None:
            if namespace.output not in (None, values):
                parser.error(f"--report {values} and -o {namespace.output} name two folders; give -o DIR --report")
            namespace.output = values
        namespace.report = True


def _register_ctl(subparsers: _Subparsers) -> None:
    ctl = subparsers.add_parser(
        "ctl",
        help="control a running deploy daemon over its local socket",
        formatter_class=HelpFormatter,
        description=(
            "Talk to the deploy daemon on its Unix socket (JSON lines, mode 0600; docs/deploy/daemon.md).\n"
            "Exit status 0 when the daemon accepted the request, 1 when it refused it, 2 when none is running.\n\n"
            "examples:\n"
            "  g1stack ctl status\n"
            "  g1stack ctl stand && g1stack ctl run\n"
            "  g1stack ctl set-command --velocity 0.5 0 0\n"
            "  g1stack ctl stop\n"
            "  g1stack ctl load-policy runs/export/walk.onnx --json"
        ),
    )
    actions = ctl.add_subparsers(dest="ctl_action", metavar="ACTION", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--socket", metavar="PATH", help="control socket (default: the daemon's default path)")
        add_json_flag(p, "print the daemon's JSON reply")
        p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds to wait for the reply (5)")

    for name, text in CTL_ACTIONS:
        p = actions.add_parser(name, help=text, formatter_class=HelpFormatter,
                               description=f"{text}.\n\nexample:\n  g1stack ctl {name}")  # fmt: skip
        common(p)
        p.set_defaults(handler=_ctl, ctl_op=name)
    lp = actions.add_parser(
        "load-policy",
        help="load and check a policy, then swap it in (only in DAMP or PASSIVE)",
        formatter_class=HelpFormatter,
        description=(
            "Load an ONNX policy with its PolicySpec, run every contract check against the robot and backend,\n"
            "and swap it in. Refused (with the field that differs) unless the daemon is in DAMP or PASSIVE.\n\n"
            "example:\n  g1stack ctl load-policy runs/export/walk.onnx"
        ),
    )
    lp.add_argument("path", help="the ONNX file (resolved here, so a relative path works)")
    common(lp)
    lp.set_defaults(handler=_ctl, ctl_op="load-policy")
    sc = actions.add_parser(
        "set-command",
        help="set the velocity command of a policy that reads one",
        formatter_class=HelpFormatter,
        description=(
            "Velocity command for policies with a velocity_command observation term: vx m/s, vy m/s, yaw rate\n"
            "rad/s, clipped to the profile's run.max_velocity. --motion is refused: a policy tracks the one\n"
            "motion its contract names.\n\n"
            "examples:\n  g1stack ctl set-command --velocity 0.5 0 0\n  g1stack ctl set-command --velocity 0 0 0"
        ),
    )
    group = sc.add_mutually_exclusive_group(required=True)
    group.add_argument("--velocity", nargs=3, type=float, metavar=("VX", "VY", "WZ"), help="m/s, m/s, rad/s")
    group.add_argument(
        "--motion",
        metavar="NAME",
        help="restart the policy's motion NAME from its first frame (other names are refused)",
    )
    common(sc)
    sc.set_defaults(handler=_ctl, ctl_op="set-command")


def _register_log(subparsers: _Subparsers) -> None:
    lg = subparsers.add_parser(
        "log",
        help="deploy session logs: summaries, plots, sim2sim renders, the 3D replay, MCAP for Foxglove",
        formatter_class=HelpFormatter,
        description=(
            "Read a deploy session (its folder or a blackbox*.npz) back.\n\n"
            "examples:\n  g1stack log plot runs/deploy/20250101-120000-sim2sim -o out/plots\n"
            "  g1stack log render out/sim2sim\n"
            "  g1stack log export runs/deploy/20250101-120000-sim2sim --mcap -o out/session.mcap"
        ),
    )
    actions = lg.add_subparsers(dest="log_action", metavar="ACTION", required=True)
    plot = actions.add_parser(
        "plot",
        help="PNG plots: joint tracking, commands vs limits, loop timing histogram, safety events",
        formatter_class=HelpFormatter,
        description=(
            "Write joint_tracking.png, commands_vs_limits.png, loop_timing.png and safety_events.png from a\n"
            "session folder (its blackbox.npz, else the newest fault dump) or a blackbox*.npz. Needs matplotlib.\n\n"
            "examples:\n"
            "  g1stack log plot runs/deploy/20250101-120000-sim2sim -o out/plots\n"
            "  g1stack log plot runs/deploy/…/blackbox-1-safety-fall.npz -o out/fall --joints left_knee_joint"
        ),
    )
    plot.add_argument("source", help="session folder or blackbox*.npz")
    plot.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for the PNGs")
    plot.add_argument("--joints", nargs="+", metavar="JOINT", help="only these joints in the per-joint plots")
    plot.set_defaults(handler=_log_plot)
    show = actions.add_parser(
        "show",
        help="what a session recorded: time span, rows, modes, events (a killed session: from its journal)",
        formatter_class=HelpFormatter,
        description=(
            "Summarise a session folder, a blackbox*.npz or a journal folder. A session without its final\n"
            "blackbox.npz (SIGKILL, OOM, power loss) is read from journal/, fsynced every second.\n\n"
            "examples:\n  g1stack log show runs/deploy/20250101-120000-sim2sim --json"
        ),
    )
    show.add_argument("source", help="session folder, blackbox*.npz or journal folder")
    add_json_flag(show, "one JSON object on stdout")
    show.set_defaults(handler=_log_show)
    export = actions.add_parser(
        "export",
        help="the blackbox and events as MCAP for Foxglove (lossless: read back to the same arrays and meta)",
        formatter_class=HelpFormatter,
        description=(
            "Write a session folder's blackbox (its blackbox.npz, else its journal, else the newest fault dump),\n"
            "a blackbox*.npz or a journal folder as MCAP: JSON messages with jsonschema schemas on /joint_states,\n"
            "/imu, /command, /policy, /loop_timing, /writer_timing, /tick, /mode (changes), /events and\n"
            "/safety_events (foxglove.Log), timed by the robot's time.monotonic(). Open the file in Foxglove\n"
            "(Open local file(s), Ctrl+O, or drag it in). The default output is the npz's path with .mcap (a journal:\n"
            "SESSION/blackbox.mcap); an existing file is kept unless --force. docs/deploy/daemon.md.\n\n"
            "examples:\n"
            "  g1stack log export runs/deploy/20250101-120000-sim2sim --mcap\n"
            "  g1stack log export runs/deploy/…/blackbox-1-safety-fall.npz --mcap -o out/fall.mcap --force"
        ),
    )
    export.add_argument("source", help="session folder, blackbox*.npz or journal folder")
    export_format = export.add_mutually_exclusive_group(required=True)
    export_format.add_argument("--mcap", action="store_true", help="MCAP (Foxglove, mcap.dev): the only format")
    export.add_argument("-o", "--output", metavar="OUT.mcap", help="file to write (default: beside the npz)")
    export.add_argument("--force", action="store_true", help="overwrite an existing output file")
    export.set_defaults(handler=_log_export)
    render = actions.add_parser(
        "render",
        help="replay a sim2sim report folder offscreen: PNG frames, contact sheet, GIF (MP4 with ffmpeg)",
        formatter_class=HelpFormatter,
        description=(
            "Rebuild the robot's motion of a sim2sim report folder (`deploy --sim --duration S --report`: the\n"
            "simulator's pelvis.npz joined by time with the blackbox's joints) and render it offscreen into\n"
            "DIR: frames/, contact_sheet.png, run.gif and run.mp4 (with the ffmpeg of the sim extra). Needs mujoco\n"
            "and EGL or OSMesa without a display. Was `python -m g1stack.sim.replay REPORT_DIR`.\n\n"
            "examples:\n"
            "  g1stack log render out/sim2sim                  # into out/sim2sim/render/\n"
            "  g1stack log render out/sim2sim -o out/replay --fps 20"
        ),
    )
    render.add_argument("source", metavar="REPORT_DIR", help="a sim2sim report folder (pelvis.npz + blackbox.npz)")
    render.add_argument("-o", "--output", metavar="DIR", help="folder to write into (default REPORT_DIR/render)")
    render.add_argument("--fps", type=float, default=10.0, help="frames per second of the replay (default 10)")
    add_json_flag(render, "print the result as JSON")
    render.set_defaults(handler=_log_render)
    view = actions.add_parser(
        "view",
        help="replay a session or an eval episode in the browser's 3D view, with a timeline",
        formatter_class=HelpFormatter,
        description=(
            "Serve the 3D view (the same as `g1stack view`) of a recording at http://127.0.0.1:8080, with a\n"
            "timeline, play/pause and speed: a deploy session folder or blackbox*.npz (the measured robot, the\n"
            "commanded targets as an orange ghost, the policy's reference as a blue ghost where its clip is still\n"
            "on disk, modes and events; the simulator's pelvis too for a sim2sim report), or an eval episode\n"
            "(episode.npz, written by `g1stack eval --view` and `--render`). Needs the view extra and mujoco.\n\n"
            "examples:\n"
            "  g1stack log view runs/deploy/20250101-120000-sim2sim\n"
            "  g1stack log view eval_g1_squat_deepmimic/episode.npz --port 8090 --joints left_knee_joint"
        ),
    )
    view.add_argument("source", help="session folder, blackbox*.npz, eval folder or episode.npz")
    from g1stack.sim.view.cli import add_server_options

    add_server_options(view)
    view.set_defaults(handler=_log_view)


# -- handlers ------------------------------------------------------------------------------------------------------


def _deploy(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.deploy.config import (
        ControlConfig,
        PolicyConfig,
        RealtimeConfig,
        StartupConfig,
        default_sim_config,
        load_deploy_config,
    )

    if args.report and args.duration is None:
        raise G1StackError("deploy: --report needs --duration (a sim2sim run has an end)")
    if args.hold and not args.backend:
        raise G1StackError("deploy: --hold applies to --sim; set hardware.options.hold in the profile")
    sim = args.backend == "sim"
    from g1stack.presets import resolve_policy

    config = (
        default_sim_config(hold=args.hold or "none")
        if sim
        else load_deploy_config(resolve_profile_option("deploy", args.profile, "deploy --profile"))
    )
    if args.policy:
        policy = resolve_policy(Path(args.policy).expanduser())
        config = config.replace(policy=PolicyConfig(path=str(policy.resolve())))
    if args.startup:
        config = config.replace(startup=StartupConfig(state=args.startup))
    elif args.headless and args.backend == "sim":
        config = config.replace(startup=StartupConfig(state="run"))
    if args.keyboard and not args.headless:
        config = config.replace(keyboard=True)
    elif args.headless:
        config = config.replace(keyboard=False)
    if args.socket or args.no_control:
        control = config.control
        config = config.replace(
            control=ControlConfig(
                enabled=not args.no_control, socket=args.socket or control.socket,
                max_line_bytes=control.max_line_bytes, request_timeout_s=control.request_timeout_s,
            )
        )  # fmt: skip
    if args.realtime:
        rt = config.realtime
        config = config.replace(realtime=RealtimeConfig(True, rt.writer_priority, rt.policy_priority, rt.cpus))
    view = _start_view(config, args.view_port) if args.view else None
    try:
        return _run_daemon(args, config)
    finally:
        if view is not None:
            view.terminate()
            try:
                view.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                view.kill()


def _start_view(config: DeployConfig, port: int = 8080) -> subprocess.Popen[bytes]:
    """``g1stack view`` in a child process attached to ``config``'s control socket: the view never shares the
    daemon's interpreter (nor its GIL)."""
    from g1stack.contract.errors import G1StackError
    from g1stack.deploy.control_api import default_socket_path

    if not config.control.enabled:
        raise G1StackError("deploy: --view reads the daemon through its control socket; drop --no-control")
    socket = Path(config.control.socket).expanduser() if config.control.socket else default_socket_path()
    argv = [sys.executable, "-m", "g1stack", "view", "--socket", str(socket), "--port", str(port)]
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL)


def _run_daemon(args: argparse.Namespace, config: DeployConfig) -> int:
    if args.report:
        import signal

        from g1stack.deploy.daemon import Daemon
        from g1stack.deploy.sim2sim import run_sim2sim

        blackbox_s = max(config.telemetry.blackbox_s, args.duration + 10.0)  # the report reads the whole run
        config = config.replace(telemetry=dataclasses.replace(config.telemetry, blackbox_s=blackbox_s))
        daemon = Daemon(config, session_dir=args.output, console_log=not args.quiet)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, _f: daemon.stop(f"signal {signal.Signals(signum).name}"))
        report = run_sim2sim(config, duration_s=args.duration, report_dir=daemon.session_dir, daemon=daemon)
        summary = {k: report.get(k) for k in ("ok", "fell", "max_tilt_deg", "min_pelvis_height_m",
                                               "safety_event_count", "stop_reason")}  # fmt: skip
        for key, value in summary.items():  # text, as every command's default; the whole report is the file
            print(f"{key:<22}{json.dumps(value) if isinstance(value, bool) else value}")
        print(f"report: {daemon.session_dir / 'report.json'}")
        return 0 if report.get("ok") else 1
    from g1stack.deploy.daemon import Daemon

    daemon = Daemon(config, session_dir=args.output, console_log=not args.quiet)
    reason = daemon.run(args.duration)
    print(f"deploy: stopped ({reason}); session {daemon.session_dir}", file=sys.stderr)
    return 1 if daemon.exit_error is not None else 0


def _ctl(args: argparse.Namespace) -> int:
    from g1stack.deploy.control_api import request

    op = args.ctl_op
    extra: dict[str, Any] = {}
    if op == "load-policy":
        extra["path"] = str(Path(args.path).expanduser().resolve())
    elif op == "set-command":
        if args.velocity is not None:
            extra["velocity"] = list(args.velocity)
        else:
            extra["motion"] = args.motion
    reply = request(op, socket_path=args.socket, timeout=args.timeout, **extra)
    if args.json:
        print(json.dumps(reply, indent=2))
    elif op == "status" and reply.get("ok"):
        print(format_status(reply))
    elif reply.get("ok"):
        print(f"ok: {reply.get('state', '')}".rstrip(": ") + (" (clipped)" if reply.get("clipped") else ""))
    else:
        print(f"refused: {reply.get('error', reply)}", file=sys.stderr)
    return 0 if reply.get("ok") else 1


def format_status(status: dict[str, Any]) -> str:
    """The human-readable ``ctl status``."""
    lines = [f"state      {status.get('state')}  (since {_num(status.get('since_s'))} s)"]
    policy = status.get("policy")
    lines.append(f"policy     {policy['path'] if policy else 'none'}")
    loop, writer = status.get("loop", {}), status.get("writer", {})
    lines.append(
        f"loop       {1.0 / loop.get('period_s', 0.02):g} Hz, {loop.get('ticks')} ticks, "
        f"{loop.get('overruns')} overruns, {loop.get('missed_deadlines')} missed deadlines"
    )
    lines.append(
        f"writer     {writer.get('rate_hz'):g} Hz, {writer.get('overruns')} overruns, "
        f"{writer.get('watchdog_trips')} watchdog trips, last {writer.get('last_kind')}"
    )
    lines.append("latency    median / p99 µs")
    for stage, value in status.get("latency_us", {}).items():
        lines.append(f"  {stage:<16}{_num(value.get('median_us')):>9} / {_num(value.get('p99_us'))}")
    safety = status.get("safety", {})
    lines.append(f"safety     {safety.get('events', 0)} events")
    for event in safety.get("recent", []):
        lines.append(f"  {event.get('trigger')} in {event.get('mode')} → {event.get('acted')}: {event.get('reason')}")
    backend = status.get("backend", {})
    health = backend.get("health", {})
    lines.append(
        f"backend    {backend.get('name')} {backend.get('lifecycle')}, healthy {backend.get('healthy')}, "
        f"state age {_num(backend.get('state_age_ms'))} ms, faults: {health.get('last_fault') or 'none'}"
    )
    return "\n".join(lines)


def _num(value: Any) -> str:
    if isinstance(value, (int, float)) and value == value:
        return f"{value:.1f}"
    return "-"


def _log_show(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from g1stack.deploy.telemetry import load_log

    with command_errors("log show", FileNotFoundError, ValueError, OSError):
        arrays, meta = load_log(args.source)
    t = arrays.get("t", np.zeros(0))
    names = meta.get("mode_names", {})
    modes = arrays.get("mode", np.zeros(0, dtype=np.int8))
    summary = {
        "source": meta.get("source"),
        "rows": int(t.size),
        "writer_rows": int(arrays.get("w_t", np.zeros(0)).size),
        "t_first": float(t[0]) if t.size else None,
        "t_last": float(t[-1]) if t.size else None,
        "last_mode": names.get(str(int(modes[-1])), str(int(modes[-1]))) if modes.size else None,
        "events": len(meta.get("events", [])),
        "safety_events": [e.get("trigger") for e in meta.get("safety_events", [])],
        "stop_reason": meta.get("stop_reason", ""),
        "journal_segments": meta.get("journal_segments"),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key:16s} {value}")
    return 0


def _log_view(args: argparse.Namespace) -> int:
    from g1stack.sim.view.cli import log_view  # mujoco and viser: only when a view is asked for

    return log_view(args)


def _log_render(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError

    if args.fps <= 0:
        raise G1StackError("log render: --fps must be > 0")
    if not Path(args.source).is_dir():
        raise G1StackError(f"log render: {args.source}: no such folder (a sim2sim report folder: deploy --report)")
    from g1stack.sim.replay import render_sim2sim  # mujoco: only when a render is asked for

    with command_errors("log render", FileNotFoundError, ValueError):  # a RenderError is a G1StackError already
        result = render_sim2sim(args.source, args.output, fps_out=args.fps)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['frames']} frames at {result['fps']:g} fps into {result['frames_dir']}")
    for key in ("contact_sheet", "gif", "mp4"):
        if result.get(key):
            print(f"  {result[key]}")
    for note in result.get("notes", []):
        print(f"  note: {note}")
    return 0


def _log_plot(args: argparse.Namespace) -> int:
    from g1stack.deploy.log_plots import plot_log

    with command_errors("log plot", FileNotFoundError, ValueError):
        paths = plot_log(args.source, args.output, joints=args.joints)
    for p in paths:
        print(p)
    return 0


def _log_export(args: argparse.Namespace) -> int:
    import zipfile

    from g1stack.contract.errors import G1StackError

    try:
        from g1stack.deploy.mcap_export import export_mcap

        result = export_mcap(args.source, args.output, overwrite=args.force)
    except ImportError as exc:
        raise G1StackError(f"log export --mcap needs the mcap package: pip install 'g1stack[deploy]' ({exc})") from None
    except (OSError, ValueError, zipfile.BadZipFile) as exc:  # FileNotFoundError, FileExistsError: OSError
        raise G1StackError(f"log export: {exc}") from None
    total = sum(result.messages.values())
    print(f"{result.path}  ({total} messages on {sum(1 for c in result.messages.values() if c)} topics, "
          f"{result.path.stat().st_size / 1e6:.1f} MB, {result.seconds:.1f} s)")  # fmt: skip
    if result.attachments:
        print(f"attached as .npy (no topic fits them): {', '.join(result.attachments)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """A standalone parser with only these commands (``python -m g1stack.deploy.cli``)."""
    parser = argparse.ArgumentParser(prog="g1stack", formatter_class=HelpFormatter,
                                     description="g1stack deploy commands (standalone entry point).")  # fmt: skip
    sub = parser.add_subparsers(dest="area", metavar="COMMAND", required=True)
    register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
