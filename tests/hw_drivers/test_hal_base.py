"""HardwareBackend template methods, on an in-memory backend: lifecycle, clamping, rejection, fault accounting."""

from __future__ import annotations

import numpy as np
import pytest

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend, Lifecycle
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, LifecycleError, RobotState

JOINTS = ("left_knee_joint", "left_wrist_pitch_joint")


class MemoryBackend(HardwareBackend):
    """Stores what it is sent; replies what the test puts in ``reply``."""

    backend_name = "memory"

    def __init__(self, **kwargs: object) -> None:
        limits = JointLimits.from_robot_spec(g1_robot_spec(), JOINTS, kp_max=100.0, kd_max=10.0)
        super().__init__(limits, timing=BackendTiming(stale_after_s=0.05, damping_kd=3.0))
        self.sent: list[JointCommand] = []
        self.calls: list[str] = []
        self.reply_ok = np.ones(2, dtype=bool)
        self.reply_q = np.array([0.5, -0.25])
        self.raise_on_read: Exception | None = None
        self.raise_on_write: Exception | None = None

    def _configure(self) -> None:
        self.calls.append("configure")

    def _activate(self) -> None:
        self.calls.append("activate")

    def _read(self, state: RobotState) -> bool:
        if self.raise_on_read is not None:
            raise self.raise_on_read
        import time

        ok = self.reply_ok
        state.q[ok] = self.reply_q[ok]
        state.joint_fault[ok] = JointFault.OK
        state.joint_fault[~ok] = JointFault.TIMEOUT
        state.joint_stamp[ok] = time.monotonic()
        return bool(ok.any())

    def _write(self, cmd: JointCommand) -> None:
        if self.raise_on_write is not None:
            raise self.raise_on_write
        self.sent.append(cmd.copy())

    def _deactivate(self) -> None:
        self.calls.append("deactivate")

    def _close(self) -> None:
        self.calls.append("close")


def _cmd(backend: HardwareBackend, q: float = 0.3, kp: float = 40.0, kd: float = 1.0, tau: float = 0.0) -> JointCommand:
    cmd = JointCommand.zeros(backend.joint_names)
    cmd.q[:], cmd.kp[:], cmd.kd[:], cmd.tau[:] = q, kp, kd, tau
    return cmd


def test_lifecycle_rules() -> None:
    b = MemoryBackend()
    with pytest.raises(LifecycleError, match="cannot read while unconfigured"):
        b.read()
    b.configure()
    with pytest.raises(LifecycleError, match=r"cannot write while inactive \(needs active\)"):
        b.write(_cmd(b))
    assert b.read().q.tolist() == [0.5, -0.25]  # reading while inactive is allowed
    with pytest.raises(LifecycleError, match="cannot configure while inactive"):
        b.configure()
    b.activate()
    b.write(_cmd(b))
    b.close()
    assert b.lifecycle is Lifecycle.CLOSED
    assert b.calls == ["configure", "activate", "deactivate", "close"]
    # Deactivation sent a damping command last: kp 0, dq 0, kd = timing.damping_kd.
    assert b.sent[-1].kp.tolist() == [0.0, 0.0]
    assert b.sent[-1].kd.tolist() == [3.0, 3.0]
    b.close()  # idempotent
    assert b.calls.count("close") == 1
    with pytest.raises(LifecycleError, match="cannot read while closed"):
        b.read()


def test_context_manager_closes_on_error() -> None:
    b = MemoryBackend()
    with pytest.raises(RuntimeError, match="boom"), b:
        assert b.lifecycle is Lifecycle.ACTIVE
        raise RuntimeError("boom")
    assert b.lifecycle is Lifecycle.CLOSED
    assert b.calls == ["configure", "activate", "deactivate", "close"]


