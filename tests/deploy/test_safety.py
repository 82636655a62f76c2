"""The safety layer: one test per trigger at its threshold, hand-worked filter numbers, and a property test that no
command ever leaves it beyond the limits."""

from __future__ import annotations

import logging
import math
import tracemalloc
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from g1stack.contract import g1_robot_spec
from g1stack.deploy.errors import DeployConfigError
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.deploy.safety import (
    STATE_DQ_BOUND,
    STATE_Q_BOUND,
    STATE_TRIGGERS,
    TRIGGERS,
    SafetyAction,
    SafetyConfig,
    SafetyLayer,
    Trigger,
)
from g1stack.deploy.standing_policy import build_standing_policy, standing_policy_spec, write_linear_policy
from g1stack.hw_drivers.types import JointCommand, JointFault, JointLimits, RobotState

from .hypothesis_profiles import examples

G1 = g1_robot_spec("g1_29dof")
# A knee (139 N·m), an ankle roll (50 N·m, ±0.2618 rad), a shoulder pitch (25 N·m) and a wrist pitch (5 N·m).
JOINTS = ("left_knee_joint", "left_ankle_roll_joint", "left_shoulder_pitch_joint", "left_wrist_pitch_joint")
KNEE, ANKLE, SHOULDER, WRIST = range(4)
LIMITS = JointLimits.from_robot_spec(G1, JOINTS)
IMU_BACKEND = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})


def layer(**config: object) -> SafetyLayer:
    return SafetyLayer(SafetyConfig(**config), LIMITS, G1)  # type: ignore[arg-type]


def healthy(names: Sequence[str] = JOINTS, *, seq: int = 1, t: float = 100.0) -> RobotState:
    """A fresh, healthy state at the default pose, IMU upright, read at time ``t``."""
    state = RobotState.allocate(tuple(names), has_imu=True)
    state.q[:] = [G1.joint(n).default_pos for n in names]
    state.healthy, state.seq, state.timestamp = True, seq, t
    return state


def command(
    q: Sequence[float], *, dq: float | Sequence[float] = 0.0, kp: float | Sequence[float] = 0.0,
    kd: float | Sequence[float] = 0.0, tau: float | Sequence[float] = 0.0,
) -> JointCommand:  # fmt: skip
    cmd = JointCommand.zeros(JOINTS)
    cmd.q[:], cmd.dq[:], cmd.kp[:], cmd.kd[:], cmd.tau[:] = q, dq, kp, kd, tau
    return cmd


def torque_estimate(cmd: JointCommand, state: RobotState) -> np.ndarray:
    """τ̂ = kp·(q* − q) + kd·(dq* − dq) + τ, N·m (NaN where the state is not finite)."""
    with np.errstate(all="ignore"):  # the test's arithmetic, not the layer's
        return cmd.kp * (cmd.q - state.q) + cmd.kd * (cmd.dq - state.dq) + cmd.tau


# -- configuration -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"soft_limit_factor": 1.5}, "soft_limit_factor"),
        ({"soft_limit_factor": 0.0}, "soft_limit_factor"),
        ({"max_target_rate": -0.1}, "max_target_rate"),
        ({"torque_cap_factor": float("nan")}, "torque_cap_factor"),
        ({"stale_max_repeats": 0}, "stale_max_repeats"),
        ({"bus_max_unhealthy_ticks": 1.5}, "bus_max_unhealthy_ticks"),
        ({"fall_max_tilt": 4.0}, "fall_max_tilt"),
        ({"fall_enabled": "yes"}, "fall_enabled"),
        ({"stale_action": "reboot"}, "stale_action"),
        ({"motor_error_mask": -1}, "motor_error_mask"),
        ({"bus_immediate_faults": ("OK",)}, "bus_immediate_faults"),
        ({"bus_immediate_faults": ("LOST",)}, "bus_immediate_faults"),
    ],
)
def test_invalid_settings_are_refused_naming_the_field(values: dict, field: str) -> None:
    with pytest.raises(DeployConfigError) as info:
        SafetyConfig(**values)
    assert info.value.field == field


def test_settings_round_trip_through_plain_values() -> None:
    config = SafetyConfig(stale_action="estop", bus_immediate_faults=("disconnected", "CRC"), fall_min_height=None)
    assert config.stale_action is SafetyAction.ESTOP
    assert config.bus_immediate_faults == (JointFault.DISCONNECTED, JointFault.CRC)
    plain = config.as_dict()
    assert plain["stale_action"] == "estop" and plain["bus_immediate_faults"] == ["DISCONNECTED", "CRC"]
    assert SafetyConfig.from_dict(plain) == config
    with pytest.raises(DeployConfigError, match="unknown safety setting") as info:
        SafetyConfig.from_dict({"max_target_rat": 0.3})
    assert info.value.field == "max_target_rat"


# -- triggers: each fires at its threshold, not below -----------------------------------------------------------


