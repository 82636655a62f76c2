"""Micro-benchmark of the hot codec paths against the 2 ms period of the 500 Hz command writer.

    python -m g1stack.hw_drivers.codecs.bench [--iterations 5000]

Prints one JSON object: per path the median and p99 in µs over ``iterations`` timed calls (after a warm-up), and
those as a fraction of the 2000 µs period. The LowCmd_/LowState_ paths use the G1 29-DoF joint → slot mapping,
as the deploy daemon will. Not a test: numbers depend on the machine; run it where the daemon runs.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable, Sequence
from typing import TypedDict

import numpy as np

from g1stack.contract import g1_robot_spec
from g1stack.contract.timing_stats import median_p99
from g1stack.hw_drivers.codecs import gom8010, mit_can
from g1stack.hw_drivers.codecs.crc import crc32_unitree
from g1stack.hw_drivers.codecs.unitree_hg import LowCmdCodec, LowState, LowStateCodec

PERIOD_US = 2000.0
"""Command period at 500 Hz, µs."""


def _time(fn: Callable[[], object], iterations: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    samples = []
    clock = time.perf_counter_ns
    for _ in range(iterations):
        t0 = clock()
        fn()
        samples.append(clock() - t0)
    stats = median_p99(samples, "us")
    median, p99 = stats["median_us"], stats["p99_us"]
    return {
        "median_us": round(median, 2),
        "p99_us": round(p99, 2),
        "median_fraction_of_period": round(median / PERIOD_US, 5),
        "p99_fraction_of_period": round(p99 / PERIOD_US, 5),
    }


class CodecBenchReport(TypedDict):
    """What ``run`` returns (and ``main`` prints as JSON)."""

    iterations: int
    period_us: float
    python: str
    numpy: str
    machine: str
    results: dict[str, dict[str, float]]
    """Per hot path: median_us, p99_us and both as fractions of the 2 ms period."""


def run(iterations: int = 5000) -> CodecBenchReport:
    """Time every hot path; returns the report ``main`` prints."""
    spec = g1_robot_spec()
    n = spec.num_joints
    rng = np.random.default_rng(0)
    q, dq, tau = (rng.uniform(-1, 1, n) for _ in range(3))
    kp, kd = spec.kp, spec.kd

    cmd_codec = LowCmdCodec.for_robot(spec)
    state = LowState.zeros(n)
    state.q[:] = q
    state.mode_machine = spec.mode_machine
    state_frame = bytes(LowStateCodec.for_robot(spec).encode(state))
    state_codec = LowStateCodec.for_robot(spec)
    cmd_frame = bytes(cmd_codec.encode(q, dq, tau, kp, kd, mode_machine=spec.mode_machine))
    ranges = mit_can.motor_ranges("ak80-6-v2")

    warmup = max(10, iterations // 10)
    paths: dict[str, Callable[[], object]] = {
        "lowcmd_encode_crc": lambda: cmd_codec.encode(q, dq, tau, kp, kd, mode_machine=spec.mode_machine),
        "lowstate_decode_check": lambda: state_codec.decode(state_frame),
        "crc32_lowcmd_only": lambda: crc32_unitree(cmd_frame, 1000),
        "gom8010_encode_command": lambda: gom8010.encode_command(
            1, gom8010.GoMode.FOC, q=1.0, dq=2.0, tau=0.5, kp=0.1, kd=0.02
        ),
        "mit_can_encode_command": lambda: mit_can.encode_command(ranges, 1.0, 2.0, 10.0, 1.0, 3.0),
    }
    return {
        "iterations": iterations,
        "period_us": PERIOD_US,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "results": {name: _time(fn, iterations, warmup) for name, fn in paths.items()},
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=5000, help="timed calls per path (default 5000)")
    args = parser.parse_args(argv)
    if args.iterations < 1:
        parser.error("--iterations must be at least 1")
    json.dump(run(args.iterations), sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
