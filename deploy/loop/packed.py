"""Packed buffers: a RobotState whose arrays are views of one buffer, and a command's five rows as one block.

Both let the tick and the mailboxes copy a whole state or command in one memcpy instead of one per field.
"""

from __future__ import annotations

import numpy as np

from g1stack.deploy.safety import command_block
from g1stack.hw_drivers.types import JointCommand, RobotState


class PackedState:
    """A RobotState whose arrays are views of one buffer, so that copying it into another is one memcpy.

    float64 block: q n | dq n | imu_quat 4 | imu_gyro 3 | tau_est n | temperature n | joint_stamp n | imu_accel 3
    (``f64``, its first 2n + 7 values are the blackbox's state columns), then motor_error (u32 n), joint_fault
    (u8 n) and wireless_remote (u8 40). Initial values are ``RobotState.allocate``'s.
    """

    def __init__(self, joint_names: tuple[str, ...], *, has_imu: bool, buffer: np.ndarray | None = None) -> None:
        n = len(joint_names)
        m = 5 * n + 10
        size = self.nbytes(n)
        if buffer is None:
            buffer = np.zeros(size, dtype=np.uint8)
        elif buffer.dtype != np.uint8 or buffer.shape != (size,):
            raise ValueError(f"a PackedState buffer is ({size},) uint8, got {buffer.shape} {buffer.dtype}")
        self.buffer = buffer
        """Every array of the state (its own, or a view of shared memory: ``writer_process``). Shape:
        (8·(5n + 10) + 5n + 40,), uint8."""
        f = self.buffer[: 8 * m].view(np.float64)
        self.f64 = f
        """The float64 fields (layout above). Shape: (5n + 10,)."""
        self.state_columns = f[: 2 * n + 7]
        """q | dq | imu_quat | imu_gyro, the Blackbox.state_rows layout. Shape: (2n + 7,)."""
        o = 2 * n + 7
        u32 = self.buffer[8 * m : 8 * m + 4 * n].view(np.uint32)
        u8 = self.buffer[8 * m + 4 * n :]
        self.state = RobotState(
            joint_names=tuple(joint_names),
            q=f[:n],
            dq=f[n : 2 * n],
            imu_quat=f[2 * n : 2 * n + 4],
            imu_gyro=f[2 * n + 4 : o],
            tau_est=f[o : o + n],
            temperature=f[o + n : o + 2 * n],
            joint_stamp=f[o + 2 * n : o + 3 * n],
            imu_accel=f[o + 3 * n : o + 3 * n + 3],
            motor_error=u32,
            joint_fault=u8[:n],
            wireless_remote=u8[n:],
            has_imu=has_imu,
        )
        s = self.state
        s.imu_quat[0] = 1.0
        s.temperature.fill(np.nan)
        s.joint_stamp.fill(-np.inf)
        self._fields = self._current()

    @staticmethod
    def nbytes(num_joints: int) -> int:
        """Size of the buffer for ``num_joints`` joints, bytes (a multiple of 8 plus 5n + 40)."""
        return 8 * (5 * num_joints + 10) + 5 * num_joints + 40

    def _current(self) -> tuple[np.ndarray, ...]:
        s = self.state
        return (s.q, s.dq, s.tau_est, s.temperature, s.motor_error, s.joint_fault, s.joint_stamp, s.imu_quat,
                s.imu_gyro, s.imu_accel, s.wireless_remote)  # fmt: skip

    def intact(self) -> bool:
        """True while every field of ``state`` is still the view it was built with (nobody assigned a new array)."""
        s, f = self.state, self._fields
        return (
            s.q is f[0]
            and s.dq is f[1]
            and s.tau_est is f[2]
            and s.temperature is f[3]
            and s.motor_error is f[4]
            and s.joint_fault is f[5]
            and s.joint_stamp is f[6]
            and s.imu_quat is f[7]
            and s.imu_gyro is f[8]
            and s.imu_accel is f[9]
            and s.wireless_remote is f[10]
        )


class CommandRows:
    """The (5, n) float64 block whose rows are a command's q, dq, kp, kd, tau, or None (remembered by identity for
    the latest command object, so a tick pays five ``is`` tests). ``safety.command_block`` decides."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self._shape = shape
        self._known: tuple[tuple[np.ndarray, ...], np.ndarray | None] = ((), None)  # (fields, block), one reference

    def __call__(self, cmd: JointCommand) -> np.ndarray | None:
        f, block = self._known
        if f and cmd.q is f[0] and cmd.dq is f[1] and cmd.kp is f[2] and cmd.kd is f[3] and cmd.tau is f[4]:
            return block
        fields = (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
        block = command_block(fields, self._shape)
        self._known = (fields, block)
        return block
