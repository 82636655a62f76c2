"""``g1stack hw find-port|scan|set-id|set-baud|calibrate``: the motor-bus set-up tools (registered by hw/cli.py)."""

from __future__ import annotations

import argparse
import json
import sys

from g1stack.cli_format import HelpFormatter, add_json_flag
from g1stack.hw_drivers.types import HardwareError


def _progress(text: str) -> None:
    """One progress line on stderr, rewritten in place on a terminal."""
    if sys.stderr.isatty():
        print(f"\r\x1b[2K{text}", end="", file=sys.stderr, flush=True)
    else:
        print(text, file=sys.stderr, flush=True)


def _end_progress() -> None:
    if sys.stderr.isatty():
        print(file=sys.stderr)


def register_actions(actions: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    fp = actions.add_parser(
        "find-port",
        help="which serial or CAN port a device is on: list, unplug it, list again",
        formatter_class=HelpFormatter,
        description=(
            "List the serial ports (with their /dev/serial/by-id names) and CAN interfaces, ask you to unplug the\n"
            "device (or plug it in), list again and name the one port that changed. --list prints a listing;\n"
            "--before/--after diff two saved listings instead of asking.\n\n"
            "examples:\n"
            "  g1stack hw find-port\n"
            "  g1stack hw find-port --list > before.txt   # unplug, then:\n"
            "  g1stack hw find-port --list > after.txt && g1stack hw find-port --before before.txt --after after.txt"
        ),
    )
    fp.add_argument("--list", action="store_true", help="print the ports present now, one a line, and exit")
    fp.add_argument("--before", metavar="FILE", help="a listing taken with the device in (or out)")
    fp.add_argument("--after", metavar="FILE", help="a listing taken after unplugging (or plugging in)")
    add_json_flag(fp)
    fp.set_defaults(handler=_find_port)

    sc = actions.add_parser(
        "scan",
        help="the motor ids (and models) that answer on a bus",
        formatter_class=HelpFormatter,
        description=(
            "dynamixel: a broadcast ping at each --baud (default: every Baud_Rate register rate), ids, models,\n"
            "firmware. gom8010: a BRAKE command to each id 0-14 (the motor stays passive), ids, mode, temperature.\n"
            "can: an exit-motor-mode frame to each id (never enables a motor), ids and reply layout. Run it on a\n"
            "bus no controller is driving. Exit status 2 when nothing answers.\n\n"
            "examples:\n"
            "  g1stack hw scan --bus dynamixel --port /dev/ttyUSB0 --baud 57600\n"
            "  g1stack hw scan --bus gom8010 --port /dev/ttyUSB1\n"
            "  g1stack hw scan --bus can --port can0 --ids 1-32"
        ),
    )
    sc.add_argument("--bus", required=True, choices=("dynamixel", "gom8010", "can"), help="the bus's protocol")
    sc.add_argument("--port", required=True, help="serial device (dynamixel, gom8010) or CAN channel (can)")
    sc.add_argument("--baud", type=int, action="append", help="dynamixel: rate to try, baud (repeatable)")
    sc.add_argument("--ids", help="ids to probe, e.g. 1-32,40 (gom8010 default 0-14, can default 1-32)")
    sc.add_argument("--interface", default="socketcan", help="can: python-can interface (default socketcan)")
    sc.add_argument("--bitrate", type=int, help="can: bitrate, bit/s (interfaces that set it)")
    sc.add_argument("--timeout", type=float, default=0.01, help="gom8010, can: reply timeout per id, s (0.01)")
    add_json_flag(sc)
    sc.set_defaults(handler=_scan)

    for name, what, item, example in _SET_COMMANDS:
        p = actions.add_parser(
            name,
            help=f"change a motor's {what} over its bus (Dynamixel{'; GO-M8010-6' if name == 'set-id' else ''})",
            formatter_class=HelpFormatter,
            description=(
                f"Dynamixel: ping the servo{', refuse a new id that already answers' if name == 'set-id' else ''}, "
                f"turn its torque off, write\nits {item} EEPROM item and ping it again to confirm. "
                + (
                    "GO-M8010-6 (ids 0-14; 15 is\nbroadcast and refused): scan, refuse a new id that answers, put the "
                    "bus's motors in their bootloader,\nchange the id, require the motor's echo, return every motor to "
                    "motor mode, scan again to confirm.\nOnly one motor per id on the bus."
                    if name == "set-id"
                    else "GO-M8010-6: its link is fixed at 4 Mbaud;\nthe command says so and sends nothing."
                )
                + f"\n\nexample:\n  {example}"
            ),
        )
        p.add_argument("--bus", required=True, choices=("dynamixel", "gom8010"), help="the bus's protocol")
        p.add_argument("--port", required=True, help="serial device of the bus adapter")
        p.add_argument("--baud", type=int, default=57600, help="the rate the servo talks at now (default 57600)")
        p.add_argument("--id", type=int, required=True, help="the servo's id now")
        if name == "set-id":
            p.add_argument("--new-id", type=int, required=True, help="its new id: dynamixel 0-252, gom8010 0-14")
        else:
            p.add_argument("--new-baud", type=int, required=True, help="its new rate, baud")
        p.set_defaults(handler=_set_id if name == "set-id" else _set_baud)

    cal = actions.add_parser(
        "calibrate",
        help="zero offsets and joint limits measured by moving each joint by hand, written into the profile",
        formatter_class=HelpFormatter,
        description=(
            "Configure the profile's backend (never activated: every motor stays passive), then for each joint:\n"
            "hold it at its zero pose, press Enter; move it to both ends of its range, press Enter. The new\n"
            "zero_offset goes into the joint's motor entry and the measured range into extra_joints (robot-model\n"
            "joints keep the model's limits and are checked against them). Shows the diff, then asks before\n"
            "writing; --dry-run only shows it. Nothing is written if any joint is refused.\n\n"
            "examples:\n"
            "  g1stack hw calibrate --profile my_hands.yaml --dry-run\n"
            "  g1stack hw calibrate --profile my_hands.yaml --joints left_hand_thumb_0_joint --yes"
        ),
    )
    cal.add_argument("--profile", required=True, metavar="YAML", help="the hardware profile to calibrate and update")
    cal.add_argument("--joints", nargs="+", metavar="JOINT", help="joints to calibrate (default: all of the profile's)")
    cal.add_argument("--zero-pose", action="append", default=[], metavar="JOINT=RAD",
                     help="the joint's angle in the pose you hold as 'zero' (default 0 rad; repeatable)")  # fmt: skip
    cal.add_argument("--tolerance", type=float, default=0.05,
                     help="how far past a robot-model limit a sweep may go, rad (default 0.05)")  # fmt: skip
    cal.add_argument("--dry-run", action="store_true", help="measure and show the diff; write nothing")
    cal.add_argument("--yes", action="store_true", help="write without asking")
    cal.set_defaults(handler=_calibrate)


_SET_COMMANDS = (
    ("set-id", "id", "ID (address 7)",
     "g1stack hw set-id --bus dynamixel --port /dev/ttyUSB0 --baud 57600 --id 1 --new-id 5"),
    ("set-baud", "baud rate", "Baud_Rate (address 8)",
     "g1stack hw set-baud --bus dynamixel --port /dev/ttyUSB0 --baud 57600 --id 5 --new-baud 4000000"),
)  # fmt: skip


def _find_port(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.setup import ports

    if args.list:
        listing = ports.list_ports()
        if args.json:
            print(json.dumps([{"kind": p.kind, "name": p.name, "aliases": list(p.aliases)} for p in listing], indent=2))
        else:
            print("\n".join(p.line() for p in listing))
        return 0
    if (args.before is None) != (args.after is None):
        raise HardwareError("find-port: --before and --after go together (two listings to compare)")
    if args.before is not None:
        port, how = ports.diff_ports(ports.read_listing(args.before), ports.read_listing(args.after)).the_port()
    else:
        port, how = ports.find_port_interactive()
    if args.json:
        print(json.dumps({"kind": port.kind, "name": port.name, "aliases": list(port.aliases), "change": how,
                          "use": port.best_name}, indent=2))  # fmt: skip
    else:
        print(ports.describe(port, how))
    return 0


def _scan(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.setup import scan

    ids = scan.parse_ids(args.ids) if args.ids else None
    try:
        if args.bus == "dynamixel":
            if ids is not None:
                raise HardwareError("scan: --ids is for gom8010 and can (a Dynamixel broadcast ping reaches every id)")
            found = scan.scan_dynamixel(args.port, args.baud or scan.DYNAMIXEL_RATES, progress=_progress)
        elif args.bus == "gom8010":
            found = scan.scan_gom8010(args.port, ids or range(15), timeout_s=args.timeout, progress=_progress)
        else:
            found = scan.scan_can(args.port, ids or range(1, 33), interface=args.interface, bitrate=args.bitrate,
                                  timeout_s=args.timeout, progress=_progress)  # fmt: skip
    finally:
        _end_progress()
    if args.json:
        rows = [{"id": f.id, "model": f.model, "baudrate": f.baudrate, "detail": f.detail} for f in found]
        print(json.dumps({"bus": args.bus, "port": args.port, "found": rows}, indent=2))
    else:
        print(f"{args.bus} on {args.port}: {len(found)} answered")
        for f in found:
            print("  " + f.line())
    return 0


def _set_id(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.setup import ids

    if args.bus == "gom8010":
        try:
            change = ids.gom8010_set_id(args.port, args.id, args.new_id, progress=_progress)
        finally:
            _end_progress()
        print(change.line())
        return 0
    print(ids.dynamixel_set_id(args.port, args.baud, args.id, args.new_id).line())
    return 0


def _set_baud(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.setup import ids

    if args.bus == "gom8010":
        raise ids.gom8010_unsupported("baud")
    print(ids.dynamixel_set_baud(args.port, args.baud, args.id, args.new_baud).line())
    return 0


def _zero_poses(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        joint, sep, value = item.partition("=")
        try:
            out[joint] = float(value)
        except ValueError:
            sep = ""
        if not sep or not joint:
            raise HardwareError(f"calibrate: --zero-pose {item!r}: expected JOINT=RAD, e.g. left_knee_joint=0.3")
    return out


def _calibrate(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.setup.calibrate import KeyboardHand, calibrate_profile
    from g1stack.presets import check_profile_kind

    check_profile_kind(args.profile, "hw", "hw calibrate --profile")  # a deploy profile: say which kind it is

    def confirm(diff: str) -> bool:
        print(diff, end="")
        return args.yes or input(f"Write these changes to {args.profile}? [y/N] ").strip().lower() in ("y", "yes")

    result = calibrate_profile(
        args.profile,
        KeyboardHand(),
        joints=tuple(args.joints) if args.joints else None,
        zero_pose=_zero_poses(args.zero_pose),
        tolerance=args.tolerance,
        dry_run=args.dry_run,
        confirm=confirm,
    )
    for joint in result.joints:
        print(joint.line())
    if args.dry_run or not result.written:
        if args.dry_run:
            print(result.diff, end="")
        print(f"{args.profile}: not written" + (" (--dry-run)" if args.dry_run else ""))
    else:
        note = "" if result.kept_layout else " (re-written by yaml.safe_dump: its comments are gone)"
        print(f"{args.profile}: written{note}")
    return 0
