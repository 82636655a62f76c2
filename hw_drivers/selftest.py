"""``g1stack hw selftest``: a backend against its simulated device, a scripted exchange, figures as JSON.

The script: configure and activate; hold the first pose read; then 1 s of a ±0.05 rad sine on every joint at
500 Hz (round-trip time of each write → read); then each fault for 0.1 s (dropped replies, corrupted frames, a
disconnected device) and whether the backend reported it and recovered within 0.5 s; then close and check
every motor was disabled.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.bench import median_p99
from g1stack.hw_drivers.types import JointCommand, RobotState

CYCLE_S = 0.002
"""Exchange period, s (500 Hz)."""


def moderate_gains(joint_names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(kp, kd) for exercising a bus: twice the G1 hardware gains; 5 and 0.2 for other joints (servos ignore them)."""
    robot = g1_robot_spec()
    known = [robot.joint(n) if n in robot.joint_names else None for n in joint_names]
    kp = np.array([2.0 * j.kp if j else 5.0 for j in known])
    kd = np.array([2.0 * j.kd if j else 0.2 for j in known])
    return kp, kd


def run_selftest(backend: str, *, seconds: float = 1.0, seed: int = 0) -> dict[str, Any]:
    """Run the script above; the report's ``ok`` is True when every step passed."""
    pair = registry.simulated_pair(backend, seed=seed)
    b = pair.backend
    report: dict[str, Any] = {"backend": backend, "joints": len(b.joint_names), "cycle_s": CYCLE_S}
    try:
        b.configure()
        b.activate()

        def exchange(cmd: JointCommand) -> tuple[RobotState, float]:
            t0 = time.perf_counter()
            b.write(cmd)
            pair.advance(CYCLE_S)
            state = b.read()
            return state, (time.perf_counter() - t0) * 1e6

        cmd = JointCommand.damping(b.joint_names, 0.5)
        deadline = time.monotonic() + 2.0
        state, _ = exchange(cmd)
        while not state.healthy and time.monotonic() < deadline:
            state, _ = exchange(cmd)
        report["first_healthy"] = bool(state.healthy)
        q0 = state.q.copy()
        cmd.kp[:], cmd.kd[:] = moderate_gains(b.joint_names)
        lo, hi = b.limits.lower + 0.06, b.limits.upper - 0.06
        round_trips, errors, healthy = [], [], 0
        steps = round(seconds / CYCLE_S)
        for k in range(steps):
            cmd.q[:] = np.clip(q0 + 0.05 * np.sin(2 * np.pi * 1.0 * k * CYCLE_S), lo, hi)
            state, us = exchange(cmd)
            round_trips.append(us)
            healthy += state.healthy
            errors.append(float(np.max(np.abs(state.q - cmd.q))))
        report["round_trip"] = median_p99(round_trips, CYCLE_S * 1e6)
        report["healthy_fraction"] = round(healthy / steps, 4)
        report["tracking_error_rad"] = {"median": round(statistics.median(errors), 4), "max": round(max(errors), 4)}

        cmd.q[:] = state.q
        faults: dict[str, dict[str, bool]] = {}
        for name, on, off in (("drop_rate", 1.0, 0.0), ("corrupt_crc_rate", 1.0, 0.0), ("disconnected", True, False)):
            setattr(pair.device.faults, name, on)
            detected = False
            for _ in range(round(0.1 / CYCLE_S)):
                detected |= not exchange(cmd)[0].healthy
            setattr(pair.device.faults, name, off)
            recovered = False
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline and not recovered:
                recovered = exchange(cmd)[0].healthy
            faults[name] = {"detected": detected, "recovered": recovered}
        report["faults"] = faults
    finally:
        report["health"] = b.health.as_dict()
        b.close()
        report["disabled_on_close"] = not bool(pair.device.received.enabled.any())
        report["commands_beyond_limits"] = len(
            pair.device.received.within(
                {"q": b.limits.lower - 1e-3, "tau": -b.limits.effort - 1e-2},
                {"q": b.limits.upper + 1e-3, "tau": b.limits.effort + 1e-2},
            )
        )
        pair.close()
    report["ok"] = bool(
        report.get("first_healthy")
        and report.get("healthy_fraction", 0) > 0.99
        and all(f["detected"] and f["recovered"] for f in report.get("faults", {}).values())
        and report["disabled_on_close"]
        and report["commands_beyond_limits"] == 0
    )
    return report
