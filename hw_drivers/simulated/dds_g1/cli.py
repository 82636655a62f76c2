"""The peer process's command line: its options (shared with ``g1stack sim serve``), their checks, ``serve`` (run
until Ctrl-C) and ``main`` (``python -m g1stack.hw_drivers.simulated.dds_g1``)."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import socket
import sys

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.simulated.dds_g1.constants import HOLDS, MAX_DOMAIN_ID, MODULE
from g1stack.hw_drivers.simulated.dds_g1.control import _console_control, _stdio_control
from g1stack.hw_drivers.simulated.dds_g1.peer import G1Peer
from g1stack.hw_drivers.simulated.dds_g1.pelvis_log import PelvisRecorder
from g1stack.hw_drivers.types import HardwareError


def add_peer_arguments(
    parser: argparse.ArgumentParser, *, hold_default: str = "fixed", wait_default: bool = False
) -> None:
    """The peer's options, shared by ``python -m …dds_g1`` (DdsG1Device) and ``g1stack sim serve``."""
    parser.add_argument(
        "--domain",
        type=int,
        default=1,
        metavar="N",
        help="DDS domain id, 0..232 (default 1, the simulators' convention; the robot uses 0)",
    )
    parser.add_argument(
        "--interface",
        default="lo",
        help="network interface to bind (default lo: loopback only, nothing leaves 127.0.0.1)",
    )
    parser.add_argument(
        "--hold",
        choices=HOLDS,
        default=hold_default,
        help="none: free on the floor, it must balance; band: Unitree's elastic band holds the "
        "pelvis; fixed: pelvis pinned on a stand, feet clear (default: %(default)s)",
    )
    parser.add_argument(
        "--release-band-after",
        type=float,
        default=None,
        metavar="S",
        help="--hold band: release the band S s (simulated) after the first LowCmd_ with any motor gain "
        "(default: keep it; `band off` on the console releases it by hand)",
    )
    parser.add_argument(
        "--remote-file",
        metavar="PATH",
        default=None,
        help="YAML/JSON file with the wireless-remote keys and sticks, re-read when it changes "
        "(e.g. `keys: L2+B`; see g1stack.hw_drivers.simulated.remote_input)",
    )
    parser.add_argument(
        "--wait-for-lowcmd",
        action=argparse.BooleanOptionalAction,
        default=wait_default,
        help="hold the physics still, the robot standing in its keyframe, until the first LowCmd_ is applied (as the "
        "in-process sim backend starts with its controller; LowState_ flows meanwhile) (default: %(default)s)",
    )
    parser.add_argument("--variant", default="g1_29dof", help="G1 variant: joints and mode_machine (%(default)s)")
    parser.add_argument("--mode-machine", type=int, default=None, help="mode_machine to report (default: variant's)")
    parser.add_argument(
        "--plant",
        default="auto",
        choices=("auto", "mujoco", "joint_space"),
        help="auto: the MuJoCo G1 if mujoco is installed; joint_space: no MuJoCo (--hold fixed only)",
    )
    parser.add_argument("--rate", type=float, default=500.0, help="LowState_ rate, Hz (default 500, the robot's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault draws and sensor noise")
    parser.add_argument("--lease", type=float, default=None, metavar="S", help="DDS lease duration, s (default 10)")


def check_peer_arguments(args: argparse.Namespace) -> str | None:
    """Why these peer options cannot run (one clear sentence), or None."""
    from g1stack.contract.g1_constants import g1_variants

    if not 0 <= args.domain <= MAX_DOMAIN_ID:
        return f"--domain must be 0..{MAX_DOMAIN_ID}, got {args.domain}"
    if args.variant not in g1_variants():
        return f"unknown --variant {args.variant!r}; known: {', '.join(g1_variants())}"
    try:
        socket.if_nametoindex(args.interface)
    except OSError:
        names = ", ".join(name for _, name in socket.if_nameindex())
        return f"--interface {args.interface!r} is not a network interface of this machine; it has: {names}"
    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 2000.0):
        return f"--rate must be 1..2000 Hz, got {args.rate}"
    if args.lease is not None and not (math.isfinite(args.lease) and args.lease > 0.0):
        return f"--lease must be a positive number of seconds, got {args.lease}"
    if args.release_band_after is not None:
        if args.hold != "band":
            return f"--release-band-after needs --hold band (the robot is held {args.hold!r}: there is no band)"
        if not (math.isfinite(args.release_band_after) and args.release_band_after >= 0.0):
            return f"--release-band-after must be >= 0 s, got {args.release_band_after}"
    if args.plant == "joint_space" and args.hold != "fixed":
        return f"--hold {args.hold} needs the MuJoCo G1: the joint-space plant has no floating base (--hold fixed)"
    if args.remote_file is not None:
        from g1stack.hw_drivers.simulated.remote_input import RemoteInputError, read_remote_file

        try:
            read_remote_file(args.remote_file)
        except RemoteInputError as exc:
            return str(exc)
    return None


