"""``g1stack bench hw``: codec and bus-exchange timings as fractions of the 2 ms period at 500 Hz.

Codec paths (LowCmd_ encode + CRC, LowState_ decode + check) come from ``codecs.bench``. Bus exchanges run the
real backend against its simulated device in this process: one write() + read() of all motors (CAN: 29 MIT
motors on one virtual bus; RS-485: 29 GO-M8010-6 motors on 2 ports; Dynamixel: sync write + sync read of 14
servos). The simulated devices answer from threads of this same process, so the figures include their
scheduling on these 2 cores: an upper bound of the host-side cost, not a measurement of wire time.
"""

from __future__ import annotations

import platform
import time
from typing import Any

import numpy as np

from g1stack.contract.timing_stats import median_p99 as timing_median_p99
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.codecs import bench as codec_bench
from g1stack.hw_drivers.types import JointCommand

PERIOD_US = 2000.0
EXCHANGES = {"can": "can_29_motor_exchange", "serial": "rs485_bus_cycle_29_motors_2_ports",
             "dynamixel": "dynamixel_sync_write_read_14_servos"}  # fmt: skip


def median_p99(samples: list[float], period_us: float = PERIOD_US) -> dict[str, float]:
    """Median and p99 of timings in µs, also as fractions of ``period_us`` (the 2 ms period at 500 Hz)."""
    stats = timing_median_p99(np.asarray(samples, dtype=np.float64) * 1e3, "us")
    median, p99 = stats["median_us"], stats["p99_us"]
    return {"median_us": round(median, 1), "p99_us": round(p99, 1),
            "median_fraction_of_period": round(median / period_us, 4),
            "p99_fraction_of_period": round(p99 / period_us, 4), "samples": len(samples)}  # fmt: skip


def exchange_timing(backend: str, cycles: int) -> dict[str, Any]:
    """Median/p99 of one write() + read() of every motor of ``backend`` against its simulated device."""
    pair = registry.simulated_pair(backend)
    b = pair.backend
    try:
        b.configure()
        b.activate()
        cmd = JointCommand.damping(b.joint_names, 0.5)
        for _ in range(50):  # warm up and settle
            b.write(cmd)
            pair.advance(0.002)
            state = b.read()
        cmd.q[:] = state.q
        samples, unhealthy = [], 0
        for _ in range(cycles):
            pair.advance(0.002)  # physics outside the timed window
            t0 = time.perf_counter_ns()
            b.write(cmd)
            state = b.read()
            samples.append((time.perf_counter_ns() - t0) / 1000.0)
            unhealthy += not state.healthy
        out = median_p99(samples)
        out["joints"] = len(b.joint_names)
        out["unhealthy_reads"] = unhealthy
        return out
    finally:
        pair.close()


def run(iterations: int = 5000, cycles: int = 500) -> dict[str, Any]:
    codecs = codec_bench.run(iterations)["results"]
    results = {
        "lowcmd_encode_crc": codecs["lowcmd_encode_crc"],
        "lowstate_decode_check": codecs["lowstate_decode_check"],
    }
    for backend, label in EXCHANGES.items():
        results[label] = exchange_timing(backend, cycles)
    return {"period_us": PERIOD_US, "iterations": iterations, "cycles": cycles, "python": platform.python_version(),
            "numpy": np.__version__, "machine": platform.machine(), "results": results}  # fmt: skip
