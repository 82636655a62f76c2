"""``g1stack view``: the live 3D view of a running deploy daemon, in a browser; and the handler of ``log view``.

Light at import (no mujoco, no viser): the heavy imports happen in the handlers.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from g1stack.cli_format import add_command, command_errors

DEFAULT_PORT = 8080
LOOPBACK = "127.0.0.1"


def add_server_options(p: argparse.ArgumentParser) -> None:
    """The options every view command shares: where the page is served and what it plots."""
    p.add_argument(
        "--host",
        default=LOOPBACK,
        metavar="ADDR",
        help="address the page is served on (default 127.0.0.1: this machine only). Opening it to the network is "
        "explicit: --host 0.0.0.0 (anyone who reaches the port sees the robot; the view cannot command it)",
    )
    p.add_argument(
        "--port", type=int, default=DEFAULT_PORT, metavar="N", help="port (default 8080; the next free one if taken)"
    )
    p.add_argument(
        "--joints",
        nargs="+",
        metavar="JOINT",
        help="joints to plot (default left_hip_pitch_joint left_knee_joint left_ankle_pitch_joint)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="serve for S seconds, then exit (default: until Ctrl-C)")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = add_command(
        subparsers,
        "view",
        help="live 3D view of a running deploy daemon in a browser (robot, commanded ghost, reference, plots)",
        description="""
            Attach to a running `g1stack deploy` through its control socket and serve a 3D view of it at
            http://127.0.0.1:8080: the measured pose (joints and IMU; the pelvis position too on the sim backend),
            the commanded targets as an orange ghost, the policy's reference motion as a blue ghost, the mode,
            the safety events and live plots of a few joints. It reads the daemon at its own rate (30 Hz) in its
            own process: the daemon copies a few rows per request on its control thread, never on its tick.
            On a robot, forward the socket: ssh -L /tmp/g1.sock:/run/user/1000/g1stack/deploy.sock robot, then
            g1stack view --socket /tmp/g1.sock. Needs the view extra (pip install 'g1stack[view]') and mujoco.
            docs/sim.md#live-view.

            examples:
              g1stack view                                   # the daemon on the default socket
              g1stack view --socket /tmp/g1.sock --port 8090 --joints left_knee_joint right_knee_joint
              g1stack deploy --sim --view                    # the same, started with the daemon
              g1stack log view runs/deploy/20250101-120000-sim2sim    # a recorded session, with a timeline
        """,
    )
    p.add_argument("--socket", metavar="PATH", help="the daemon's control socket (default: the daemon's default path)")
    p.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="how often the view reads the daemon (30)")
    p.add_argument("--variant", default="g1_29dof", help="robot variant drawn (default g1_29dof)")
    p.add_argument(
        "--nice",
        type=int,
        default=10,
        metavar="N",
        help="lower this process's CPU priority by N (default 10): beside a daemon on the same cores the view "
        "yields to it (0: no change)",
    )
    add_server_options(p)
    p.set_defaults(handler=_view)


def _check_host(host: str) -> None:
    if host not in (LOOPBACK, "localhost", "::1"):
        print(f"view: serving on {host}: anyone who can reach this port sees the robot", file=sys.stderr)


def _model(variant: str):
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.sim.g1_model import build_g1_model

    return build_g1_model(g1_robot_spec(variant))


def require_viser() -> None:
    from g1stack.contract.errors import G1StackError

    try:
        import viser  # noqa: F401
    except ImportError:
        raise G1StackError("the view needs viser: pip install 'g1stack[view]'") from None


def _serve(app, duration_s: float | None) -> int:
    print(f"view: {app.url}  (Ctrl-C to stop)", flush=True)
    try:
        app.run(duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0


def _view(args: argparse.Namespace) -> int:
    require_viser()
    from g1stack.sim.view.app import ViewApp
    from g1stack.sim.view.daemon_feed import DaemonFeed

    _check_host(args.host)
    if args.nice > 0:
        os.nice(args.nice)
    feed = DaemonFeed(args.socket, rate_hz=args.rate).start()
    try:
        app = ViewApp(
            lambda: feed.recording, live=True, model=_model(args.variant), host=args.host, port=args.port,
            title="g1stack view: live", plot_joints=args.joints, status=lambda: feed.status,
        )  # fmt: skip
        return _serve(app, args.duration)
    finally:
        feed.stop()


def serve_replay(
    source: str | Path, *, host: str = LOOPBACK, port: int = DEFAULT_PORT, plot_joints=None, duration_s=None
) -> int:
    """Serve the replay view of ``source`` (see :func:`~g1stack.sim.view.replay_sources.load_recording`) until
    Ctrl-C or ``duration_s``."""
    require_viser()
    from g1stack.sim.view.app import ViewApp
    from g1stack.sim.view.replay_sources import RecordingError, load_recording

    with command_errors("log view", RecordingError, ValueError, OSError):
        recording = load_recording(source)
    _check_host(host)
    app = ViewApp(
        recording, live=False, model=_model("g1_29dof"), host=host, port=port,
        title=f"g1stack view: {Path(source).name}", plot_joints=plot_joints,
        status=lambda: f"replay of {source}: {len(recording)} rows",
    )  # fmt: skip
    return _serve(app, duration_s)


def log_view(args: argparse.Namespace) -> int:
    """``g1stack log view SOURCE``: a recording with a timeline (registered by g1stack.deploy.cli)."""
    return serve_replay(args.source, host=args.host, port=args.port, plot_joints=args.joints, duration_s=args.duration)
