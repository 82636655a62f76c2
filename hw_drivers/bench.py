"""``g1stack bench hw``: codec and bus-exchange timings as fractions of the 2 ms period at 500 Hz.

Codec paths (LowCmd_ encode + CRC, LowState_ decode + check) come from ``codecs.bench``. Bus exchanges run the
real backend against its simulated device in this process: one write() + read() of all motors (CAN: 29 MIT
motors on one virtual bus; RS-485: 29 GO-M8010-6 motors on 2 ports; Dynamixel: sync write + sync read of 14
servos). The simulated devices answer from threads of this same process, so the figures include their
scheduling on these 2 cores: an upper bound of the host-side cost, not a measurement of wire time.

Buses in parallel (``buses_in_parallel``): the same robot split over several buses, run one bus after the other and
with one worker per bus, measured side by side in one run (the setups are open together and take turns in blocks of
``BLOCK`` cycles, so machine load falls on both alike): CAN, 29 MIT motors on four buses (a composite of four
``can`` parts, ``parallel: false`` / ``true``; one bus of 29 for reference); RS-485, 29 GO-M8010-6 on two ports
(``parallel_ports: false`` / ``true``). Each gives the medians' and p99s' ratio parallel / sequential, and each runs
twice: with the simulated devices answering at once (the host's and the simulation's CPU only), and with the wire
time modelled in the devices (``*_wire_modelled``: 1 Mbit/s CAN, every exchange taking its turn on its bus; 4 Mbaud
RS-485, every exchange 82.5 µs), where the waits on the buses can overlap. ``wire_limit_us`` is the busiest bus's
wire time for one cycle (the sum of the ports' for sequential RS-485).

The host side apart (``host_side``): the reference profiles (CAN on four buses, and on one for reference; RS-485 on
two ports; Dynamixel, 14 servos at 4 Mbaud) with their simulated devices in this process and in a process of their
own (``simulated/device_process.py``: CAN through python-can's socketcand interface on 127.0.0.1, serial through the
device process's ptys), side by side. Each row gives the wire limit computed from the backend's profile
(``wire_time.py``), median/p99 and their ratios to it, this process's CPU time per cycle (in the device-process rows:
the host side alone), the device process's CPU per cycle, and issue 19's goals. docs/hw/buses.md has the figures.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from g1stack.contract.timing_stats import median_p99 as timing_median_p99
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.codecs import bench as codec_bench
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import JointCommand

PERIOD_US = 2000.0
EXCHANGES = {"can": "can_29_motor_exchange", "serial": "rs485_bus_cycle_29_motors_2_ports",
             "dynamixel": "dynamixel_sync_write_read_14_servos"}  # fmt: skip
BLOCK = 50
"""Cycles each setup runs before the next one takes its turn (side-by-side comparisons)."""


def median_p99(samples: list[float], period_us: float = PERIOD_US) -> dict[str, float]:
    """Median and p99 of timings in µs, also as fractions of ``period_us`` (the 2 ms period at 500 Hz)."""
    stats = timing_median_p99(np.asarray(samples, dtype=np.float64) * 1e3, "us")
    median, p99 = stats["median_us"], stats["p99_us"]
    return {"median_us": round(median, 1), "p99_us": round(p99, 1),
            "median_fraction_of_period": round(median / period_us, 4),
            "p99_fraction_of_period": round(p99 / period_us, 4), "samples": len(samples)}  # fmt: skip


def _prepare(pair: SimPair) -> JointCommand:
    """Configure and activate ``pair``'s backend, settle it; the damping command holding the pose it settled at."""
    b = pair.backend
    b.configure()
    b.activate()
    cmd = JointCommand.damping(b.joint_names, 0.5)
    for _ in range(50):  # warm up and settle
        b.write(cmd)
        pair.advance(0.002)
        state = b.read()
    cmd.q[:] = state.q
    return cmd


