"""``g1stack hw list|selftest|monitor`` (and the set-up tools of hw_drivers/setup/): the HAL from the command line."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import TYPE_CHECKING

from g1stack.cli_format import HelpFormatter, add_json_flag, resolve_profile_option

if TYPE_CHECKING:
    from g1stack.hw_drivers.types import BusHealth, RobotState


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    hw = subparsers.add_parser(
        "hw",
        help="hardware backends: list, self-test, monitor; set-up tools: find-port, scan, set-id/baud, calibrate",
        formatter_class=HelpFormatter,
        description=(
            "Backends drive the robot's buses: sim (MuJoCo), unitree_dds (the G1's rt/lowcmd + rt/lowstate),\n"
            "can (MIT motors), serial (GO-M8010-6 on RS-485), dynamixel (X-series servos) and composite.\n"
            "Each has a simulated device speaking the real protocol, used by `selftest` and the tests.\n\n"
            "examples:\n"
            "  g1stack hw list\n"
            "  g1stack hw selftest --backend can --json\n"
            "  g1stack hw monitor --profile configs/hw/can_g1.yaml\n"
            "  g1stack hw monitor --simulated serial --duration 5\n"
            "  g1stack hw find-port\n"
            "  g1stack hw scan --bus dynamixel --port /dev/ttyUSB0 --baud 57600\n"
            "  g1stack hw calibrate --profile my_hands.yaml --dry-run"
        ),
    )
    actions = hw.add_subparsers(dest="action", metavar="ACTION", required=True)

    ls = actions.add_parser("list", help="backends and whether their extras are installed",
                            formatter_class=HelpFormatter,
                            description="List every backend, what it drives, and the pip extra it needs.")  # fmt: skip
    add_json_flag(ls)
    ls.set_defaults(handler=_list)

    st = actions.add_parser(
        "selftest",
        help="open a backend against its simulated device and run a scripted exchange",
        formatter_class=HelpFormatter,
        description=(
            "Configure and activate the backend against its simulated device, hold, run --duration (1 s) of a\n"
            "±0.05 rad sine on every joint at 500 Hz (round-trip times), inject dropped replies, corrupted frames\n"
            "and a disconnect for 0.1 s each (detected? recovered?), close, and check every motor was disabled\n"
            "and no command beyond the limits reached the device. Exit status 0 only if all of that holds."
        ),
    )
    st.add_argument("--backend", required=True, help="backend name (see `g1stack hw list`)")
    st.add_argument(
        "--duration", type=float, default=1.0, metavar="S", help="the sine exchange's length, s (default 1)"
    )
    st.add_argument("--seconds", dest="duration", type=float, help=argparse.SUPPRESS)  # old --duration, one release
    add_json_flag(st, "print the full JSON report")
    st.set_defaults(handler=_selftest)

    mon = actions.add_parser(
        "monitor",
        help="live joint table from any backend (read-only: never enables a motor)",
        formatter_class=HelpFormatter,
        description=(
            "Configure a backend (without activating it: nothing is commanded) and print its joint table —\n"
            "position, velocity, torque, temperature, fault — refreshed at --rate until Ctrl-C or --duration."
        ),
    )
    source = mon.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--profile",
        metavar="NAME_OR_YAML",
        help="hardware profile: a name (configs/hw/NAME.yaml, shipped) or a path; a deploy profile (configs/deploy/) "
        "is refused naming the hardware profile it uses",
    )
    source.add_argument("--simulated", metavar="BACKEND", help="a backend against its simulated device")
    mon.add_argument("--rate", type=float, default=5.0, help="table refreshes per second (default 5)")
    mon.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    mon.set_defaults(handler=_monitor)

    from g1stack.hw_drivers.setup.cli import register_actions

    register_actions(actions)  # find-port, scan, set-id, set-baud, calibrate


def _list(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.registry import backend_entry, backend_names, missing_requirements, unavailable_reason

    rows = []
    for name in backend_names():
        entry, missing = backend_entry(name), missing_requirements(name)
        rows.append({"name": name, "available": not missing, "missing": missing, "extra": entry.extra,
                     "reason": unavailable_reason(name), "description": entry.description})  # fmt: skip
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        status = "ok" if row["available"] else f"not installed (extra: {row['extra']})"
        print(f"{row['name']:<12} {status:<30} {row['description']}")
    for row in rows:
        if row["reason"]:
            print(f"\n{row['reason']}")
    return 0


def _selftest(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers.selftest import run_selftest

    report = run_selftest(args.backend, seconds=args.duration)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        rt = report.get("round_trip", {})
        print(f"{args.backend}: {report['joints']} joints, round trip median {rt.get('median_us')} µs, "
              f"p99 {rt.get('p99_us')} µs, healthy {100 * report.get('healthy_fraction', 0):.1f} %")  # fmt: skip
        for fault, result in report.get("faults", {}).items():
            print(f"  fault {fault:<17} detected={result['detected']} recovered={result['recovered']}")
        print(f"  disabled on close: {report['disabled_on_close']}, "
              f"commands beyond limits: {report['commands_beyond_limits']}")  # fmt: skip
        print("PASS" if report["ok"] else "FAIL")
    return 0 if report["ok"] else 1


def _format_table(state: RobotState, health: BusHealth) -> str:
    from g1stack.hw_drivers.types import JointFault

    lines = [f"seq {state.seq}  healthy {state.healthy}  reads {health.reads}  timeouts {health.timeouts}  "
             f"crc {health.crc_errors}  malformed {health.malformed_frames}  last fault: {health.last_fault or '-'}",
             f"{'joint':<28}{'q [rad]':>10}{'dq [rad/s]':>12}{'tau [N·m]':>11}{'temp [°C]':>11}  fault"]  # fmt: skip
    for i, name in enumerate(state.joint_names):
        fault = JointFault(int(state.joint_fault[i])).name
        lines.append(f"{name:<28}{state.q[i]:>10.4f}{state.dq[i]:>12.4f}{state.tau_est[i]:>11.3f}"
                     f"{state.temperature[i]:>11.1f}  {fault}")  # fmt: skip
    return "\n".join(lines)


def _monitor(args: argparse.Namespace) -> int:
    from g1stack.hw_drivers import registry
    from g1stack.hw_drivers.types import HardwareError

    if args.rate <= 0:
        raise HardwareError("hw monitor: --rate must be > 0")
    pair = registry.simulated_pair(args.simulated) if args.simulated else None
    if pair is None:
        backend = registry.open_backend(resolve_profile_option("hw", args.profile, "hw monitor --profile"))
    else:
        backend = pair.backend
    period = 1.0 / args.rate
    interactive = sys.stdout.isatty()
    try:
        backend.configure()
        start = time.monotonic()
        while args.duration is None or time.monotonic() - start < args.duration:
            if pair is not None:
                pair.advance(period)
            else:
                time.sleep(period)
            table = _format_table(backend.read(), backend.health)
            print(("\x1b[H\x1b[2J" if interactive else "") + table, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        backend.close()
        if pair is not None:
            pair.close()
    return 0