def assert_fires(verdict: object, trigger: Trigger, action: SafetyAction = SafetyAction.DAMP) -> None:
    assert not verdict.ok, "expected a trip"  # type: ignore[attr-defined]
    assert verdict.trigger is trigger, verdict  # type: ignore[attr-defined]
    assert verdict.action is action  # type: ignore[attr-defined]
    assert verdict.reason  # type: ignore[attr-defined]


def test_a_healthy_state_passes() -> None:
    verdict = layer().check(healthy(), np.zeros((1, 10), np.float32), np.zeros((1, 4), np.float32), now=100.0)
    assert verdict.ok and verdict.trigger is Trigger.NONE and verdict.action is SafetyAction.NONE
    assert not verdict.fired.any() and verdict.reason == ""


@pytest.mark.parametrize("action", [SafetyAction.DAMP, SafetyAction.ESTOP])
def test_nonfinite_state_observation_and_action(action: SafetyAction) -> None:
    safety = layer(nonfinite_action=action)
    state = healthy()
    state.dq[SHOULDER] = np.nan
    verdict = safety.check(state, now=100.0)
    assert_fires(verdict, Trigger.NONFINITE, action)
    assert verdict.joint == "left_shoulder_pitch_joint" and "dq" in verdict.reason

    obs = np.zeros((1, 8), np.float32)
    obs[0, 5] = np.inf
    assert_fires(safety.check(healthy(seq=2), obs, now=100.0), Trigger.NONFINITE, action)
    raw = np.zeros((1, 4), np.float32)
    raw[0, 2] = np.nan
    verdict = safety.check(healthy(seq=3), np.zeros((1, 8), np.float32), raw, now=100.0)
    assert_fires(verdict, Trigger.NONFINITE, action)
    assert "raw action[2]" in verdict.reason

    imu = healthy(seq=4)
    imu.imu_gyro[1] = -np.inf
    assert_fires(safety.check(imu, now=100.0), Trigger.NONFINITE, action)
    imu.has_imu = False  # no IMU: its fields are not data
    imu.seq = 5
    assert safety.check(imu, now=100.0).ok
    assert layer(nonfinite_enabled=False).check(state, now=100.0).ok


def test_stale_by_age() -> None:
    # state read at t = 0 s; the check at 0.05 s sees an age of 50 ms, the limit.
    safety = layer(stale_action="estop")
    state = healthy(t=0.0)
    assert safety.check(state, now=0.0499).ok
    state.seq += 1
    verdict = safety.check(state, now=0.05)
    assert_fires(verdict, Trigger.STALE, SafetyAction.ESTOP)
    assert verdict.value == pytest.approx(50.0) and verdict.threshold == 50.0
    state.timestamp = float("-inf")  # never read
    state.seq += 1
    assert_fires(layer().check(state, now=0.0), Trigger.STALE)


def test_stale_by_a_sequence_number_that_stops() -> None:
    # Limit 3 repeats: the 1st check sees seq 7, checks 2–4 see it again (repeats 1, 2, 3) → the 4th trips.
    safety = layer(stale_max_repeats=3)
    state = healthy(seq=7)
    results = [safety.check(state, now=100.0).ok for _ in range(4)]
    assert results == [True, True, True, False]
    assert safety.check(state, now=100.0).trigger is Trigger.STALE
    state.seq = 8
    assert safety.check(state, now=100.0).ok  # advancing again


def test_stale_by_a_device_tick_that_stops() -> None:
    safety = layer(stale_max_repeats=2)
    state = healthy()
    state.device_tick = 1000
    for k, expect in enumerate([True, True, False]):
        state.seq = 10 + k  # fresh reads, but the device clock is stuck
        verdict = safety.check(state, now=100.0)
        assert verdict.ok is expect
    assert_fires(verdict, Trigger.STALE)
    assert "device tick 1000" in verdict.reason


def test_bus_unhealthy_for_consecutive_ticks() -> None:
    safety = layer(bus_max_unhealthy_ticks=3)
    state = healthy()
    state.joint_fault[WRIST] = JointFault.CRC
    state.healthy = False
    for k, expect in enumerate([True, True, False]):
        state.seq = k + 1
        verdict = safety.check(state, now=100.0)
        assert verdict.ok is expect
    assert_fires(verdict, Trigger.BUS)
    assert "left_wrist_pitch_joint=CRC" in verdict.reason
    # A healthy read in between restarts the count.
    safety.reset()
    for k, ok in enumerate([False, False, True, False, False]):
        state.seq, state.healthy = 10 + k, ok
        assert safety.check(state, now=100.0).ok