def _timed(pair: SimPair, cmd: JointCommand, cycles: int, samples: list[float], cpu: list[float] | None = None) -> int:
    """``cycles`` timed write() + read(), physics outside the timed window; appends µs (and to ``cpu`` the CPU time
    this process spent in the window, every thread, µs); returns unhealthy reads."""
    b, unhealthy = pair.backend, 0
    for _ in range(cycles):
        pair.advance(0.002)
        c0 = time.process_time_ns()
        t0 = time.perf_counter_ns()
        b.write(cmd)
        state = b.read()
        samples.append((time.perf_counter_ns() - t0) / 1000.0)
        if cpu is not None:
            cpu.append((time.process_time_ns() - c0) / 1000.0)
        unhealthy += not state.healthy
    return unhealthy


def exchange_timing(backend: str, cycles: int) -> dict[str, Any]:
    """Median/p99 of one write() + read() of every motor of ``backend`` against its simulated device."""
    pair = registry.simulated_pair(backend)
    try:
        cmd = _prepare(pair)
        samples: list[float] = []
        unhealthy = _timed(pair, cmd, cycles, samples)
        out = median_p99(samples)
        out["joints"] = len(pair.backend.joint_names)
        out["unhealthy_reads"] = unhealthy
        return out
    finally:
        pair.close()


@runtime_checkable
class _CpuCounted(Protocol):
    """A device in its own process that counts its CPU time (simulated.device_process)."""

    def cpu_ns(self) -> tuple[int, int]:
        """(all its threads, the part spent stepping the plant), ns."""
        ...


def side_by_side(
    setups: dict[str, Callable[[], SimPair]], cycles: int, block: int = BLOCK, cpu: bool = False
) -> dict[str, dict[str, Any]]:
    """Median/p99 of each setup's write() + read(), the setups open together and taking turns ``block`` cycles at a
    time (``cycles`` each), so load from elsewhere falls on all of them alike. ``cpu``: also this process's CPU
    time per cycle (``process_cpu``: median/p99 µs, every thread of this process, none of a device process)."""
    pairs: dict[str, SimPair] = {}
    try:
        for name, make in setups.items():
            pairs[name] = make()
        cmds = {name: _prepare(pair) for name, pair in pairs.items()}
        apart = {name: pair.device.cpu_ns() for name, pair in pairs.items() if isinstance(pair.device, _CpuCounted)}
        samples: dict[str, list[float]] = {name: [] for name in pairs}
        cpu_samples: dict[str, list[float]] = {name: [] for name in pairs}
        unhealthy = dict.fromkeys(pairs, 0)
        done = 0
        while done < cycles:
            n = min(block, cycles - done)
            for name, pair in pairs.items():
                unhealthy[name] += _timed(pair, cmds[name], n, samples[name], cpu_samples[name] if cpu else None)
            done += n
        out: dict[str, dict[str, Any]] = {}
        for name, pair in pairs.items():
            row: dict[str, Any] = median_p99(samples[name])  # then counts, lists and a nested summary
            if cpu:
                c = median_p99(cpu_samples[name])
                row["process_cpu"] = {"median_us": c["median_us"], "p99_us": c["p99_us"]}
            device = pair.device
            if name in apart and isinstance(device, _CpuCounted):
                # the device process's CPU time per cycle, its physics steps excluded (a mean)
                (total0, plant0), (total1, plant1) = apart[name], device.cpu_ns()
                row["device_process_cpu_us_per_cycle"] = round((total1 - total0 - (plant1 - plant0)) / 1e3 / cycles, 1)
            row["joints"] = len(pair.backend.joint_names)
            row["buses"] = [len(joints) for _, joints in pair.backend.buses()]
            row["unhealthy_reads"] = unhealthy[name]
            out[name] = row
        return out
    finally:
        for pair in pairs.values():
            pair.close()


def _ratios(rows: dict[str, Any]) -> dict[str, float]:
    par, seq = rows["parallel"], rows["sequential"]
    return {
        "median_ratio_parallel_to_sequential": round(par["median_us"] / seq["median_us"], 3),
        "p99_ratio_parallel_to_sequential": round(par["p99_us"] / seq["p99_us"], 3),
    }


CAN_BITRATE = 1_000_000
"""bit/s of the modelled CAN buses (classic CAN, as configs/hw/can_g1_4bus.yaml)."""
RS485_BAUD = 4_000_000
"""Baud of the modelled RS-485 ports (the GO-M8010-6's)."""