def test_every_field_is_clamped_before_the_protocol_sees_it() -> None:
    robot = g1_robot_spec()
    with MemoryBackend() as b:
        cmd = _cmd(b, q=10.0, kp=1e4, kd=-1.0, tau=1e3)
        cmd.dq[:] = [-100.0, 100.0]
        result = b.write(cmd)
        sent = b.sent[-1]
    knee, wrist = robot.joint("left_knee_joint"), robot.joint("left_wrist_pitch_joint")
    assert sent.q.tolist() == [knee.upper, wrist.upper]
    assert sent.dq.tolist() == [-knee.velocity, wrist.velocity]
    assert sent.kp.tolist() == [100.0, 100.0]
    assert sent.kd.tolist() == [0.0, 0.0]
    assert sent.tau.tolist() == [knee.effort, wrist.effort]  # 139 and 5 N·m
    assert result.clamped and result.sent and not result.rejected
    assert result.clamped_joints.tolist() == [True, True]
    assert b.health.clamped_commands == 1
    assert cmd.q.tolist() == [10.0, 10.0]  # the caller's command is not modified


def test_in_range_command_passes_unchanged() -> None:
    with MemoryBackend() as b:
        cmd = _cmd(b, q=0.3)
        result = b.write(cmd)
        assert not result.clamped
        np.testing.assert_array_equal(b.sent[-1].q, cmd.q)
        assert b.health.clamped_commands == 0


@pytest.mark.parametrize("field", ["q", "dq", "kp", "kd", "tau"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_command_is_replaced_by_damping(field: str, bad: float) -> None:
    with MemoryBackend() as b:
        cmd = _cmd(b)
        getattr(cmd, field)[1] = bad
        result = b.write(cmd)
        sent = b.sent[-1]
        assert result.rejected and result.sent
        assert sent.kp.tolist() == [0.0, 0.0] and sent.kd.tolist() == [3.0, 3.0]
        assert np.all(np.isfinite(sent.q))
        assert b.health.rejected_commands == 1
        assert "NaN/Inf" in b.health.last_fault


def test_command_for_other_joints_is_refused() -> None:
    with MemoryBackend() as b, pytest.raises(HardwareError, match=r"build commands with backend\.joint_names"):
        b.write(JointCommand.zeros(("left_knee_joint",)))


def test_protocol_exceptions_never_escape_read_or_write() -> None:
    with MemoryBackend() as b:
        assert b.read().healthy
        b.raise_on_read = OSError("bus gone")
        state = b.read()
        assert not state.healthy
        assert state.joint_fault.tolist() == [JointFault.DISCONNECTED] * 2
        assert b.health.backend_errors == 1 and "bus gone" in b.health.last_fault
        b.raise_on_read = None
        b.raise_on_write = OSError("tx failed")
        assert b.write(_cmd(b)).sent is False
        assert b.health.backend_errors == 2
        b.raise_on_write = None
        assert b.read().healthy


def test_missing_replies_become_timeout_then_stale_and_seq_counts_fresh_reads() -> None:
    import time

    with MemoryBackend() as b:
        s = b.read()
        assert s.healthy and s.seq == 1
        b.reply_ok[:] = [True, False]
        s = b.read()
        assert not s.healthy
        assert s.joint_fault.tolist() == [JointFault.OK, JointFault.TIMEOUT]
        assert s.seq == 2  # the knee brought fresh data
        b.reply_ok[:] = False
        t0 = s.timestamp
        time.sleep(0.06)  # longer than stale_after_s = 0.05
        s = b.read()
        assert s.seq == 2 and s.timestamp > t0
        assert s.joint_fault.tolist() == [JointFault.TIMEOUT, JointFault.TIMEOUT]
        assert b.health.stale_reads == 1


def test_joint_without_replies_for_stale_after_s_is_stale() -> None:
    import time

    class SilentOnce(MemoryBackend):
        def _read(self, state: RobotState) -> bool:  # reports fresh data but never restamps joint 1
            state.joint_stamp[0] = time.monotonic()
            state.joint_fault[:] = JointFault.OK
            return True

    with SilentOnce() as b:
        b.state.joint_stamp[1] = time.monotonic()
        assert b.read().healthy
        time.sleep(0.06)
        s = b.read()
        assert s.joint_fault.tolist() == [JointFault.OK, JointFault.STALE]
        assert not s.healthy


def test_motor_error_bits_mark_the_joint() -> None:
    class Erroring(MemoryBackend):
        def _read(self, state: RobotState) -> bool:
            fresh = super()._read(state)
            state.motor_error[:] = [0, 0x4]
            return fresh

    with Erroring() as b:
        s = b.read()
        assert s.joint_fault.tolist() == [JointFault.OK, JointFault.MOTOR_ERROR]
        assert b.health.motor_errors == 1 and not s.healthy
