"""The state machine: every transition allowed or refused with its reason, and the blends with hand-worked numbers."""

from __future__ import annotations

import numpy as np
import pytest

from g1stack.deploy.state_machine import Mode, StateMachine, TransitionRefused, smoothstep
from g1stack.hw_drivers.types import JointCommand

NAMES = ("a_joint", "b_joint")
DEFAULT = np.array([0.5, -0.2])
STAND_KP = np.array([100.0, 40.0])
STAND_KD = np.array([5.0, 2.0])


def machine(*, stand_s: float = 2.0, run_blend_s: float = 1.0, policy: bool = True) -> StateMachine:
    sm = StateMachine(NAMES, default_q=DEFAULT, stand_kp=STAND_KP, stand_kd=STAND_KD, damping_kd=2.0,
                      stand_s=stand_s, run_blend_s=run_blend_s)  # fmt: skip
    sm.policy_ready = policy
    return sm


def policy_command() -> JointCommand:
    cmd = JointCommand.zeros(NAMES)
    cmd.q[:], cmd.kp[:], cmd.kd[:], cmd.tau[:] = [0.6, -0.1], [80.0, 30.0], [4.0, 1.0], [1.0, 0.0]
    return cmd


def torque(cmd: JointCommand, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    return cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq) + cmd.tau


def to_run(sm: StateMachine, measured: np.ndarray) -> None:
    """DAMP at t=0, STAND at t=10 (2 s blend), RUN at t=12."""
    sm.request("damp", 0.0, measured)
    sm.command(0.0)
    sm.request("stand", 10.0, measured)
    sm.command(10.0)
    sm.command(12.0)
    sm.request("run", 12.0, measured)


def test_smoothstep_values() -> None:
    assert [smoothstep(a) for a in (-1.0, 0.0, 0.25, 0.5, 1.0, 2.0)] == [0.0, 0.0, 0.15625, 0.5, 1.0, 1.0]


def test_starts_passive_with_zero_torque() -> None:
    sm = machine()
    assert sm.mode is Mode.PASSIVE
    cmd = sm.command(0.0)
    for field in ("q", "dq", "kp", "kd", "tau"):
        assert np.all(getattr(cmd, field) == 0.0)


def test_damp_is_pure_damping() -> None:
    sm = machine()
    t = sm.request("damp", 1.0, np.zeros(2), cause="api", reason="test")
    assert (t.source, t.target, t.op, t.cause, t.reason) == (Mode.PASSIVE, Mode.DAMP, "damp", "api", "test")
    cmd = sm.command(1.0)
    assert np.all(cmd.kp == 0.0) and np.all(cmd.kd == 2.0) and np.all(cmd.tau == 0.0) and np.all(cmd.dq == 0.0)


def test_stand_blend_from_damp_hand_worked() -> None:
    # From DAMP the targets start at the measured pose (kp₀ = 0), the gains at the damping command (kp 0, kd 2).
    sm = machine()
    measured = np.array([0.1, 0.2])
    sm.request("damp", 0.0, measured)
    sm.command(0.0)
    sm.request("stand", 10.0, measured)
    # t = 10.5: α = 0.25, s = 0.25²·(3 − 0.5) = 0.15625
    cmd = sm.command(10.5)
    np.testing.assert_allclose(cmd.q, [0.1 + 0.15625 * 0.4, 0.2 - 0.15625 * 0.4])  # [0.1625, 0.1375]
    np.testing.assert_allclose(cmd.kp, [25.0, 10.0])
    np.testing.assert_allclose(cmd.kd, [2.75, 2.0])
    assert not sm.stand_complete(10.5)
    # t = 11: α = s = 0.5
    cmd = sm.command(11.0)
    np.testing.assert_allclose(cmd.q, [0.3, 0.0], atol=1e-15)
    np.testing.assert_allclose(cmd.kp, [50.0, 20.0])
    np.testing.assert_allclose(cmd.kd, [3.5, 2.0])
    # t = 12 and later: the default pose with the stand gains
    for t in (12.0, 30.0):
        cmd = sm.command(t)
        np.testing.assert_allclose(cmd.q, DEFAULT)
        np.testing.assert_allclose(cmd.kp, STAND_KP)
        np.testing.assert_allclose(cmd.kd, STAND_KD)
    assert sm.stand_complete(12.0)


