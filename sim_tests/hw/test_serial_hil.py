"""The serial backend on simulated GO-M8010-6 motors driven by the MuJoCo G1 (pelvis held): hardware in the loop.

What the conformance suite does not cover for this bus: the gear ratio and mounting carried through to the physics,
an echoing half-duplex adapter on the whole robot, the bus-cycle timing of a full 15-motor port (reported against the
2 ms period) and two ports in parallel; plus one test against real motors behind the ``hardware`` marker.
"""

from __future__ import annotations

import os
import time
from contextlib import ExitStack

import numpy as np
import pytest

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.selftest import moderate_gains
from g1stack.hw_drivers.simulated.gom8010_bus import default_port_split, simulated_pair
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import JointCommand, RobotState

CYCLE_S = 0.002
"""The G1's 500 Hz command period, s."""
ROBOT = g1_robot_spec()


def _activate_holding(pair: SimPair) -> JointCommand:
    """Configure and activate the backend; a command holding the current pose with moderate gains."""
    b = pair.backend
    b.configure()
    b.activate()
    cmd = JointCommand.zeros(b.joint_names)
    cmd.q[:] = b.read().q
    cmd.kp[:], cmd.kd[:] = moderate_gains(b.joint_names)
    return cmd


def _settle_and_step(pair: SimPair, step: float = 0.1) -> tuple[RobotState, np.ndarray, JointCommand]:
    """Hold the pose 0.2 s with moderate gains, then step every joint by ``step`` (away from its upper limit) for
    0.4 s. Returns (last state, pose before the step, the step command)."""
    b = pair.backend
    cmd = _activate_holding(pair)
    for _ in range(round(0.2 / CYCLE_S)):
        state = pair.exchange(cmd)
    q0 = state.q.copy()
    sign = np.where(q0 + step < b.limits.upper - 0.05, 1.0, -1.0)
    cmd.q[:] = q0 + step * sign
    for _ in range(round(0.4 / CYCLE_S)):
        state = pair.exchange(cmd)
    return state, q0, cmd


@pytest.fixture
def pair_factory():
    with ExitStack() as pairs:
        yield lambda **kwargs: pairs.enter_context(simulated_pair(**kwargs))


def test_gains_reach_the_physics_through_the_gear_ratio(pair_factory) -> None:
    # kp, kd travel as kp/6.33², kd/6.33² (rotor side, 1/1280 steps) and the motor multiplies back: the plant's
    # motor law must see the joint-side gains to within one rotor quantum × 6.33² (0.031 N·m/rad).
    pair = pair_factory(joint_names=("left_knee_joint", "right_knee_joint", "left_elbow_joint", "right_elbow_joint"))
    state, q0, cmd = _settle_and_step(pair)
    plant = pair.plant
    quantum = go.K_SCALE / 32768 * go.GEAR_RATIO**2
    np.testing.assert_allclose(plant.cmd_kp, cmd.kp, atol=quantum)
    np.testing.assert_allclose(plant.cmd_kd, cmd.kd, atol=quantum)
    # Right-side motors are mounted reversed with offsets (mounting "varied"): the targets still land joint side.
    np.testing.assert_allclose(plant.cmd_q, cmd.q, atol=go.SDK_TWO_PI / 32768 / go.GEAR_RATIO * 1.01)
    assert state.healthy
    assert np.all((state.q - q0) * np.sign(cmd.q - q0) > 0.05)


@pytest.mark.slow
def test_whole_robot_through_an_echoing_adapter(pair_factory) -> None:
    pair = pair_factory(echo_tx=True)
    state, q0, cmd = _settle_and_step(pair)
    b = pair.backend
    assert state.healthy, b.health
    assert np.all((state.q - q0) * np.sign(cmd.q - q0) > 0.05)
    for stats in b.port_stats():
        assert stats.echoes_skipped > 300 and stats.malformed_frames == 0 and stats.timeouts == 0
    idx = pair.plant.joint_index(b.joint_names)
    np.testing.assert_allclose(state.q, pair.plant.read_joints(idx)[0], atol=pair.notes["q_tolerance"])


