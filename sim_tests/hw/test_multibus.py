"""Conformance of the multi-bus backends (issue 19, items 1 and 4), beside test_conformance.py's suite.

Every backend that drives several buses — the composite (one part per bus: the G1 on four CAN buses, in parallel
and one after the other; CAN legs + RS-485 arms) and the serial backend (two RS-485 ports) — against its simulated
devices, with one bus cut (``faults.disconnected_buses``) while the others keep answering:

- the state reports exactly the cut bus's joints as DISCONNECTED, every other joint OK and fresh;
- the other buses keep cycling, and (parallel backends) the read no longer waits for the cut bus;
- the deploy safety layer damps on it, naming the joints;
- the bus comes back and the state is healthy again.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from g1stack.deploy.safety import SafetyAction, SafetyConfig, SafetyLayer, Trigger
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.backends import composite
from g1stack.hw_drivers.backends.composite import CompositeBackend, g1_can_buses
from g1stack.hw_drivers.selftest import moderate_gains
from g1stack.hw_drivers.simulated.pair import CYCLE_S, SimPair
from g1stack.hw_drivers.types import JointCommand, JointFault

PAIRS: dict[str, Callable[[], SimPair]] = {
    "can_4_buses": lambda: composite.simulated_pair(parts=g1_can_buses(4)),
    "can_4_buses_sequential": lambda: composite.simulated_pair(parts=g1_can_buses(4), parallel=False),
    "composite_can_serial": lambda: registry.simulated_pair("composite"),
    "serial_2_ports": lambda: registry.simulated_pair("serial"),
}


@pytest.fixture(params=list(PAIRS))
def active(request: pytest.FixtureRequest) -> Iterator[tuple[SimPair, JointCommand]]:
    pair = PAIRS[request.param]()
    try:
        b = pair.backend
        b.configure()
        b.activate()
        state = pair.exchange_until(JointCommand.damping(b.joint_names, 0.5), lambda s: s.healthy, 3.0)
        hold = JointCommand.zeros(b.joint_names)
        hold.q[:] = state.q
        hold.kp[:], hold.kd[:] = moderate_gains(b.joint_names)
        yield pair, hold
    finally:
        pair.close()


def _read_timeout_of_bus(pair: SimPair, bus: int) -> float:
    """The read timeout the backend would wait on the cut bus if it still waited for it, s."""
    b = pair.backend
    if isinstance(b, CompositeBackend):
        offsets = np.cumsum([len(p.buses()) for p in b.parts])
        return b.parts[int(np.searchsorted(offsets, bus, side="right"))].timing.read_timeout_s
    return b.timing.read_timeout_s


def test_buses_list_every_joint_once(active: tuple[SimPair, JointCommand]) -> None:
    pair, _ = active
    buses = pair.backend.buses()
    assert len(buses) >= 2
    joints = [j for _, js in buses for j in js]
    assert sorted(joints) == sorted(pair.backend.joint_names)
    assert len({label for label, _ in buses}) == len(buses)


def test_one_bus_cut_reports_exactly_its_joints_and_the_others_keep_cycling(
    active: tuple[SimPair, JointCommand],
) -> None:
    pair, hold = active
    b = pair.backend
    label, cut_joints = b.buses()[1]
    cut = np.isin(np.array(b.joint_names), cut_joints)
    parallel = not (isinstance(b, CompositeBackend) and not b.parallel)

    pair.device.faults.disconnected_buses = (1,)
    state = pair.exchange_until(hold, lambda s: bool(np.all(s.joint_fault[cut] == JointFault.DISCONNECTED)), 3.0)
    assert label in b.bus_loss.last_event and "lost" in b.bus_loss.last_event
    assert all(j in b.bus_loss.last_event for j in cut_joints)

    # The other buses answer on: their joints OK and fresh every cycle, the cut bus's exactly DISCONNECTED.
    stamps, seq = state.joint_stamp.copy(), state.seq
    reads = []
    for _ in range(40):
        b.write(hold)
        pair.advance(CYCLE_S)
        t0 = time.monotonic()
        state = b.read()
        reads.append(time.monotonic() - t0)
        assert np.all(state.joint_fault[cut] == JointFault.DISCONNECTED)
        others = {n: JointFault(int(f)).name for n, f in zip(b.joint_names, state.joint_fault, strict=True)}
        assert np.all(state.joint_fault[~cut] == JointFault.OK), others
        assert not state.healthy
    assert state.seq > seq
    assert np.all(state.joint_stamp[~cut] > stamps[~cut]), "the answering buses' joints must stay fresh"
    assert np.all(state.joint_stamp[cut] == stamps[cut])
    if parallel:  # the read no longer waits for the cut bus: the others keep their cycle time
        assert float(np.median(reads)) < _read_timeout_of_bus(pair, 1), reads

    # The daemon's safety layer damps on it at once, and its reason names the unusable joints.
    safety = SafetyLayer(SafetyConfig(), b.limits)
    verdict = safety.check(state)
    assert not verdict.ok and verdict.trigger is Trigger.BUS and verdict.action is SafetyAction.DAMP
    assert verdict.joint in cut_joints and "DISCONNECTED" in verdict.reason
    assert all(j in verdict.reason for j in cut_joints) and not any(
        j in verdict.reason for j in b.joint_names if j not in cut_joints
    )

    pair.device.faults.disconnected_buses = ()
    pair.exchange_until(hold, lambda s: s.healthy, 3.0)
    assert "answers again" in b.bus_loss.last_event and b.bus_loss.losses == 1


@pytest.mark.parametrize("setup", ["can_1_bus", "can_4_buses", "serial_2_ports"])
def test_a_modelled_wire_bounds_the_cycle_by_the_busiest_bus(setup: str) -> None:
    """With the wire time modelled in the devices, a cycle cannot beat its busiest bus's wire time: 29 exchanges of
    222 µs on one CAN bus, 8 on the busiest of four, 15 × 82.5 µs on the busier RS-485 port."""
    from g1stack.hw_drivers.simulated.can_motors import frame_bits

    can_exchange = 2 * frame_bits(8) / 1e6
    if setup == "serial_2_ports":
        pair, wire = registry.simulated_pair("serial", wire_baud=4e6), 15 * 33 * 10 / 4e6
    else:
        buses = 1 if setup == "can_1_bus" else 4
        pair = composite.simulated_pair(parts=g1_can_buses(buses), part_options={"can": {"wire_bitrate": 1e6}})
        wire = max(len(j) for _, j in g1_can_buses(buses)) * can_exchange
    try:
        b = pair.backend
        b.configure()
        b.activate()
        cmd = JointCommand.damping(b.joint_names, 0.5)
        pair.exchange_until(cmd, lambda s: s.healthy, 3.0)
        times = []
        for _ in range(30):
            pair.advance(CYCLE_S)
            t0 = time.monotonic()
            b.write(cmd)
            state = b.read()
            times.append(time.monotonic() - t0)
            assert state.healthy
        assert min(times) >= wire * 0.95, (min(times), wire)
    finally:
        pair.close()