def test_stand_is_torque_continuous_at_the_switch() -> None:
    sm = machine()
    q, dq = np.array([0.1, 0.2]), np.array([0.3, -0.4])
    sm.request("damp", 0.0, q)
    before = torque(sm.command(0.0).copy(), q, dq)
    sm.request("stand", 1.0, q)
    after = torque(sm.command(1.0), q, dq)
    np.testing.assert_allclose(after, before)  # −kd·dq on both sides


def test_stand_from_zero_duration_jumps() -> None:
    sm = machine(stand_s=0.0)
    sm.request("stand", 0.0, np.zeros(2))
    cmd = sm.command(0.0)
    np.testing.assert_allclose(cmd.q, DEFAULT)
    np.testing.assert_allclose(cmd.kp, STAND_KP)
    assert sm.stand_complete(0.0)


def test_run_blend_hand_worked() -> None:
    sm = machine()
    to_run(sm, np.array([0.1, 0.2]))
    policy = policy_command()
    # t = 12.25: β = 0.25, every field (1 − β)·stand + β·policy
    cmd = sm.command(12.25, policy)
    np.testing.assert_allclose(cmd.q, [0.525, -0.175])
    np.testing.assert_allclose(cmd.kp, [95.0, 37.5])
    np.testing.assert_allclose(cmd.kd, [4.75, 1.75])
    np.testing.assert_allclose(cmd.tau, [0.25, 0.0])
    # t = 13: the policy's command exactly
    cmd = sm.command(13.0, policy)
    for field in ("q", "dq", "kp", "kd", "tau"):
        np.testing.assert_array_equal(getattr(cmd, field), getattr(policy, field))
    assert sm.blend_progress(13.0) == 1.0


def test_run_needs_the_policy_command() -> None:
    sm = machine()
    to_run(sm, np.zeros(2))
    with pytest.raises(ValueError, match="policy"):
        sm.command(12.5)


def test_run_to_stand_starts_from_the_last_run_command() -> None:
    sm = machine()
    to_run(sm, np.array([0.1, 0.2]))
    policy = policy_command()
    last = sm.command(13.0, policy).copy()
    sm.request("stand", 13.0, np.array([0.55, -0.15]))
    cmd = sm.command(13.0)
    np.testing.assert_allclose(cmd.q, last.q)  # not the measured pose: kp₀ > 0
    np.testing.assert_allclose(cmd.kp, last.kp)
    np.testing.assert_allclose(cmd.tau, last.tau)
    # halfway (α = s = 0.5): q* = 0.6 + 0.5·(0.5 − 0.6), kp = 80 + 0.5·20, τ = 0.5
    cmd = sm.command(14.0)
    np.testing.assert_allclose(cmd.q, [0.55, -0.15])
    np.testing.assert_allclose(cmd.kp, [90.0, 35.0])
    np.testing.assert_allclose(cmd.tau, [0.5, 0.0])


def test_note_sent_makes_the_blend_start_from_what_left() -> None:
    sm = machine()
    to_run(sm, np.zeros(2))
    sm.command(13.0, policy_command())
    filtered = policy_command()
    filtered.q[:] = [0.4, -0.3]  # e.g. the safety filter moved it
    sm.note_sent(filtered)
    sm.request("stand", 13.0, np.zeros(2))
    np.testing.assert_allclose(sm.command(13.0).q, [0.4, -0.3])


@pytest.mark.parametrize(
    ("setup", "op", "match"),
    [
        ([], "run", "STAND first"),
        (["damp"], "run", "STAND first"),
        (["stand"], "passive", "DAMP first"),
        (["damp"], "reset", "only leaves ESTOP"),
        (["estop"], "stand", "ESTOP is latched"),
        (["estop"], "damp", "ESTOP is latched"),
        (["estop"], "stop", "ESTOP is latched"),
        (["estop"], "passive", "DAMP first"),
        ([], "fly", "unknown transition"),
    ],
)
def test_refusals_say_why(setup: list[str], op: str, match: str) -> None:
    sm = machine()
    for step in setup:
        sm.request(step, 0.0, np.zeros(2))
    mode = sm.mode
    with pytest.raises(TransitionRefused, match=match):
        sm.request(op, 0.0, np.zeros(2))
    assert sm.mode is mode


