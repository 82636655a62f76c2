"""HardwareBackend: the lifecycle and the template read()/write() every backend inherits.

Lifecycle (ros2_control's, reduced)::

    UNCONFIGURED --configure()--> INACTIVE --activate()--> ACTIVE
          ^                          |  ^                    |
          |                          |  +---deactivate()-----+   (sends a damping command first)
          +------------- close() from any state -> CLOSED (idempotent; deactivates first if ACTIVE)

``read()`` is allowed once configured (INACTIVE or ACTIVE); ``write()`` only when ACTIVE. The context manager
configures and activates on entry and closes on exit, whatever happened inside.

The public methods are template methods: they own the checks, clamping, counters and fault bookkeeping, and
call the backend's protocol hooks (``_configure``, ``_activate``, ``_read``, ``_write``, ``_deactivate``,
``_close``). A protocol hook may raise anything; ``read`` and ``write`` catch it, count it in ``health``, mark
the state unhealthy and return — an exception never escapes into the control loop unannounced. Lifecycle
misuse (``write`` while inactive) raises LifecycleError: that is a programming error, not a bus fault.

Every command is clamped into the JointLimits before the protocol hook sees it, so no protocol encoder is ever
handed a value beyond the robot's limits; a command with NaN/Inf is replaced by a damping command.
"""

from __future__ import annotations

import abc
import enum
import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar

import numpy as np

from g1stack.contract.dataclass_io import Range, check_fields
from g1stack.hw_drivers.types import (
    BusHealth,
    HardwareError,
    JointCommand,
    JointFault,
    JointLimits,
    LifecycleError,
    RobotState,
)

if TYPE_CHECKING:
    from g1stack.hw_drivers.profile import BackendProfile


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    CLOSED = "closed"


@dataclass(frozen=True)
class BackendTiming:
    """Timing rules shared by every backend."""

    read_timeout_s: Annotated[float, Range(gt=0.0, unit="s")] = 0.005
    """How long read() waits for replies before marking the missing joints TIMEOUT, s."""
    stale_after_s: Annotated[float, Range(gt=0.0, unit="s")] = 0.05
    """A joint whose last good reply is older than this is STALE, s (25 cycles at 500 Hz)."""
    damping_kd: Annotated[float, Range(ge=0.0, unit="N·m·s/rad")] = 2.0
    """kd of the damping command sent on deactivate and instead of a rejected command, N·m·s/rad."""

    def __post_init__(self) -> None:
        check_fields(self, hardware_field_error, "timing")


def hardware_field_error(field: str, message: str) -> HardwareError:
    """The HardwareError of one field (``check_fields``'s error for the hardware layer): ``"field: message"``."""
    return HardwareError(f"{field}: {message}")


@dataclass(eq=False)
class WriteResult:
    """What write() did with one command (reused between calls; copy what you keep)."""

    sent: bool = False
    """The protocol layer accepted the command without raising."""
    rejected: bool = False
    """The command had NaN/Inf and a damping command was sent instead."""
    clamped: bool = False
    """At least one field was clamped to the limits."""
    clamped_joints: np.ndarray | None = None
    """Per joint: some field of this joint was clamped. Shape: (num_joints,), bool."""