def test_bus_fault_that_cannot_be_transient_trips_at_once() -> None:
    state = healthy()
    state.joint_fault[KNEE] = JointFault.DISCONNECTED
    verdict = layer(bus_action="estop").check(state, now=100.0)
    assert_fires(verdict, Trigger.BUS, SafetyAction.ESTOP)
    assert verdict.joint == "left_knee_joint" and "DISCONNECTED" in verdict.reason
    state.joint_fault[KNEE] = JointFault.TIMEOUT  # transient: counted as unhealthy reads, not immediate
    assert layer().check(state, now=100.0).ok
    assert_fires(layer(bus_immediate_faults=("timeout",)).check(state, now=100.0), Trigger.BUS)


def test_motor_error_bits() -> None:
    state = healthy()
    state.motor_error[ANKLE] = 0x10
    verdict = layer(motor_error_action="estop").check(state, now=100.0)
    assert_fires(verdict, Trigger.MOTOR_ERROR, SafetyAction.ESTOP)
    assert "0x00000010" in verdict.reason and verdict.joint == "left_ankle_roll_joint"
    assert layer(motor_error_mask=0xFFFFFFEF).check(state, now=100.0).ok  # that bit masked out
    state.motor_error[ANKLE] = 0
    assert layer().check(state, now=100.0).ok


def test_temperature_at_the_limit() -> None:
    state = healthy()
    state.temperature[:] = [60.0, np.nan, 89.99, 70.0]  # NaN: the motor does not report one
    assert layer(max_temperature_c=90.0).check(state, now=100.0).ok
    state.temperature[2] = 90.0
    verdict = layer(max_temperature_c=90.0, temperature_action="estop").check(state, now=100.0)
    assert_fires(verdict, Trigger.TEMPERATURE, SafetyAction.ESTOP)
    assert verdict.joint == "left_shoulder_pitch_joint" and verdict.value == 90.0


def test_joint_beyond_its_hard_range_by_the_margin() -> None:
    upper = float(LIMITS.upper[KNEE])  # 2.8798 rad
    state = healthy()
    state.q[KNEE] = upper + 0.1 - 1e-6
    assert layer(joint_limit_margin=0.1).check(state, now=100.0).ok
    state.q[KNEE] = upper + 0.1
    verdict = layer(joint_limit_margin=0.1, joint_limit_action="estop").check(state, now=100.0)
    assert_fires(verdict, Trigger.JOINT_LIMIT, SafetyAction.ESTOP)
    assert verdict.joint == "left_knee_joint"
    state.q[KNEE] = float(LIMITS.lower[KNEE]) - 0.1  # the lower side as well
    assert_fires(layer(joint_limit_margin=0.1).check(state, now=100.0), Trigger.JOINT_LIMIT)


def test_fall_by_tilt() -> None:
    # A 90° roll: q = (cos 45°, sin 45°, 0, 0); cos(tilt) = w² − x² − y² + z² = 0 exactly, so tilt = π/2 exactly.
    state = healthy()
    state.imu_quat[:] = [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0]
    verdict = layer(fall_max_tilt=math.pi / 2, fall_action="estop").check(state, now=100.0)
    assert_fires(verdict, Trigger.FALL, SafetyAction.ESTOP)
    assert verdict.value == math.pi / 2
    angle = math.pi / 2 - 1e-6
    state.imu_quat[:] = [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]
    assert layer(fall_max_tilt=math.pi / 2).check(state, now=100.0).ok
    state.has_imu = False  # without an IMU the tilt is unknown: no trip from it
    state.imu_quat[:] = [0.0, 1.0, 0.0, 0.0]
    assert layer().check(state, now=100.0).ok


def test_fall_by_pelvis_height() -> None:
    state = healthy()
    assert layer(fall_min_height=0.35).check(state, now=100.0, base_height=0.351).ok
    verdict = layer(fall_min_height=0.35).check(state, now=100.0, base_height=0.35)
    assert_fires(verdict, Trigger.FALL)
    assert "pelvis height" in verdict.reason
    assert layer(fall_min_height=None).check(state, now=100.0, base_height=0.1).ok


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_runaway_action(sign: float) -> None:
    raw = np.zeros((1, 4), np.float32)
    raw[0, 1] = sign * 49.99
    assert layer(max_abs_action=50.0).check(healthy(), None, raw, now=100.0).ok
    raw[0, 1] = sign * 50.0
    verdict = layer(max_abs_action=50.0, action_limit_action="estop").check(healthy(), None, raw, now=100.0)
    assert_fires(verdict, Trigger.ACTION_LIMIT, SafetyAction.ESTOP)


def test_every_trigger_can_be_switched_off() -> None:
    state = healthy(t=0.0)
    state.q[KNEE] = 10.0
    state.temperature[:] = 200.0
    state.motor_error[:] = 1
    state.joint_fault[:] = JointFault.DISCONNECTED
    state.healthy = False
    state.imu_quat[:] = [0.0, 1.0, 0.0, 0.0]
    state.dq[0] = np.nan
    off = {f"{t.value}_enabled": False for t in TRIGGERS}
    raw = np.full((1, 4), 1e6, np.float32)
    assert layer(**off).check(state, None, raw, now=50.0, base_height=0.0).ok
    verdict = layer().check(state, None, raw, now=50.0, base_height=0.0)
    assert set(verdict.fired_triggers()) == set(STATE_TRIGGERS)  # the loop triggers: tests/deploy/test_monitors.py