def _wire_limit_us(setup: str, motors_per_bus: list[int]) -> float:
    """The busiest bus's wire time for one exchange of each of its motors, µs (CAN: stuff bits not counted)."""
    if setup == "can":
        from g1stack.hw_drivers.wire_time import frame_bits

        per_motor = (frame_bits(8) + frame_bits(8)) / CAN_BITRATE  # 8-byte command, 8-byte AK / Damiao reply
    else:
        from g1stack.hw_drivers.codecs import gom8010

        per_motor = (gom8010.COMMAND_SIZE + gom8010.REPLY_SIZE) * 10 / RS485_BAUD
    return round(max(motors_per_bus) * per_motor * 1e6, 1)


def buses_in_parallel(cycles: int) -> dict[str, Any]:
    """The multi-bus setups, sequential vs parallel, side by side (module docstring); each twice: with the simulated
    devices answering at once, and with the wire time modelled (``wire_bitrate`` / ``wire_baud``)."""
    from g1stack.hw_drivers.backends import composite
    from g1stack.hw_drivers.backends.composite import g1_can_buses

    out: dict[str, Any] = {}
    for wire in (False, True):
        can_opts = {"can": {"wire_bitrate": CAN_BITRATE}} if wire else None
        serial_opts: dict[str, Any] = {"wire_baud": RS485_BAUD} if wire else {}

        def can(buses: int, parallel: bool, opts: Any = can_opts) -> Callable[[], SimPair]:
            return lambda: composite.simulated_pair(parts=g1_can_buses(buses), parallel=parallel, part_options=opts)

        def rs485(parallel: bool, opts: dict[str, Any] = serial_opts) -> Callable[[], SimPair]:
            return lambda: registry.simulated_pair("serial", parallel_ports=parallel, **opts)

        suffix = "_wire_modelled" if wire else ""
        rows = side_by_side({"one_bus": can(1, False), "sequential": can(4, False), "parallel": can(4, True)}, cycles)
        for row in rows.values():
            row["wire_limit_us"] = _wire_limit_us("can", row["buses"])
        out[f"can_29_motors_4_buses{suffix}"] = {**rows, **_ratios(rows)}
        rows = side_by_side({"sequential": rs485(False), "parallel": rs485(True)}, cycles)
        for row in rows.values():  # sequential: the ports' wire times add up
            row["wire_limit_us"] = _wire_limit_us("rs485", row["buses"] if row is rows["parallel"] else [29])
        out[f"rs485_29_motors_2_ports{suffix}"] = {**rows, **_ratios(rows)}
    return out


GOAL_MEDIAN_FRACTION, GOAL_P99_FRACTION, GOAL_WIRE_RATIO = 0.8, 1.0, 1.5
"""Issue 19's goals: median within 0.8 of the 2 ms period, p99 within 1 period, cycle / wire limit <= 1.5 (the
last for RS-485 and Dynamixel only: on CAN the limit is the busiest bus's, which the host's frames share)."""


def _host_side_setups() -> dict[str, tuple[str, dict[str, Any], dict[str, Any], bool]]:
    """The reference profiles of the goals (and CAN's 29 motors on one bus): setup -> (kind, simulated_pair options,
    the device's wire model options, whether the wire-ratio goal applies)."""
    from g1stack.hw_drivers.backends.composite import g1_can_buses

    return {
        "can_29_motors_4_buses": ("composite", {"parts": g1_can_buses(4), "parallel": True},
                                  {"part_options": {"can": {"wire_bitrate": CAN_BITRATE}}}, False),
        "can_29_motors_1_bus": ("can", {}, {}, False),  # for reference: the same motors without the workers
        "rs485_29_motors_2_ports": ("serial", {}, {"wire_baud": RS485_BAUD}, True),
        "dynamixel_14_servos": ("dynamixel", {"baudrate": DXL_BAUD}, {}, True),
    }  # fmt: skip


DXL_BAUD = 4_000_000
"""Baud of the Dynamixel reference profile (the goal's 1 port at 4 Mbaud)."""


