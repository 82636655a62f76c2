"""The loop triggers (deploy/monitors.py): writer heartbeat, overrun rate, frozen encoder — each at its threshold and
not below, then through the policy tick (DAMP in the same tick, the reason in the event and the blackbox)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from g1stack.deploy.errors import DeployConfigError
from g1stack.deploy.monitors import LoopMonitors
from g1stack.deploy.safety import TRIGGERS, SafetyAction, SafetyConfig, Trigger
from g1stack.deploy.state_machine import Mode
from g1stack.hw_drivers.types import JointCommand, RobotState

from .test_loop import NAMES, Harness, standing  # noqa: F401  (standing: the module-scoped policy fixture)

J = 3  # the joint the frozen-encoder tests drive


def monitors(**config: object) -> LoopMonitors:
    return LoopMonitors(SafetyConfig(**config), NAMES, 0.02)  # type: ignore[arg-type]


def fresh(state: RobotState) -> RobotState:
    state.seq += 1
    return state


def driving(target: float, kp: float = 40.0) -> JointCommand:
    cmd = JointCommand.zeros(NAMES)
    cmd.q[:] = 0.0
    cmd.q[J] = target
    cmd.kp[:] = kp
    return cmd


# -- writer heartbeat ------------------------------------------------------------------------------------------------


def test_writer_heartbeat_trips_at_its_age_limit() -> None:
    m = monitors(writer_max_gap_ms=40.0)
    state = RobotState.allocate(NAMES, has_imu=True)
    assert m.check(state, now=0.0399, heartbeat=0.0).ok
    v = m.check(state, now=0.040, heartbeat=0.0)
    assert v.trigger is Trigger.WRITER and v.action is SafetyAction.DAMP and "wedged" in v.reason
    assert v.value == pytest.approx(40.0)
    assert m.check(state, now=10.0, heartbeat=math.nan).ok  # no writer
    assert m.check(state, now=10.0, heartbeat=-math.inf).ok  # not started yet
    assert monitors(writer_enabled=False).check(state, now=10.0, heartbeat=0.0).ok


# -- overrun rate ----------------------------------------------------------------------------------------------------


def test_overrun_trips_at_k_of_the_last_n_ticks() -> None:
    m = monitors(overrun_max_late=3, overrun_window=5)
    state = RobotState.allocate(NAMES, has_imu=True)
    for overran in (True, False, True, False, False):  # 2 of 5
        m.note_tick(overran)
    assert m.check(state, now=0.0).ok
    m.note_tick(True)  # the window slides: T F T F F → F T F F T … still 2 of the last 5
    assert m.late_count == 2 and m.check(state, now=0.0).ok
    m.note_tick(True)  # 3 of the last 5
    v = m.check(state, now=0.0)
    assert v.trigger is Trigger.OVERRUN and "3 of the last 5 policy ticks overran the 20.0 ms period" in v.reason
    for _ in range(5):
        m.note_tick(False)
    assert m.check(state, now=0.0).ok
    with pytest.raises(DeployConfigError) as info:
        SafetyConfig(overrun_max_late=6, overrun_window=5)
    assert info.value.field == "overrun_max_late"


# -- frozen encoder --------------------------------------------------------------------------------------------------


def test_a_joint_commanded_to_move_that_never_changes_trips_after_n_fresh_states() -> None:
    m = monitors(frozen_encoder_ticks=5, frozen_encoder_min_error=0.05)
    state = RobotState.allocate(NAMES, has_imu=True)
    state.q[:] = 0.0
    m.note_command(driving(0.3))
    m.check(fresh(state), now=0.0)  # the first fresh state: nothing to compare with
    for _ in range(4):
        assert m.check(fresh(state), now=0.0).ok
        state.q[:J] += 1e-3  # the other joints move; joint J is stuck
        state.q[J + 1 :] -= 1e-3
    v = m.check(fresh(state), now=0.0)
    assert v.trigger is Trigger.FROZEN_ENCODER and v.joint == NAMES[J] and v.value == 5
    assert f"joint {NAMES[J]} reads 0.000000 rad unchanged for 5 states while commanded to 0.3000 rad" in v.reason


def test_frozen_encoder_needs_a_command_to_move_and_fresh_identical_readings() -> None:
    state = RobotState.allocate(NAMES, has_imu=True)
    state.q[:] = 0.0
    cases = {
        "held at its target": driving(0.049),  # |q* − q| below the 0.05 rad that counts as "commanded to move"
        "no position gain": driving(0.3, kp=0.0),
    }
    for what, cmd in cases.items():
        m = monitors(frozen_encoder_ticks=3)
        m.note_command(cmd)
        assert all(m.check(fresh(state), now=0.0).ok for _ in range(10)), what
    # A change of one ulp is a change; a repeated state (same seq) is not counted (that is the stale trigger's).
    m = monitors(frozen_encoder_ticks=3)
    m.note_command(driving(0.3))
    for k in range(10):
        state.q[J] = np.nextafter(state.q[J], 1.0) if k % 2 else state.q[J]
        assert m.check(fresh(state), now=0.0).ok
    m.check(fresh(state), now=0.0)
    assert all(m.check(state, now=0.0).ok for _ in range(10))  # seq not advancing: the streak stays at 1
    assert monitors(frozen_encoder_enabled=False).check(fresh(state), now=0.0).ok


# -- through the policy tick ---------------------------------------------------------------------------------------


def _blackbox_verdicts(h: Harness) -> np.ndarray:
    return h.blackbox.snapshot()["verdict"]


def test_too_many_overruns_damp_in_run_with_the_reason_in_the_blackbox(standing: Path) -> None:  # noqa: F811
    h = Harness(standing)
    h.to_run()
    for _ in range(10):  # the policy: 30 ms at 50 Hz, 10 ms late every tick
        h.now += 0.03
        h.state.seq += 1
        h.state.timestamp = h.now
        h.states.publish(h.state, h.now)
        h.tick(h.now, 0.025)
    h.step(1)
    assert h.machine.mode is Mode.DAMP
    event = h.tick.safety_events[-1]
    assert event.trigger == "overrun" and event.acted == "DAMP" and "10 of the last 50" in event.reason
    assert _blackbox_verdicts(h)[-1] == 1 + TRIGGERS.index(Trigger.OVERRUN)


def test_a_frozen_encoder_damps_in_run(standing: Path) -> None:  # noqa: F811
    h = Harness(standing)
    h.state.q[J] += 0.2  # the standing policy pulls this joint back to its default pose: commanded to move
    h.to_run()
    for _ in range(30):
        if h.machine.mode is not Mode.RUN:
            break
        h.step(1)  # the state never changes: every joint reads the same value, joint J far from its target
    assert h.machine.mode is Mode.DAMP
    event = h.tick.safety_events[-1]
    assert event.trigger == "frozen_encoder" and NAMES[J] in event.reason
    assert _blackbox_verdicts(h)[-1] == 1 + TRIGGERS.index(Trigger.FROZEN_ENCODER)


def test_a_still_robot_at_its_targets_never_trips_the_loop_triggers(standing: Path) -> None:  # noqa: F811
    h = Harness(standing)
    h.to_run()
    h.step(200)  # 4 s at the default pose: every reading identical, but nothing is commanded to move
    assert h.machine.mode is Mode.RUN and not h.tick.safety_events


def test_the_compiled_frozen_encoder_step_equals_its_numpy_reference() -> None:
    """Random sequences of commands and readings (repeats, ulp changes, NaN, joints below the error): the compiled
    step and the numpy one give the same streaks, the same trips and the same remembered reading, tick by tick."""
    from g1stack.deploy import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed: only the reference runs")
    rng = np.random.default_rng(7)
    fast, ref = monitors(frozen_encoder_ticks=4), monitors(frozen_encoder_ticks=4)
    ref.compiled = False
    state = RobotState.allocate(NAMES, has_imu=True)
    state.q[:] = rng.uniform(-1, 1, len(NAMES))
    cmd = JointCommand.zeros(NAMES)
    trips = 0
    for _ in range(2000):
        if rng.random() < 0.1:
            cmd.q[:] = state.q + rng.choice([0.0, 0.049, 0.05, 0.3, np.nan], len(NAMES))
            cmd.kp[:] = rng.choice([0.0, 40.0], len(NAMES))
            fast.note_command(cmd)
            ref.note_command(cmd)
        move = rng.random(len(NAMES)) < 0.3
        state.q[move] = np.nextafter(state.q[move], 2.0)
        if rng.random() < 0.02:
            state.q[rng.integers(len(NAMES))] = np.nan
        state.seq += 1
        a, b = fast.check(state, now=0.0), ref.check(state, now=0.0)
        assert np.array_equal(fast.frozen_ticks, ref.frozen_ticks)
        assert np.array_equal(fast._prev_q, ref._prev_q, equal_nan=True)
        assert (a.ok, a.trigger, a.reason) == (b.ok, b.trigger, b.reason)
        trips += not a.ok
    assert trips > 10  # the sequences do trip (the comparison is not vacuous)