def test_the_most_severe_trigger_is_reported_and_all_are_marked() -> None:
    state = healthy()
    state.temperature[0] = 95.0  # DAMP
    state.motor_error[1] = 4  # ESTOP by config
    verdict = layer(motor_error_action="estop").check(state, now=100.0)
    assert verdict.trigger is Trigger.MOTOR_ERROR and verdict.action is SafetyAction.ESTOP
    assert verdict.fired_triggers() == (Trigger.MOTOR_ERROR, Trigger.TEMPERATURE)
    assert verdict.as_dict()["fired"] == ["motor_error", "temperature"]
    verdict = layer().check(state, now=100.0)  # both DAMP: the first in evaluation order
    assert verdict.trigger is Trigger.MOTOR_ERROR


def test_a_trip_is_logged_once_and_latched_until_reset(caplog: pytest.LogCaptureFixture) -> None:
    safety = layer()
    state = healthy()
    state.temperature[0] = 99.0
    with caplog.at_level(logging.WARNING, logger="g1stack.deploy.safety"):
        for k in range(5):
            state.seq = k + 1
            safety.check(state, now=100.0)
    assert len(caplog.records) == 1 and "temperature" in caplog.records[0].getMessage()
    first = safety.first_trip
    assert first is not None and first.trigger is Trigger.TEMPERATURE
    state.temperature[0] = 20.0
    state.seq = 10
    assert safety.check(state, now=100.0).ok
    assert safety.first_trip is first  # latched
    safety.reset(state)
    assert safety.first_trip is None


def test_check_allocates_nothing_in_the_ok_path() -> None:
    safety = layer()
    state = healthy()
    obs, raw = np.zeros((1, 93), np.float32), np.zeros((1, 4), np.float32)
    for k in range(1000):  # fills CPython's free lists and the layer's lazily sized buffers
        state.seq = k
        safety.check(state, obs, raw, now=100.0)
    tracemalloc.start()
    try:
        start, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for k in range(1000):
            state.seq = 2000 + k
            assert safety.check(state, obs, raw, now=100.0).ok
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert current - start < 512 and peak - start < 4096


# -- filter: hand-worked numbers -------------------------------------------------------------------------------------


def test_targets_are_clamped_to_the_soft_limits() -> None:
    # Shoulder pitch: hard [−3.0892, 2.6704] → centre −0.2094, half 2.8798; soft = −0.2094 ± 0.9·2.8798
    # = [−2.80122, 2.38242] rad.
    safety = layer(rate_limit_enabled=False, torque_cap_enabled=False)
    state = healthy()
    out = safety.filter(command([0.0, 0.0, 3.0, 0.0]), state)
    assert out.q[SHOULDER] == pytest.approx(2.38242, abs=1e-12)
    out = safety.filter(command([0.0, 0.0, -3.0, 0.0]), state)
    assert out.q[SHOULDER] == pytest.approx(-2.80122, abs=1e-12)
    unclamped = layer(soft_limit_enabled=False, rate_limit_enabled=False, torque_cap_enabled=False)
    assert unclamped.filter(command([0.0, 0.0, 3.0, 0.0]), state).q[SHOULDER] == 2.6704  # the hard limit


def test_targets_move_at_most_max_target_rate_per_tick() -> None:
    # Knee at 0.5 rad when armed, r = 0.5 rad/tick: 1.2 → 1.0, then 1.2 (within reach), then −0.5 → 0.7.
    safety = layer(max_target_rate=0.5, torque_cap_enabled=False)
    state = healthy()
    state.q[KNEE] = 0.5
    safety.reset(state)
    steps = [1.2, 1.2, -0.5]
    got = [float(safety.filter(command([q, 0.0, 0.0, 0.0]), state).q[KNEE]) for q in steps]
    assert got == pytest.approx([1.0, 1.2, 0.7], abs=1e-12)