class HardwareBackend(abc.ABC):
    """Base of every backend. Subclasses implement the protocol hooks only."""

    backend_name: ClassVar[str] = ""
    """Registry name ("sim", "can", …)."""
    provides: frozenset[str] = frozenset({"joint_pos", "joint_vel"})
    """What the backend measures, as g1stack.contract ObsInputs field names (deploy checks policies against it).
    A class sets its own; an instance may widen it from its configuration (sim's ``expose_base_lin_vel``)."""

    def __init__(self, limits: JointLimits, *, timing: BackendTiming | None = None, has_imu: bool = False) -> None:
        self.limits = limits
        self.timing = timing or BackendTiming()
        self.joint_names: tuple[str, ...] = limits.joint_names
        self.state = RobotState.allocate(self.joint_names, has_imu=has_imu)
        self.health = BusHealth()
        self.lifecycle = Lifecycle.UNCONFIGURED
        self.io_thread_priority: int | None = None
        """SCHED_FIFO priority (1–99) for a backend's own bus-reader thread, set by its owner before ``configure``
        (the deploy daemon: the writer's priority, so the reader the writer waits on is never below it); None:
        normal priority. See ``apply_io_thread_priority``."""
        self.io_thread_note = ""
        """What ``apply_io_thread_priority`` got (empty for backends without a reader thread)."""
        self._lock = threading.RLock()  # lifecycle transitions vs. read/write from another thread
        n = len(self.joint_names)
        self._cmd = JointCommand.zeros(self.joint_names)  # the clamped command handed to _write
        self._damping = JointCommand.damping(self.joint_names, self.timing.damping_kd)
        # kp = 0 makes q irrelevant to the motor, but it still goes on the wire: keep it inside every joint's range.
        np.clip(0.0, limits.lower, limits.upper, out=self._damping.q)
        self._result = WriteResult(clamped_joints=np.zeros(n, dtype=bool))
        self._zeros = np.zeros(n)  # x @ zeros is 0.0 for finite x and NaN if any element is NaN/Inf
        self._changed = np.zeros(n, dtype=bool)
        # Negated limits, computed once so the clamps in write() allocate nothing.
        self._neg_velocity = -limits.velocity
        self._neg_effort = -limits.effort

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> HardwareBackend:
        """Build the backend from a parsed profile (its ``options`` parsed with profile.parse_options)."""
        raise NotImplementedError(f"{cls.__name__} cannot be built from a profile")

    def buses(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        """The buses this backend drives: (label, joint names) per bus, in bus order (every joint on exactly one).

        Default: one bus carrying every joint, labelled with the backend's name. Multi-bus backends (serial ports,
        composite parts) list each; fault messages and ``g1stack bench hw`` name buses by these labels.
        """
        return ((self.backend_name or type(self).__name__, self.joint_names),)

    # -- protocol hooks ----------------------------------------------------------------------------------------

    def _configure(self) -> None:  # noqa: B027 (optional hook)
        """Open ports/sessions and check the devices answer (raise HardwareError with a clear message)."""

    def _activate(self) -> None:  # noqa: B027 (optional hook)
        """Enable motors (e.g. MIT enter-motor-mode, Dynamixel torque enable)."""

    @abc.abstractmethod
    def _read(self, state: RobotState) -> bool:
        """Fill ``state`` in place from the bus; return True if any fresh data arrived.

        For joints with a good reply: write q/dq/tau_est (and temperature, motor_error where the protocol has
        them), set ``state.joint_fault[i] = JointFault.OK`` and ``state.joint_stamp[i] = time.monotonic()``.
        For joints whose reply was missing or bad: leave their values, set the JointFault (TIMEOUT, CRC,
        MALFORMED, DISCONNECTED) and count the frame-level fault in ``self.health`` (timeouts, crc_errors,
        malformed_frames). The template then marks joints without a good reply for ``stale_after_s`` STALE and
        joints with motor error bits MOTOR_ERROR.
        """

    @abc.abstractmethod
    def _write(self, cmd: JointCommand) -> None:
        """Encode and send a command already clamped to the limits."""

    def _deactivate(self) -> None:  # noqa: B027 (optional hook)
        """Disable motors after the damping command has been sent."""

    def _close(self) -> None:  # noqa: B027 (optional hook)
        """Release ports, threads and sessions. Must not raise."""

    # -- lifecycle ---------------------------------------------------------------------------------------------

    def _require(self, *allowed: Lifecycle, action: str) -> None:
        if self.lifecycle not in allowed:
            wanted = " or ".join(s.value for s in allowed)
            raise LifecycleError(
                f"{self.backend_name or type(self).__name__}: cannot {action} while {self.lifecycle.value} "
                f"(needs {wanted})"
            )

    def configure(self) -> None:
        with self._lock:
            self._require(Lifecycle.UNCONFIGURED, action="configure")
            self._configure()
            self.lifecycle = Lifecycle.INACTIVE

    def activate(self) -> None:
        with self._lock:
            self._require(Lifecycle.INACTIVE, action="activate")
            self._activate()
            self.lifecycle = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """Send a damping command, disable the motors, and return to INACTIVE."""
        with self._lock:
            self._require(Lifecycle.ACTIVE, action="deactivate")
            try:
                self._send(self._damping)
            finally:
                try:
                    self._deactivate()
                finally:
                    self.lifecycle = Lifecycle.INACTIVE

    def close(self) -> None:
        """Deactivate if active, release everything; safe to call twice and from error paths."""
        with self._lock:
            if self.lifecycle is Lifecycle.CLOSED:
                return
            try:
                if self.lifecycle is Lifecycle.ACTIVE:
                    self.deactivate()
            except Exception as exc:
                self._fault(f"deactivate on close failed: {exc!r}")
            finally:
                try:
                    self._close()
                finally:
                    self.lifecycle = Lifecycle.CLOSED

    def __enter__(self) -> HardwareBackend:
        try:
            self.configure()
            self.activate()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def apply_io_thread_priority(self, label: str) -> None:
        """Call first thing in a backend's own reader thread: SCHED_FIFO ``io_thread_priority`` where permitted
        (the note in ``io_thread_note``: a refusal is reported, never raised)."""
        priority = self.io_thread_priority
        if priority is None:
            self.io_thread_note = f"{label}: normal priority"
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            self.io_thread_note = f"{label}: SCHED_FIFO priority {priority}"
        except (PermissionError, OSError, AttributeError) as exc:
            self.io_thread_note = f"{label}: SCHED_FIFO priority {priority} NOT permitted ({exc}): normal priority"
        logging.getLogger(__name__).info("%s", self.io_thread_note)

    # -- I/O ---------------------------------------------------------------------------------------------------

    def _fault(self, description: str) -> None:
        self.health.last_fault = description
        self.health.last_fault_time = time.monotonic()

    def read(self) -> RobotState:
        """Read the robot; never raises for bus faults (they are in ``state`` and ``health``).

        Returns the backend's own RobotState, updated in place.
        """
        self._require(Lifecycle.INACTIVE, Lifecycle.ACTIVE, action="read")
        state, health = self.state, self.health
        health.reads += 1
        try:
            fresh = bool(self._read(state))
        except Exception as exc:
            health.backend_errors += 1
            self._fault(f"read failed: {exc!r}")
            state.joint_fault[state.joint_fault == JointFault.OK] = JointFault.DISCONNECTED
            fresh = False
        now = time.monotonic()
        state.timestamp = now
        # A joint without a good reply for stale_after_s is STALE (unless a more specific fault is set).
        stale = (now - state.joint_stamp) > self.timing.stale_after_s
        state.joint_fault[stale & (state.joint_fault == JointFault.OK)] = JointFault.STALE
        erroring = state.motor_error != 0
        if erroring.any():
            health.motor_errors += 1
            state.joint_fault[erroring & (state.joint_fault == JointFault.OK)] = JointFault.MOTOR_ERROR
        if fresh:
            state.seq += 1
            health.fresh_reads += 1
        else:
            health.stale_reads += 1
        state.healthy = fresh and not np.any(state.joint_fault)
        if not state.healthy and fresh:
            bad = [self.joint_names[i] for i in np.flatnonzero(state.joint_fault)][:4]
            faults = [JointFault(int(state.joint_fault[self.joint_names.index(n)])).name for n in bad]
            self._fault("joint faults: " + ", ".join(f"{n}={f}" for n, f in zip(bad, faults, strict=True)))
        return state

    def write(self, cmd: JointCommand) -> WriteResult:
        """Clamp ``cmd`` into the limits and send it. Raises LifecycleError unless ACTIVE.

        A command with NaN/Inf anywhere is rejected and a damping command is sent in its place. Returns the
        backend's WriteResult (reused between calls).
        """
        self._require(Lifecycle.ACTIVE, action="write")
        if cmd.joint_names != self.joint_names:
            raise HardwareError(
                f"{self.backend_name}: command is for joints {cmd.joint_names[:3]}…, backend drives "
                f"{self.joint_names[:3]}… (build commands with backend.joint_names)"
            )
        result, health = self._result, self.health
        clamped_joints = result.clamped_joints
        assert clamped_joints is not None  # allocated in __init__
        result.rejected = result.clamped = False
        clamped_joints[:] = False
        zeros = self._zeros
        with np.errstate(invalid="ignore"):  # Inf·0 is NaN by design here; no warning wanted
            checksum = cmd.q @ zeros + cmd.dq @ zeros + cmd.kp @ zeros + cmd.kd @ zeros + cmd.tau @ zeros
        if checksum != 0.0:  # NaN: some field holds NaN or ±Inf
            health.rejected_commands += 1
            self._fault("command with NaN/Inf rejected; damping sent instead")
            result.rejected = True
            result.sent = self._send(self._damping)
            return result
        limits, out, changed = self.limits, self._cmd, self._changed
        self._clamp_into(cmd.q, limits.lower, limits.upper, out.q)
        self._clamp_into(cmd.dq, self._neg_velocity, limits.velocity, out.dq)
        self._clamp_into(cmd.kp, self._zeros, limits.kp_max, out.kp)
        self._clamp_into(cmd.kd, self._zeros, limits.kd_max, out.kd)
        self._clamp_into(cmd.tau, self._neg_effort, limits.effort, out.tau)
        for src, dst in ((cmd.q, out.q), (cmd.dq, out.dq), (cmd.kp, out.kp), (cmd.kd, out.kd), (cmd.tau, out.tau)):
            np.not_equal(src, dst, out=changed)
            np.logical_or(clamped_joints, changed, out=clamped_joints)
        if clamped_joints.any():
            result.clamped = True
            health.clamped_commands += 1
        result.sent = self._send(out)
        return result

    @staticmethod
    def _clamp_into(src: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float, out: np.ndarray) -> None:
        np.clip(src, lo, hi, out=out)

    def _send(self, cmd: JointCommand) -> bool:
        try:
            self._write(cmd)
        except Exception as exc:
            self.health.backend_errors += 1
            self._fault(f"write failed: {exc!r}")
            return False
        self.health.writes += 1
        return True
