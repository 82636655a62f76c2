"""One conformance suite for every backend + simulated device pair (python-can's back2back idea).

Each test runs against ``registry.simulated_pair(name)``: the real backend code talking real protocol bytes to
a simulated device whose shafts are driven by a plant. A backend whose pair cannot be built fails here
(BackendUnavailable names the extra to install): CI installs every extra, so nothing is skipped silently.

Timing: every exchange is write → ``pair.advance(CYCLE_S)`` → read, i.e. 500 Hz. Lock-step pairs step their
plant in ``advance``; real-time pairs (the DDS peer runs in its own process) sleep.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from g1stack.hw_drivers import registry
from g1stack.hw_drivers.base import Lifecycle
from g1stack.hw_drivers.selftest import moderate_gains
from g1stack.hw_drivers.simulated.pair import CYCLE_S, SimPair
from g1stack.hw_drivers.types import JointCommand, JointFault, LifecycleError, RobotState

BACKENDS = ("sim", pytest.param("unitree_dds", marks=pytest.mark.dds), "can", "serial", "dynamixel", "composite",
            "composite_can_4_buses")  # fmt: skip

# Decoded commands pass through each protocol's fixed-point encoding and the joint↔motor transform, so a value
# clamped exactly to a limit may come back a quantum beyond it. These tolerances are far below anything that
# matters mechanically (1 mrad, 0.01 of a gain or torque unit).
Q_TOL, OTHER_TOL = 1e-3, 1e-2


def _open(name: str) -> SimPair:
    if name == "composite_can_4_buses":  # the G1 on four CAN buses, one worker per bus (configs/hw/can_g1_4bus.yaml)
        from g1stack.hw_drivers.backends import composite

        return composite.simulated_pair(parts=composite.g1_can_buses(4))
    return registry.simulated_pair(name)


@pytest.fixture(params=BACKENDS)
def pair(request: pytest.FixtureRequest) -> Iterator[SimPair]:
    p = _open(request.param)
    try:
        yield p
    finally:
        p.close()


def _hold_command(pair: SimPair, state: RobotState) -> JointCommand:
    cmd = JointCommand.zeros(pair.backend.joint_names)
    cmd.q[:] = state.q
    cmd.kp[:], cmd.kd[:] = moderate_gains(cmd.joint_names)
    return cmd


@pytest.fixture
def active(pair: SimPair) -> Iterator[tuple[SimPair, JointCommand]]:
    """The pair with its backend active, a first healthy state read, and a command holding that pose.

    After every test that uses it — each fault case included — nothing beyond the limits reached the device.
    """
    pair.backend.configure()
    pair.backend.activate()
    damping = JointCommand.damping(pair.backend.joint_names, 0.5)
    state = pair.exchange_until(damping, lambda s: s.healthy, timeout_s=2.0)
    yield pair, _hold_command(pair, state)
    lower, upper = _bounds(pair)
    assert pair.device.received.within(lower, upper) == []
    assert pair.device.received.non_finite == 0


# -- lifecycle ---------------------------------------------------------------------------------------------------


def test_lifecycle_rules(pair: SimPair) -> None:
    b = pair.backend
    cmd = JointCommand.zeros(b.joint_names)
    with pytest.raises(LifecycleError):
        b.read()
    with pytest.raises(LifecycleError):
        b.write(cmd)
    b.configure()
    with pytest.raises(LifecycleError):
        b.write(cmd)
    b.read()  # allowed while inactive
    b.activate()
    assert b.write(cmd).sent
    b.deactivate()
    assert b.lifecycle is Lifecycle.INACTIVE
    with pytest.raises(LifecycleError):
        b.write(cmd)
    b.close()
    b.close()
    with pytest.raises(LifecycleError):
        b.read()


# -- a command moves the joint and the state reports it ------------------------------------------------------------


def test_command_moves_every_joint_and_state_reports_it(active: tuple[SimPair, JointCommand]) -> None:
    pair, cmd = active
    b, limits = pair.backend, pair.backend.limits
    for _ in range(round(0.3 / CYCLE_S)):
        state = pair.exchange(cmd)
    q0 = state.q.copy()
    sign = np.where(q0 + 0.1 < limits.upper - 0.05, 1.0, -1.0)
    cmd.q[:] = q0 + 0.1 * sign
    for _ in range(round(0.5 / CYCLE_S)):
        state = pair.exchange(cmd)
    assert state.healthy, b.health
    moved = (state.q - q0) * sign
    lagging = [n for n, m in zip(b.joint_names, moved, strict=True) if m < 0.05]
    assert not lagging, f"joints that did not follow a 0.1 rad step: {lagging}"
    if pair.plant is not None:
        idx = pair.plant.joint_index(b.joint_names)
        q_plant, _, _ = pair.plant.read_joints(idx)
        tolerance = float(pair.notes.get("q_tolerance", 2e-3))
        np.testing.assert_allclose(state.q, q_plant, atol=tolerance)


def test_timestamps_increase_and_seq_counts_fresh_reads(active: tuple[SimPair, JointCommand]) -> None:
    pair, cmd = active
    stamps, seqs = [], []
    for _ in range(30):
        state = pair.exchange(cmd)
        stamps.append(state.timestamp)
        seqs.append(state.seq)
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert all(b >= a for a, b in itertools.pairwise(seqs))
    assert seqs[-1] > seqs[0]


# -- limits ------------------------------------------------------------------------------------------------------


def _bounds(pair: SimPair) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    lim = pair.backend.limits
    lower = {"q": lim.lower - Q_TOL, "dq": -lim.velocity - OTHER_TOL, "kp": np.full(lim.num_joints, -OTHER_TOL),
             "kd": np.full(lim.num_joints, -OTHER_TOL), "tau": -lim.effort - OTHER_TOL}  # fmt: skip
    upper = {"q": lim.upper + Q_TOL, "dq": lim.velocity + OTHER_TOL, "kp": lim.kp_max + OTHER_TOL,
             "kd": lim.kd_max + OTHER_TOL, "tau": lim.effort + OTHER_TOL}  # fmt: skip
    return lower, upper


def test_commands_beyond_limits_are_clamped_before_reaching_the_device(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    b, lim = pair.backend, pair.backend.limits
    wild = JointCommand.zeros(b.joint_names)
    wild.q[:] = lim.upper + 1.0
    wild.dq[:] = -(lim.velocity + 10.0)
    wild.kp[:] = lim.kp_max * 10.0
    wild.kd[:] = lim.kd_max * 10.0
    wild.tau[:] = lim.effort * 10.0
    result = b.write(wild)
    assert result.clamped
    assert result.clamped_joints.all()
    assert b.health.clamped_commands >= 1
    pair.advance(CYCLE_S)
    b.read()
    for _ in range(5):
        pair.exchange(hold)
    lower, upper = _bounds(pair)
    assert pair.device.received.count > 0
    assert pair.device.received.within(lower, upper) == []


def test_non_finite_command_is_rejected_and_never_reaches_the_device(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    bad = hold.copy()
    bad.q[0] = np.nan
    bad.tau[-1] = np.inf
    result = pair.backend.write(bad)
    assert result.rejected
    assert pair.backend.health.rejected_commands == 1
    for _ in range(5):
        pair.exchange(hold)
    assert pair.device.received.non_finite == 0


# -- shutdown ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BACKENDS)
def test_clean_shutdown_disables_motors_and_leaves_no_threads(name: str) -> None:
    baseline = {t.ident for t in threading.enumerate()}
    pair = _open(name)
    try:
        pair.backend.configure()
        pair.backend.activate()
        hold = JointCommand.damping(pair.backend.joint_names, 0.5)
        pair.exchange_until(hold, lambda s: s.healthy, timeout_s=2.0)
        assert pair.device.received.enabled.any()
        pair.backend.close()
        deadline = time.monotonic() + 1.0
        while pair.device.received.enabled.any() and time.monotonic() < deadline:
            pair.advance(CYCLE_S)
        assert not pair.device.received.enabled.any(), "motors still enabled after close()"
    finally:
        pair.close()
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        extra = [t for t in threading.enumerate() if t.ident not in baseline and t.is_alive()]
        if not extra:
            break
        time.sleep(0.02)
    assert not extra, f"threads left running: {[t.name for t in extra]}"


# -- faults ------------------------------------------------------------------------------------------------------


def _faulted(state: RobotState, *codes: JointFault) -> bool:
    return (not state.healthy) and bool(np.isin(state.joint_fault, [int(c) for c in codes]).any())


def test_dropped_replies_are_reported_and_recovered_from(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    pair.device.faults.drop_rate = 1.0
    pair.exchange_until(hold, lambda s: _faulted(s, JointFault.TIMEOUT, JointFault.STALE), timeout_s=0.1 + 0.1)
    h = pair.backend.health
    assert h.timeouts + h.stale_reads > 0
    pair.device.faults.drop_rate = 0.0
    pair.exchange_until(hold, lambda s: s.healthy, timeout_s=0.2 + 0.1)


def test_corrupted_frames_are_rejected_and_counted(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    pair.device.faults.corrupt_crc_rate = 1.0
    pair.exchange_until(hold, lambda s: not s.healthy, timeout_s=0.3)
    h = pair.backend.health
    assert h.crc_errors + h.malformed_frames > 0
    pair.device.faults.corrupt_crc_rate = 0.0
    pair.exchange_until(hold, lambda s: s.healthy, timeout_s=0.5)


def test_stale_replies_are_reported(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    pair.device.faults.stale = True
    stale_after = pair.backend.timing.stale_after_s
    pair.exchange_until(hold, lambda s: _faulted(s, JointFault.STALE), timeout_s=stale_after + 0.2)
    pair.device.faults.stale = False
    pair.exchange_until(hold, lambda s: s.healthy, timeout_s=0.5)


def test_delayed_replies_time_out(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    timing = pair.backend.timing
    pair.device.faults.delay_s = max(3.0 * timing.read_timeout_s, 2.0 * timing.stale_after_s)
    pair.exchange_until(hold, lambda s: _faulted(s, JointFault.TIMEOUT, JointFault.STALE), timeout_s=0.5)
    h = pair.backend.health
    assert h.timeouts + h.stale_reads > 0
    pair.device.faults.delay_s = 0.0
    pair.exchange_until(hold, lambda s: s.healthy, timeout_s=1.0)


def test_a_device_that_disappears_and_comes_back(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    pair.device.faults.disconnected = True
    pair.exchange_until(hold, lambda s: _faulted(s, JointFault.TIMEOUT, JointFault.DISCONNECTED, JointFault.STALE), 0.3)
    pair.device.faults.disconnected = False
    pair.exchange_until(hold, lambda s: s.healthy, timeout_s=1.0)


def test_motor_error_bits_are_reported_per_joint(active: tuple[SimPair, JointCommand]) -> None:
    pair, hold = active
    joint = pair.backend.joint_names[0]
    pair.device.faults.motor_error_joints = (joint,)
    state = pair.exchange_until(hold, lambda s: s.joint_fault[0] == JointFault.MOTOR_ERROR, timeout_s=0.3)
    assert state.motor_error[0] != 0
    assert not state.healthy
    assert not np.any(state.joint_fault[1:] == JointFault.MOTOR_ERROR)
    assert pair.backend.health.motor_errors > 0
    pair.device.faults.motor_error_joints = ()
    pair.exchange_until(hold, lambda s: s.healthy, timeout_s=0.5)


def test_a_stuck_value_is_reported_as_the_device_sends_it(active: tuple[SimPair, JointCommand]) -> None:
    """A frozen encoder cannot be told from a still joint by the bus alone; the HAL reports what the device says.

    The deploy safety layer catches it (tracking error); here we check the other joints are unaffected and
    that nothing crashes while the command and the reported value disagree.
    """
    pair, hold = active
    joint = pair.backend.joint_names[-1]
    for _ in range(10):
        state = pair.exchange(hold)
    stuck_at = state.q[-1]
    pair.device.faults.stuck_joints = (joint,)
    for _ in range(5):
        pair.exchange(hold)
    frozen = pair.backend.state.q[-1]
    cmd = hold.copy()
    lim = pair.backend.limits
    cmd.q[-1] = np.clip(stuck_at + 0.2, lim.lower[-1], lim.upper[-1])
    for _ in range(round(0.3 / CYCLE_S)):
        state = pair.exchange(cmd)
    assert state.q[-1] == frozen
    assert not np.any(state.joint_fault[:-1])