def test_torque_cap_moves_the_target_towards_the_measured_position() -> None:
    # Shoulder pitch, cap = 25 N·m, q = 0, target 2.0 rad, kp = 20 N·m/rad.
    safety = layer(rate_limit_enabled=False)
    state = healthy()
    state.q[SHOULDER] = 0.0

    # Position only: P = 20·2 = 40 > 25 → q* = q + 25/20 = 1.25 rad.
    out = safety.filter(command([0.669, 0.0, 2.0, 0.0], kp=[0, 0, 20.0, 0]), state)
    assert out.q[SHOULDER] == pytest.approx(1.25, abs=1e-12) and out.kp[SHOULDER] == 20.0

    # Moving at dq = −10 rad/s with kd = 1: D = 1·(0 − (−10)) = +10 N·m, so P ≤ 25 − 10 = 15 → q* = 15/20 = 0.75 rad.
    state.dq[SHOULDER] = -10.0
    out = safety.filter(command([0.669, 0.0, 2.0, 0.0], kp=[0, 0, 20.0, 0], kd=[0, 0, 1.0, 0]), state)
    assert out.q[SHOULDER] == pytest.approx(0.75, abs=1e-12) and out.kd[SHOULDER] == 1.0

    # Plus τ = 20 N·m feed-forward: |D + τ| = 30 > 25 → τ = 25 − 10 = 15; then P ≤ 0 → q* = q = 0.
    out = safety.filter(command([0.669, 0.0, 2.0, 0.0], kp=[0, 0, 20.0, 0], kd=[0, 0, 1.0, 0], tau=[0, 0, 20.0, 0]),
                        state)  # fmt: skip
    assert out.tau[SHOULDER] == pytest.approx(15.0, abs=1e-12)
    assert out.q[SHOULDER] == pytest.approx(0.0, abs=1e-12)
    assert abs(torque_estimate(out, state)[SHOULDER]) == pytest.approx(25.0, abs=1e-9)


def test_torque_cap_scales_damping_that_alone_exceeds_the_cap() -> None:
    # Wrist pitch, cap = 5 N·m, dq = 10 rad/s, kd = 1: D = −10 N·m → kd = 1·5/10 = 0.5 (the motor saturates there).
    safety = layer(rate_limit_enabled=False)
    state = healthy()
    state.dq[WRIST] = 10.0
    out = safety.filter(command([0.669, 0.0, 0.0, 0.0], kd=[0, 0, 0, 1.0]), state)
    assert out.kd[WRIST] == pytest.approx(0.5, abs=1e-12)
    assert torque_estimate(out, state)[WRIST] == pytest.approx(-5.0, abs=1e-12)


def test_torque_cap_lowers_kp_when_the_soft_limit_stops_the_target() -> None:
    # Shoulder pitch pushed to q = 2.66 rad, beyond its soft upper limit 2.38242; kp = 200. The target is clamped
    # to 2.38242 (e = −0.27758 rad, P = −55.5 N·m); moving it towards q would leave the soft range, so
    # kp = 25 / 0.27758 = 90.064 N·m/rad instead.
    safety = layer(rate_limit_enabled=False)
    state = healthy()
    state.q[SHOULDER] = 2.66
    out = safety.filter(command([0.669, 0.0, 2.66, 0.0], kp=[0, 0, 200.0, 0]), state)
    assert out.q[SHOULDER] == pytest.approx(2.38242, abs=1e-12)
    assert out.kp[SHOULDER] == pytest.approx(25.0 / (2.66 - 2.38242), rel=1e-12)
    assert torque_estimate(out, state)[SHOULDER] == pytest.approx(-25.0, rel=1e-12)


def test_non_finite_fields_and_unusable_states_are_replaced() -> None:
    safety = layer(damping_kd=2.0)
    state = healthy()
    safety.reset(state)
    held = state.q.copy()
    out = safety.filter(
        command([np.nan, 0.0, 0.2, 0.0], dq=[np.nan, 0, 0, 0], kp=[np.nan, 20, 20, 20], kd=[np.inf, 1, 1, 1],
                tau=[-np.inf, 0, 0, 0]), state,
    )  # fmt: skip
    assert out.q[KNEE] == held[KNEE] and out.dq[KNEE] == 0.0  # the previous target, held
    assert out.kp[KNEE] == 0.0 and out.kd[KNEE] == 2.0 and out.tau[KNEE] == 0.0
    assert out.kp[SHOULDER] == 20.0  # other joints untouched
    assert safety.filter_stats["sanitized"] == 1

    state.q[WRIST] = np.nan  # the wrist's encoder gives NaN: pure damping there
    out = safety.filter(command([0.669, 0.0, 0.2, 0.5], kp=20.0, kd=1.0, tau=1.0), state)
    assert (out.kp[WRIST], out.kd[WRIST], out.tau[WRIST], out.dq[WRIST]) == (0.0, 2.0, 0.0, 0.0)
    assert np.all(np.isfinite(out.q))
    assert out.kp[SHOULDER] == 20.0


def test_every_field_ends_within_the_hard_limits() -> None:
    safety = layer()
    state = healthy()
    out = safety.filter(command([9.0, 9.0, 9.0, 9.0], dq=1e9, kp=1e9, kd=-5.0, tau=-1e9), state)
    assert np.all(out.dq == LIMITS.velocity)
    assert np.all(out.kd == 0.0)
    assert np.all(np.abs(torque_estimate(out, state)) <= LIMITS.effort * (1 + 1e-12))
    assert np.all(out.kp <= LIMITS.kp_max)


