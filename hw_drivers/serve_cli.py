"""``g1stack sim serve``: the simulated G1 behind the robot's own transport, for sim2sim with the robot's profile.

Module level stays light (no mujoco, no cyclonedds): ``g1stack --help`` must not load them.
"""

from __future__ import annotations

import argparse
import sys

from g1stack.cli_format import HelpFormatter

TRANSPORTS = ("dds",)
"""Transports ``sim serve`` speaks. dds: Unitree's rt/lowstate + rt/lowcmd, the G1's low-level interface."""


def _transport(text: str) -> str:
    if text not in TRANSPORTS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not served: --transport {' | '.join(TRANSPORTS)} (the G1's own low-level interface). "
            "The in-process MuJoCo backend needs no server: `g1stack deploy --backend sim`"
        )
    return text


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from g1stack.hw_drivers.simulated.dds_g1 import add_peer_arguments

    sim = subparsers.add_parser(
        "sim",
        help="serve the simulated G1 on the robot's own transport (DDS), for sim2sim with the robot's profile",
        formatter_class=HelpFormatter,
        description=(
            "The MuJoCo G1 as a robot on the network: run your robot profile against it before the robot.\n\n"
            "examples:\n"
            "  g1stack sim serve --transport dds                         # domain 1 on lo, in the elastic band\n"
            "  g1stack sim serve --transport dds --hold none             # free standing: the policy must balance\n"
            "  g1stack deploy --profile configs/deploy/unitree_dds_sim.yaml   # in a second terminal"
        ),
    )
    actions = sim.add_subparsers(dest="action", metavar="ACTION", required=True)
    serve = actions.add_parser(
        "serve",
        help="a simulated G1 publishing rt/lowstate and obeying rt/lowcmd, like the robot (Ctrl-C stops)",
        formatter_class=HelpFormatter,
        description=(
            "Run the MuJoCo G1 — the same model, 5 ms physics steps and solver settings as the sim backend —\n"
            "in real time as a robot on DDS: it publishes LowState_ on rt/lowstate at 500 Hz (tick, pelvis IMU,\n"
            "29 motors, wireless-remote bytes, CRC) and applies every LowCmd_ from rt/lowcmd whose CRC and\n"
            "mode_machine are right, each motor slot's PD law at every physics step, exactly as the robot's motor\n"
            "drivers do. The codecs and CRC are the unitree_dds backend's own. Traffic stays on --interface\n"
            "(lo: loopback only). The robot profile, with only interface and domain changed\n"
            "(configs/deploy/unitree_dds_sim.yaml), drives it unchanged.\n\n"
            "holding the robot (--hold):\n"
            "  band    Unitree's elastic band pulls the pelvis toward a point 5 cm above standing height (the\n"
            "          gantry): the robot hangs while the daemon damps and stands; release it with\n"
            "          --release-band-after S or by typing `band off`, then it stands on its own (default)\n"
            "  none    free on the floor from the start: without a balancing controller it falls\n"
            "  fixed   pelvis pinned 0.3 m up, feet clear, links weightless: a test stand\n\n"
            "the wireless remote (LowState_.wireless_remote, what the daemon's remote chords read):\n"
            "  --remote-file PATH   YAML/JSON re-read when it changes, e.g. `keys: L2+B` or {keys: [R1, A], ly: 0.5}\n"
            "  console lines        press L2+B | hold R1 | release | stick ly 0.5 | band off | status | quit\n"
            "                       (on when stdin is a terminal; `help` lists them)\n\n"
            "examples:\n"
            "  g1stack sim serve --transport dds --hold band --release-band-after 6\n"
            "  g1stack sim serve --transport dds --hold none --domain 7 --pelvis-log out/pelvis.npz\n"
            "  echo 'keys: L2+B' > remote.yaml; g1stack sim serve --transport dds --remote-file remote.yaml"
        ),
    )
    serve.add_argument(
        "--transport", type=_transport, required=True, metavar="dds", help="the robot transport to serve: dds"
    )
    add_peer_arguments(serve, hold_default="band", wait_default=True)
    serve.add_argument(
        "--console",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="read remote/band commands from stdin (default: when stdin is a terminal)",
    )
    serve.add_argument(
        "--pelvis-log",
        metavar="PATH",
        default=None,
        help="write the simulator's pelvis (t, pos, quat; privileged, for sim2sim figures) to PATH.npz on exit",
    )
    serve.set_defaults(handler=_serve)


def _serve(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.registry import unavailable_reason
    from g1stack.hw_drivers.simulated.dds_g1 import check_peer_arguments, serve

    problem = check_peer_arguments(args)
    if problem is not None:
        print(f"g1stack sim serve: error: {problem}", file=sys.stderr)
        return 2
    reason = unavailable_reason("unitree_dds")
    if reason is not None:
        print(f"g1stack sim serve: error: --transport dds needs cyclonedds: {reason}", file=sys.stderr)
        return 2
    console = sys.stdin.isatty() if args.console is None else args.console
    return serve(args, console=console, pelvis_log=args.pelvis_log)