def test_bus_cycle_of_a_full_port(pair_factory, record_property) -> None:
    """One port with 15 motors (legs + waist): every motor exchanged once per cycle, timed by the worker.

    Over a pty the simulated motors are Python code on a shared CPU, so the figures say little about hardware (on a
    real port the wire alone takes 15 × 33 bytes × 10 bits / 4 Mbaud = 1.24 ms, 0.62 of the period, plus the
    adapter's latency); they are reported, and only structural facts are asserted.
    """
    legs = tuple(default_port_split(ROBOT.joint_names)[0])
    pair = pair_factory(joint_names=legs)
    b = pair.backend
    cmd = _activate_holding(pair)
    cycles = 300
    before = b.port_stats()[0].cycles
    for _ in range(cycles):
        pair.exchange(cmd)
    stats = b.port_stats()[0]
    durations = b.cycle_durations(0)[-cycles:]
    median, p99 = float(np.median(durations)), float(np.percentile(durations, 99))
    for key, value in (("median_s", median), ("p99_s", p99), ("median_of_period", median / CYCLE_S),
                       ("p99_of_period", p99 / CYCLE_S), ("cpu_median_s", stats.cycle_cpu_median_s)):  # fmt: skip
        record_property(f"gom8010_15_motor_cycle_{key}", round(value, 6))
    print(
        f"\n15-motor port cycle over a pty: median {median * 1e3:.2f} ms ({median / CYCLE_S:.2f} of 2 ms), "
        f"p99 {p99 * 1e3:.2f} ms ({p99 / CYCLE_S:.2f}); worker CPU {stats.cycle_cpu_median_s * 1e3:.2f} ms/cycle"
    )
    assert stats.motors == 15
    assert stats.cycles - before >= cycles  # one cycle per write/read at least
    assert stats.crc_errors == stats.malformed_frames == 0
    assert 0.0 < median <= p99 < 1.0


def test_two_ports_overlap_on_the_whole_robot(pair_factory, record_property) -> None:
    pair = pair_factory()
    b = pair.backend
    cmd = _activate_holding(pair)
    overlapping, cycles = 0, 100
    t0 = time.perf_counter()
    for _ in range(cycles):
        pair.exchange(cmd)
        (s0, e0), (s1, e1) = b.last_cycle_window(0), b.last_cycle_window(1)
        overlapping += s0 < e1 and s1 < e0
    per_exchange = (time.perf_counter() - t0) / cycles
    stats = b.port_stats()
    record_property("gom8010_two_port_exchange_s", round(per_exchange, 6))
    print(
        f"\n29 joints on 2 ports: write+advance+read {per_exchange * 1e3:.2f} ms; port cycles "
        f"{stats[0].cycle_median_s * 1e3:.2f} / {stats[1].cycle_median_s * 1e3:.2f} ms (median), "
        f"overlapping in {overlapping}/{cycles} cycles"
    )
    # Both ports start on the same request; with one device thread serving both over the GIL they still interleave.
    assert overlapping > cycles // 2


def test_registry_pair_is_the_serial_backend() -> None:
    pair = registry.simulated_pair("serial", joint_names=("left_knee_joint",))
    try:
        assert pair.backend.backend_name == "serial"
        assert pair.notes["transport"] == "pty"
        assert pair.device.paths[0].endswith("ttyGO0")
    finally:
        pair.close()
    assert not os.path.exists(pair.device.paths[0])


@pytest.mark.hardware
def test_real_motors_answer() -> None:
    """Real GO-M8010-6 motors: set G1STACK_SERIAL_PROFILE to a profile (e.g. a copy of configs/hw/serial_g1.yaml
    edited for your ports) and run ``pytest -m hardware``. Reads only: the motors are queried in BRAKE, never enabled.
    """
    path = os.environ.get("G1STACK_SERIAL_PROFILE")
    assert path, "set G1STACK_SERIAL_PROFILE to the profile of the motors on this machine"
    backend = registry.open_backend(path)
    try:
        backend.configure()  # every motor must answer a BRAKE query (the error names any that does not)
        for _ in range(50):
            state = backend.read()
        assert state.healthy, backend.health
        assert np.all(np.isfinite(state.temperature))
        for stats in backend.port_stats():
            print(f"{stats.device}: {stats.motors} motors, cycle median {stats.cycle_median_s * 1e3:.3f} ms, "
                  f"p99 {stats.cycle_p99_s * 1e3:.3f} ms, low latency {stats.low_latency}")  # fmt: skip
    finally:
        backend.close()