def test_the_damping_command() -> None:
    cmd = layer(damping_kd=3.0).damping_command()
    assert cmd.joint_names == JOINTS
    assert not np.any(cmd.kp) and not np.any(cmd.dq) and not np.any(cmd.tau)
    assert np.all(cmd.kd == 3.0)
    assert np.all((cmd.q >= LIMITS.lower) & (cmd.q <= LIMITS.upper))
    assert np.all(layer(damping_kd=500.0).damping_command().kd == LIMITS.kd_max)


def test_filter_allocates_nothing_in_the_ok_path() -> None:
    safety = layer()
    state = healthy()
    cmd = command(state.q, kp=G1.kp[[G1.joint_index(n) for n in JOINTS]])
    for _ in range(1000):
        safety.filter(cmd, state)
    tracemalloc.start()
    try:
        start, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(1000):
            safety.filter(cmd, state)
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert current - start < 512 and peak - start < 4096


# -- the property: nothing beyond the limits ever leaves ------------------------------------------------------------

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


def _values(typical: st.SearchStrategy[float]) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, len(JOINTS), elements=st.one_of(typical, typical, ANY_FLOAT))


TICK = st.tuples(
    _values(st.floats(-4.0, 4.0)),  # q*
    _values(st.floats(-60.0, 60.0)),  # dq*
    _values(st.floats(-10.0, 600.0)),  # kp
    _values(st.floats(-1.0, 60.0)),  # kd
    _values(st.floats(-200.0, 200.0)),  # tau
    _values(st.floats(-4.0, 4.0)),  # measured q
    _values(st.floats(-80.0, 80.0)),  # measured dq
)


@pytest.mark.filterwarnings("error::RuntimeWarning")  # a numpy warning in the tick would be I/O
@settings(max_examples=examples(400), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    ticks=st.lists(TICK, min_size=1, max_size=4),
    rate=st.booleans(),
    max_rate=st.floats(0.01, 1.0),
    soft=st.floats(0.5, 1.0),
    cap_factor=st.floats(0.2, 1.0),
)
def test_no_command_ever_leaves_beyond_the_limits(
    ticks: list[tuple[np.ndarray, ...]], rate: bool, max_rate: float, soft: float, cap_factor: float
) -> None:
    safety = layer(rate_limit_enabled=rate, max_target_rate=max_rate, soft_limit_factor=soft,
                   torque_cap_factor=cap_factor)  # fmt: skip
    centre, half = 0.5 * (LIMITS.upper + LIMITS.lower), 0.5 * (LIMITS.upper - LIMITS.lower)
    soft_lo, soft_hi = centre - soft * half, centre + soft * half
    cap = cap_factor * LIMITS.effort
    state = healthy()
    previous = None
    for q_t, dq_t, kp, kd, tau, q, dq in ticks:
        cmd = JointCommand(JOINTS, q_t, dq_t, kp, kd, tau)
        state.q[:], state.dq[:] = q, dq
        out = safety.filter(cmd, state)
        for field in ("q", "dq", "kp", "kd", "tau"):
            assert np.all(np.isfinite(getattr(out, field))), field
        assert np.all((out.q >= soft_lo - 1e-12) & (out.q <= soft_hi + 1e-12))
        assert np.all((out.q >= LIMITS.lower) & (out.q <= LIMITS.upper))
        assert np.all(np.abs(out.dq) <= LIMITS.velocity)
        assert np.all((out.kp >= 0.0) & (out.kp <= LIMITS.kp_max))
        assert np.all((out.kd >= 0.0) & (out.kd <= LIMITS.kd_max))
        assert np.all(np.abs(out.tau) <= np.minimum(cap, LIMITS.effort))
        usable = np.isfinite(q) & np.isfinite(dq) & (np.abs(q) < STATE_Q_BOUND) & (np.abs(dq) < STATE_DQ_BOUND)
        tau_hat = torque_estimate(out, state)
        assert np.all(np.abs(tau_hat[usable]) <= cap[usable] * (1 + 1e-9) + 1e-9), tau_hat
        assert np.all(out.kp[~usable] == 0.0) and np.all(out.tau[~usable] == 0.0)
        if rate and previous is not None:
            assert np.all(np.abs(out.q - previous) <= max_rate + 1e-12)
        previous = out.q.copy()


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=examples(150), deadline=None)
@given(
    q=_values(st.floats(-4.0, 4.0)),
    dq=_values(st.floats(-80.0, 80.0)),
    quat=hnp.arrays(np.float64, 4, elements=ANY_FLOAT),
    gyro=hnp.arrays(np.float64, 3, elements=ANY_FLOAT),
    temperature=_values(st.floats(0.0, 150.0)),
    faults=hnp.arrays(np.uint8, len(JOINTS), elements=st.integers(0, 7)),
    errors=hnp.arrays(np.uint32, len(JOINTS), elements=st.integers(0, 2**32 - 1)),
    raw=hnp.arrays(np.float32, (1, len(JOINTS)), elements=st.floats(width=32, allow_nan=True, allow_infinity=True)),
    timestamp=ANY_FLOAT,
    healthy_read=st.booleans(),
)
def test_check_never_raises_or_warns_on_any_state(
    q: np.ndarray, dq: np.ndarray, quat: np.ndarray, gyro: np.ndarray, temperature: np.ndarray, faults: np.ndarray,
    errors: np.ndarray, raw: np.ndarray, timestamp: float, healthy_read: bool,
) -> None:  # fmt: skip
    state = healthy()
    state.q[:], state.dq[:], state.imu_quat[:], state.imu_gyro[:] = q, dq, quat, gyro
    state.temperature[:], state.joint_fault[:], state.motor_error[:] = temperature, faults, errors
    state.timestamp, state.healthy = timestamp, healthy_read
    verdict = layer().check(state, raw, raw, now=100.0, base_height=0.5)
    assert verdict.ok == (not verdict.fired.any())
    assert verdict.ok or verdict.action in (SafetyAction.DAMP, SafetyAction.ESTOP)