def serve(args: argparse.Namespace, *, console: bool = False, pelvis_log: str | None = None) -> int:
    """Run the simulated G1 until Ctrl-C, SIGTERM or ``quit``: what ``g1stack sim serve --transport dds`` does."""
    problem = check_peer_arguments(args)
    if problem is not None:
        raise HardwareError(problem)
    robot = g1_robot_spec(args.variant)
    peer = G1Peer(domain_id=args.domain, interface=args.interface, variant=args.variant,
                  mode_machine=args.mode_machine, log_joints=robot.joint_names, plant=args.plant, rate_hz=args.rate,
                  seed=args.seed, lease_s=args.lease, hold=args.hold, release_band_after_s=args.release_band_after,
                  remote_file=args.remote_file, wait_for_lowcmd=args.wait_for_lowcmd)  # fmt: skip
    signal.signal(signal.SIGTERM, lambda *_: peer.stop())
    band = ""
    if args.hold == "band":
        after = args.release_band_after
        band = " (released %s)" % ("by hand: `band off`" if after is None else f"{after:g} s after the first LowCmd_")
    print(f"g1stack sim serve: simulated G1 {args.variant} ({peer.plant_kind}, physics dt {peer.plant.dt * 1e3:g} ms) "
          f"on DDS domain {args.domain}, interface {args.interface}: rt/lowstate at {args.rate:g} Hz, rt/lowcmd in; "
          f"mode_machine {peer.mode_machine}; hold {args.hold}{band}.", file=sys.stderr, flush=True)  # fmt: skip
    wait = "the robot stands still in its keyframe until the first LowCmd_; " if peer.wait_for_lowcmd else ""
    hint = "; type `help` for the remote and band commands" if console else ""
    print(f"{wait}Ctrl-C stops{hint}", file=sys.stderr, flush=True)
    recorder = PelvisRecorder(peer, pelvis_log).start() if pelvis_log and peer.plant_kind == "mujoco" else None
    try:
        with contextlib.suppress(KeyboardInterrupt):
            peer.run(_console_control if console else None, None)
    finally:
        if recorder is not None:
            summary = recorder.stop_and_save()
            print(f"pelvis log {pelvis_log}: {json.dumps(summary)}", file=sys.stderr, flush=True)
    stats = peer.stats
    print(f"stopped: LowState_ published {stats['lowstate_published']}, LowCmd_ applied {stats['lowcmd_applied']}, "
          f"CRC rejected {stats['lowcmd_crc_rejected']}, other robot's mode_machine "
          f"{stats['lowcmd_mode_machine_rejected']}", file=sys.stderr, flush=True)  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the peer process (``python -m g1stack.hw_drivers.simulated.dds_g1 --help``)."""
    parser = argparse.ArgumentParser(prog=f"python -m {MODULE}", description="A simulated G1 on rt/lowstate and "
                                     "rt/lowcmd (Cyclone DDS), driven by the MuJoCo plant. Users: `g1stack sim serve "
                                     "--transport dds`.")  # fmt: skip
    add_peer_arguments(parser)
    parser.add_argument("--log-joints", default="", help="comma-separated joints the command log records (all)")
    parser.add_argument(
        "--control",
        choices=("stdio", "none"),
        default="none",
        help="stdio: JSON control channel on stdin/stdout (used by DdsG1Device); none: run until ^C",
    )
    args = parser.parse_args(argv)
    if args.control == "none":
        return serve(args)
    problem = check_peer_arguments(args)
    if problem is not None:
        parser.error(problem)
    # Replies go to the original stdout; anything else printed to stdout lands on stderr instead.
    proto_out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    robot = g1_robot_spec(args.variant)
    log_joints = tuple(n for n in args.log_joints.split(",") if n) or robot.joint_names
    peer = G1Peer(domain_id=args.domain, interface=args.interface, variant=args.variant,
                  mode_machine=args.mode_machine, log_joints=log_joints, plant=args.plant, rate_hz=args.rate,
                  seed=args.seed, lease_s=args.lease, hold=args.hold, release_band_after_s=args.release_band_after,
                  remote_file=args.remote_file, wait_for_lowcmd=args.wait_for_lowcmd)  # fmt: skip
    signal.signal(signal.SIGTERM, lambda *_: peer.stop())
    ready = {"ready": True, "plant": peer.plant_kind, "dt": peer.plant.dt, "joints": list(robot.joint_names),
             "mode_machine": peer.mode_machine, "pid": os.getpid(), "hold": peer.hold}  # fmt: skip
    proto_out.write(json.dumps(ready) + "\n")
    proto_out.flush()
    with contextlib.suppress(KeyboardInterrupt):
        peer.run(_stdio_control(proto_out), os.getppid())
    return 0
