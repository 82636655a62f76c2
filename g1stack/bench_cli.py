"""``g1stack bench …``: benchmarks as programs with JSON output (ratios measured side by side in one run)."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    from g1stack.cli import HelpFormatter

    bench = subparsers.add_parser(
        "bench",
        help="benchmarks with JSON output (medians, p99s, ratios to the period they must fit in)",
        formatter_class=HelpFormatter,
        description=(
            "Benchmarks report medians and p99s as ratios measured in one run, never a single absolute time:\n"
            "these machines are shared and noisy.\n\n"
            "examples:\n"
            "  g1stack bench hw --json > bench_hw.json"
        ),
    )
    areas = bench.add_subparsers(dest="bench_area", metavar="AREA", required=True)
    hw = areas.add_parser(
        "hw",
        help="codec and bus-exchange timings vs the 2 ms period at 500 Hz",
        formatter_class=HelpFormatter,
        description=(
            "LowCmd_ encode + CRC and LowState_ decode + check; one 29-motor CAN exchange, one RS-485 bus cycle\n"
            "(29 motors, 2 ports) and a Dynamixel sync write + read of 14 servos against their simulated\n"
            "devices. Each as median/p99 µs and as a fraction of the 2 ms period."
        ),
    )
    hw.add_argument("--iterations", type=int, default=5000, help="timed calls per codec path (default 5000)")
    hw.add_argument("--cycles", type=int, default=500, help="timed bus exchanges per backend (default 500)")
    hw.add_argument("--json", action="store_true", help="print JSON (the default output is a short table)")
    hw.set_defaults(handler=_hw)


def _hw(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.hw_drivers.bench import run

    if args.iterations < 1 or args.cycles < 1:
        raise G1StackError("bench hw: --iterations and --cycles must be at least 1")
    report = run(args.iterations, args.cycles)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{'path':<40}{'median µs':>11}{'p99 µs':>10}{'median/2ms':>12}{'p99/2ms':>10}")
    for name, r in report["results"].items():
        print(f"{name:<40}{r['median_us']:>11}{r['p99_us']:>10}{r['median_fraction_of_period']:>12}"
              f"{r['p99_fraction_of_period']:>10}")  # fmt: skip
    return 0