# -- faults end to end: policy → runtime → safety ------------------------------------------------------------------


@pytest.fixture
def g1_safety() -> SafetyLayer:
    return SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(G1), G1)


def _g1_state() -> RobotState:
    state = healthy(G1.joint_names)
    state.timestamp = 0.0
    return state


def _fault_policy(tmp_path: Path, value: float) -> PolicyRuntime:
    spec = standing_policy_spec(G1)
    weight = np.zeros((spec.obs.dim, 29))
    path = write_linear_policy(spec, tmp_path / "fault.onnx", weight, bias=np.full(29, value))
    return PolicyRuntime.load(
        path, backend_joint_names=G1.joint_names, backend_provides=IMU_BACKEND, robot=G1, control_dt=0.02
    )


def test_a_nan_policy_ends_in_damp(tmp_path: Path, g1_safety: SafetyLayer) -> None:
    runtime = _fault_policy(tmp_path, np.nan)
    state = _g1_state()
    runtime.step(state)
    verdict = g1_safety.check(state, runtime.obs, runtime.raw_action, now=0.0)
    assert verdict.trigger is Trigger.NONFINITE and verdict.action is SafetyAction.DAMP
    assert not runtime.action_finite


def test_a_policy_with_huge_actions_ends_in_damp_and_its_command_is_bounded(
    tmp_path: Path, g1_safety: SafetyLayer
) -> None:
    runtime = _fault_policy(tmp_path, 1e6)
    state = _g1_state()
    g1_safety.reset(state)
    cmd = runtime.step(state)
    verdict = g1_safety.check(state, runtime.obs, runtime.raw_action, now=0.0)
    assert verdict.trigger is Trigger.ACTION_LIMIT and verdict.action is SafetyAction.DAMP
    out = g1_safety.filter(cmd, state)  # even if the caller ignored the verdict
    assert np.all(out.q <= g1_safety.soft_upper)
    assert np.all(np.abs(out.q - state.q) <= g1_safety.config.max_target_rate + 1e-12)
    assert np.all(np.abs(torque_estimate(out, state)) <= G1.effort * (1 + 1e-9))


def test_the_standing_policy_passes_the_safety_layer_untouched(tmp_path: Path, g1_safety: SafetyLayer) -> None:
    path = tmp_path / "standing.onnx"
    build_standing_policy(G1, path)
    runtime = PolicyRuntime.load(
        path, backend_joint_names=G1.joint_names, backend_provides=IMU_BACKEND, robot=G1, control_dt=0.02
    )
    state = _g1_state()
    g1_safety.reset(state)
    cmd = runtime.step(state)
    assert g1_safety.check(state, runtime.obs, runtime.raw_action, now=0.0).ok
    out = g1_safety.filter(cmd, state)
    for field in ("q", "dq", "kp", "kd", "tau"):
        assert np.array_equal(getattr(out, field), getattr(cmd, field)), field
    assert g1_safety.filter_stats == {"torque_capped": 0, "sanitized": 0}


# -- issue 16: detection, all 29 joints, the compiled RUN path ------------------------------------------------------

FULL = JointLimits.from_robot_spec(G1)
FAULTS = ("nonfinite", "stale", "bus", "motor_error", "temperature", "joint_limit", "fall", "action_limit")