def host_side(cycles: int, wire_modelled: bool = True) -> dict[str, Any]:
    """Each reference profile with its simulated device in this process (``in_process``) and in its own process
    (``device_process``: hw_drivers/simulated/device_process.py; ``device_process_wire_modelled``: the device also
    holding each reply for its wire time, where it models one), side by side. Every row: ``wire_limit_us`` (from the
    backend's profile: hw_drivers/wire_time.py), median/p99, ``median_to_wire`` / ``p99_to_wire``, this process's
    CPU time per cycle (``process_cpu``; in process it includes the device's threads) and the goals; device-process
    rows also ``device_process_cpu_us_per_cycle``. Per setup, in-process minus device-process: of the medians (what
    the device sharing this process costs the cycle, less what the process hop's wake-ups cost) and of this
    process's CPU per cycle (the device's own CPU)."""
    from g1stack.hw_drivers.backends import composite
    from g1stack.hw_drivers.simulated.device_process import device_process_pair
    from g1stack.hw_drivers.wire_time import bus_wire_times_us, cycle_wire_time_us

    def in_process(kind: str, opts: dict[str, Any]) -> Callable[[], SimPair]:
        if kind == "composite":
            return lambda: composite.simulated_pair(**opts)
        return lambda: registry.simulated_pair(kind, **opts)

    def apart(kind: str, opts: dict[str, Any]) -> Callable[[], SimPair]:
        return lambda: device_process_pair(kind, **opts)

    out: dict[str, Any] = {}
    for setup, (kind, opts, wire_opts, wire_goal) in _host_side_setups().items():
        setups = {"in_process": in_process(kind, opts), "device_process": apart(kind, opts)}
        if wire_modelled and wire_opts:
            setups["device_process_wire_modelled"] = apart(kind, {**opts, **wire_opts})
        limits: dict[str, Any] = {}

        def with_limit(
            name: str, make: Callable[[], SimPair], limits: dict[str, Any] = limits
        ) -> Callable[[], SimPair]:
            def build() -> SimPair:
                pair = make()
                limits[name] = (cycle_wire_time_us(pair.backend), bus_wire_times_us(pair.backend))
                return pair

            return build

        rows = side_by_side({n: with_limit(n, m) for n, m in setups.items()}, cycles, cpu=True)
        for name, row in rows.items():
            wire, buses = limits[name]
            row["wire_limit_us"] = round(wire, 1)
            row["bus_wire_us"] = {label: round(t, 1) for label, _, t in buses}
            row["median_to_wire"] = round(row["median_us"] / wire, 3)
            row["p99_to_wire"] = round(row["p99_us"] / wire, 3)
            goals = {"median_within_0.8_period": row["median_fraction_of_period"] <= GOAL_MEDIAN_FRACTION,
                     "p99_within_1_period": row["p99_fraction_of_period"] <= GOAL_P99_FRACTION}  # fmt: skip
            if wire_goal:
                goals["median_to_wire_within_1.5"] = row["median_to_wire"] <= GOAL_WIRE_RATIO
            row["goals_met"] = goals
        local, remote = rows["in_process"], rows["device_process"]
        out[setup] = {**rows,
                      "in_process_minus_device_process_median_us": round(local["median_us"] - remote["median_us"], 1),
                      "in_process_minus_device_process_cpu_median_us":
                          round(local["process_cpu"]["median_us"] - remote["process_cpu"]["median_us"], 1)}  # fmt: skip
    return out


def run(iterations: int = 5000, cycles: int = 500, device_process: bool = True) -> dict[str, Any]:
    codecs = codec_bench.run(iterations)["results"]
    results = {
        "lowcmd_encode_crc": codecs["lowcmd_encode_crc"],
        "lowstate_decode_check": codecs["lowstate_decode_check"],
    }
    for backend, label in EXCHANGES.items():
        results[label] = exchange_timing(backend, cycles)
    parallel = buses_in_parallel(cycles)
    for setup, rows in parallel.items():
        for mode in ("one_bus", "sequential", "parallel"):
            if mode in rows:
                results[f"{setup}_{mode}"] = rows[mode]
    report = {"period_us": PERIOD_US, "iterations": iterations, "cycles": cycles, "python": platform.python_version(),
              "numpy": np.__version__, "machine": platform.machine(), "cpus": os.cpu_count(),
              "load_average_1min": round(os.getloadavg()[0], 2), "results": results,
              "buses_in_parallel": parallel}  # fmt: skip
    if device_process:
        report["host_side"] = host_side(cycles)
        report["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    return report
