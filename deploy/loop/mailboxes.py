"""The mailboxes between the two threads: the latest state (writer → tick) and the latest command (tick → writer).

Each copies under a lock into preallocated arrays (no allocation); ``copy_state`` and ``copy_command`` are the
field-by-field copies they and the writer use.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from g1stack.deploy.loop.packed import CommandRows, PackedState
from g1stack.deploy.telemetry import CommandKind
from g1stack.hw_drivers.types import JointCommand, RobotState


def copy_state(dst: RobotState, src: RobotState) -> None:
    """``dst.copy_from(src)`` spelled out: a third of the cost of its getattr loop (the tick does this every period)."""
    copyto = np.copyto
    copyto(dst.q, src.q)
    copyto(dst.dq, src.dq)
    copyto(dst.tau_est, src.tau_est)
    copyto(dst.temperature, src.temperature)
    copyto(dst.motor_error, src.motor_error)
    copyto(dst.joint_fault, src.joint_fault)
    copyto(dst.joint_stamp, src.joint_stamp)
    copyto(dst.imu_quat, src.imu_quat)
    copyto(dst.imu_gyro, src.imu_gyro)
    copyto(dst.imu_accel, src.imu_accel)
    copyto(dst.wireless_remote, src.wireless_remote)
    dst.has_imu, dst.timestamp, dst.seq = src.has_imu, src.timestamp, src.seq
    dst.device_tick, dst.healthy = src.device_tick, src.healthy


def copy_command(dst: JointCommand, src: JointCommand) -> None:
    """``dst.copy_from(src)`` spelled out."""
    copyto = np.copyto
    copyto(dst.q, src.q)
    copyto(dst.dq, src.dq)
    copyto(dst.kp, src.kp)
    copyto(dst.kd, src.kd)
    copyto(dst.tau, src.tau)


class StateMailbox:
    """The latest RobotState, from the writer (I/O) thread to the policy thread. Copies under a lock, no allocation.

    ``timestamp`` of a published state is the time of its *data*: a faulted read that brought nothing new keeps the
    time of the last fresh data, so the safety layer's age check sees how old the numbers really are.
    """

    def __init__(self, joint_names: tuple[str, ...], *, has_imu: bool) -> None:
        self._packed = PackedState(joint_names, has_imu=has_imu)
        self._state = self._packed.state
        self._reader: PackedState | None = None
        self.read_packed = False
        """True when the latest ``read_into`` filled ``reader_state()``'s PackedState (intact) in one copy."""
        self._lock = threading.Lock()
        self.version = 0
        """Number of states published."""
        self.fresh = threading.Event()
        """Set once a state with fresh data was published."""

    def publish(self, state: RobotState, data_time: float) -> None:
        with self._lock:
            copy_state(self._state, state)
            self._state.timestamp = data_time
            self.version += 1
        if state.healthy and not self.fresh.is_set():
            self.fresh.set()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._state.joint_names

    @property
    def reader(self) -> PackedState | None:
        """The PackedState ``reader_state`` made (None before)."""
        return self._reader

    def reader_state(self, *, has_imu: bool) -> RobotState:
        """A state for the reader (the policy tick) that ``read_into`` fills with one copy: a PackedState's."""
        self._reader = PackedState(self._state.joint_names, has_imu=has_imu)
        return self._reader.state

    def read_into(self, out: RobotState) -> int:
        """Copy the latest state into ``out``; returns ``version`` (0: nothing published yet, ``out`` untouched)."""
        reader = self._reader
        with self._lock:
            if self.version:
                src = self._state
                if reader is not None and out is reader.state and reader.intact():
                    reader.buffer[...] = self._packed.buffer  # every array in one copy
                    out.has_imu, out.timestamp, out.seq = src.has_imu, src.timestamp, src.seq
                    out.device_tick, out.healthy = src.device_tick, src.healthy
                    self.read_packed = True
                else:
                    copy_state(out, src)
                    self.read_packed = False
            return self.version


class CommandMailbox:
    """The latest command from the policy loop to the writer, with its kind, policy tick and publication time."""

    def __init__(self, joint_names: tuple[str, ...]) -> None:
        self._block = np.zeros((5, len(joint_names)))
        self._cmd = JointCommand(tuple(joint_names), *self._block)
        self._rows = CommandRows(self._block.shape)
        self._lock = threading.Lock()
        self.kind = CommandKind.NONE
        self.tick = -1
        self.published_at = -math.inf
        """time.monotonic() of the latest publication, s."""

    def publish(self, cmd: JointCommand, kind: CommandKind, tick: int, now: float) -> None:
        block = self._rows(cmd)
        with self._lock:
            if block is not None:
                self._block[...] = block  # the safety filter's output: one copy
            else:
                copy_command(self._cmd, cmd)
            self.kind, self.tick, self.published_at = kind, tick, now

    def read_into(self, out: JointCommand) -> tuple[CommandKind, int, float]:
        with self._lock:
            copy_command(out, self._cmd)
            return self.kind, self.tick, self.published_at