def _g1_healthy() -> RobotState:
    state = healthy(G1.joint_names)
    state.timestamp = 100.0
    return state


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=examples(300), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    fault=st.sampled_from(FAULTS),
    joint=st.integers(0, 28),
    beyond=st.floats(0.0, 1e3),
    noise=hnp.arrays(np.float64, 29, elements=st.floats(-0.05, 0.05)),
    bits=st.integers(1, 2**32 - 1),
    use_compiled=st.booleans(),
)
def test_every_state_outside_the_limits_fires_the_matching_trigger(
    fault: str, joint: int, beyond: float, noise: np.ndarray, bits: int, use_compiled: bool
) -> None:
    """Detection, not only "no crash": the all-triggers-off mutant (or any one trigger's) fails this property."""
    safety = SafetyLayer(SafetyConfig(), FULL, G1)
    c = safety.config
    state = _g1_healthy()
    state.q[:] = np.clip(state.q + noise, FULL.lower, FULL.upper)  # healthy elsewhere, anywhere in range
    raw = np.zeros((1, 29), np.float32)
    now, base_height = 100.0, 0.7
    if fault == "nonfinite":
        state.dq[joint] = [np.nan, np.inf, -np.inf][int(beyond) % 3]
    elif fault == "stale":
        now = state.timestamp + (c.stale_max_age_ms + beyond) * 1e-3 + 1e-9  # (1 ns: float rounding of s → ms)
    elif fault == "bus":
        state.joint_fault[joint] = JointFault.DISCONNECTED
    elif fault == "motor_error":
        state.motor_error[joint] = bits
    elif fault == "temperature":
        state.temperature[joint] = c.max_temperature_c + beyond
    elif fault == "joint_limit":
        margin = c.joint_limit_margin + beyond
        state.q[joint] = FULL.upper[joint] + margin if joint % 2 else FULL.lower[joint] - margin
    elif fault == "fall":
        tilt = min(c.fall_max_tilt + 1e-7 + beyond / 1e3 * (math.pi - c.fall_max_tilt), math.pi)  # 1e-7: acos
        state.imu_quat[:] = [math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0]
    else:
        raw[0, joint] = np.float32(c.max_abs_action + beyond) * (1 if joint % 2 else -1)
    if use_compiled:
        verdict = safety.check(state, raw, raw, now=now)  # the compiled screen (kernels.safety_screen)
    else:
        verdict = safety.check(state, raw, raw, now=now, base_height=base_height)
    assert not verdict.ok, (fault, verdict)
    assert Trigger(fault) in verdict.fired_triggers(), (fault, verdict)
    assert verdict.action is SafetyAction.DAMP and verdict.reason


def _g1_values(typical: st.SearchStrategy[float]) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, 29, elements=st.one_of(typical, typical, typical, ANY_FLOAT))


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=examples(200), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    q_t=_g1_values(st.floats(-4.0, 4.0)),
    dq_t=_g1_values(st.floats(-60.0, 60.0)),
    kp=_g1_values(st.floats(-10.0, 600.0)),
    kd=_g1_values(st.floats(-1.0, 60.0)),
    tau=_g1_values(st.floats(-200.0, 200.0)),
    q=hnp.arrays(np.float64, 29, elements=st.floats(-3.0, 3.0)),
    dq=hnp.arrays(np.float64, 29, elements=st.floats(-30.0, 30.0)),
)
def test_no_command_leaves_beyond_the_limits_on_all_29_joints_and_the_compiled_run_path(
    q_t: np.ndarray, dq_t: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray, q: np.ndarray, dq: np.ndarray
) -> None:
    from g1stack.deploy.loop import PackedState

    safety = SafetyLayer(SafetyConfig(), FULL, G1)
    names = G1.joint_names
    packed = PackedState(names, has_imu=True)
    state = packed.state
    state.q[:] = np.clip(q, FULL.lower, FULL.upper)  # measured: inside the range (else the joint-limit trigger)
    state.dq[:], state.healthy, state.timestamp = dq, True, 100.0
    block = np.zeros((5, 29))
    cmd = JointCommand(names, *block)
    obs, raw = np.zeros((1, 3), np.float32), np.zeros((1, 29), np.float32)
    cap = safety.torque_cap
    for seq in (1, 2, 3):  # the first tick accepts obs/action for the compiled screen; later ones use the fused call
        block[...] = (q_t, dq_t, kp, kd, tau)
        state.seq = seq
        verdict = safety.check_and_filter(state, obs, raw, cmd, now=100.0, packed=packed.buffer)
        assert verdict.ok, verdict
        out = safety.filtered
        for field in ("q", "dq", "kp", "kd", "tau"):
            assert np.all(np.isfinite(getattr(out, field))), field
        assert np.all((out.q >= safety.soft_lower - 1e-12) & (out.q <= safety.soft_upper + 1e-12))
        assert np.all(np.abs(out.dq) <= FULL.velocity)
        assert np.all((out.kp >= 0.0) & (out.kp <= FULL.kp_max))
        assert np.all((out.kd >= 0.0) & (out.kd <= FULL.kd_max))
        assert np.all(np.abs(out.tau) <= cap)
        tau_hat = torque_estimate(out, state)
        assert np.all(np.abs(tau_hat) <= cap * (1 + 1e-9) + 1e-9), tau_hat