def test_run_refused_while_blending_and_without_policy() -> None:
    sm = machine()
    sm.request("stand", 0.0, np.zeros(2))
    with pytest.raises(TransitionRefused, match=r"still blending .*1\.50 s left"):
        sm.request("run", 0.5, np.zeros(2))
    sm.policy_ready = False
    with pytest.raises(TransitionRefused, match="no policy loaded"):
        sm.request("run", 5.0, np.zeros(2))
    sm.policy_ready = True
    assert sm.request("run", 5.0, np.zeros(2)).target is Mode.RUN


@pytest.mark.parametrize("mode", ["passive", "damp", "stand", "run"])
def test_estop_from_any_mode_latched_until_reset(mode: str) -> None:
    sm = machine(stand_s=0.0)
    if mode != "passive":
        sm.request("stand" if mode in ("stand", "run") else mode, 0.0, np.zeros(2))
    if mode == "run":
        sm.request("run", 0.0, np.zeros(2))
    assert sm.request("estop", 1.0, np.zeros(2)).target is Mode.ESTOP
    cmd = sm.command(1.0)
    assert np.all(cmd.kp == 0.0) and np.all(cmd.kd == 2.0)
    assert sm.request("estop", 2.0, np.zeros(2)) is None  # already there
    for op in ("stand", "run", "damp"):
        with pytest.raises(TransitionRefused):
            sm.request(op, 2.0, np.zeros(2))
    t = sm.request("reset", 3.0, np.zeros(2))
    assert (t.source, t.target) == (Mode.ESTOP, Mode.DAMP)


def test_repeated_requests_change_nothing() -> None:
    sm = machine()
    sm.request("stand", 0.0, np.zeros(2))
    assert sm.request("stand", 1.0, np.zeros(2)) is None
    assert sm.entered_at == 0.0  # the blend is not restarted
    assert sm.request("stop", 1.0, np.zeros(2)).target is Mode.DAMP
    assert sm.request("damp", 2.0, np.zeros(2)) is None
    assert sm.request("passive", 3.0, np.zeros(2)).target is Mode.PASSIVE


def test_force_goes_to_damp_or_estop_only() -> None:
    sm = machine(stand_s=0.0)
    sm.request("stand", 0.0, np.zeros(2))
    t = sm.force(Mode.DAMP, 1.0, op="damp", cause="safety", reason="fall")
    assert (t.source, t.target, t.cause, t.reason) == (Mode.STAND, Mode.DAMP, "safety", "fall")
    assert sm.force(Mode.DAMP, 1.0, op="damp", cause="safety") is None
    assert sm.force(Mode.ESTOP, 2.0, op="estop", cause="safety").target is Mode.ESTOP
    assert sm.force(Mode.DAMP, 3.0, op="damp", cause="watchdog") is None  # ESTOP stays
    with pytest.raises(ValueError, match="only goes to DAMP or ESTOP"):
        sm.force(Mode.RUN, 4.0, op="run", cause="x")


def test_command_allocates_nothing_it_keeps() -> None:
    sm = machine()
    to_run(sm, np.zeros(2))
    policy = policy_command()
    first = sm.command(12.5, policy)
    assert sm.command(12.6, policy) is first  # the machine's own buffer


def test_handed_over_says_when_run_passes_the_policy_command_through() -> None:
    sm = machine()
    measured = np.array([0.4, 0.0])
    assert not sm.handed_over(0.0)  # PASSIVE
    to_run(sm, measured)  # RUN entered at t = 12 with a 1 s hand-over
    cmd = policy_command()
    # β = (t − 12) / 1: 0.5 at 12.5 (blending, the machine's own buffer), exactly 1 at 13 (the policy's buffer).
    assert not sm.handed_over(12.5) and sm.command(12.5, cmd) is not cmd
    assert sm.handed_over(13.0) and sm.command(13.0, cmd) is cmd
    assert sm.handed_over(20.0) and not sm.handed_over(float("nan"))
    sm.request("stand", 20.0, measured)
    assert not sm.handed_over(30.0)
    instant = machine(run_blend_s=0.0)
    to_run(instant, measured)
    assert instant.handed_over(12.0) and instant.command(12.0, cmd) is cmd
