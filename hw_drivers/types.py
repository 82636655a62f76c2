"""What crosses the hardware abstraction: RobotState, JointCommand, health counters and joint limits.

Everything is named joints in SI units (rad, rad/s, N·m, °C, s). Arrays are preallocated once per backend and
filled in place every cycle, so the control tick never allocates. Shapes: per-joint arrays ``(num_joints,)``
in the backend's ``joint_names`` order.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from g1stack.contract.errors import G1StackError
from g1stack.contract.robot_spec import RobotSpec


class HardwareError(G1StackError):
    """A backend cannot be configured or used as asked (bad profile, missing port, lifecycle misuse)."""


class LifecycleError(HardwareError):
    """An operation was called in a lifecycle state that does not allow it (e.g. write before activate)."""


class BackendUnavailable(HardwareError):
    """A backend's optional dependency is not installed; the message names the extra to install."""


class JointFault(enum.IntEnum):
    """Why a joint's state is not trustworthy this cycle (``RobotState.joint_fault``)."""

    OK = 0
    TIMEOUT = 1
    """No reply from the motor within the backend's read timeout."""
    CRC = 2
    """The reply failed its checksum and was discarded."""
    STALE = 3
    """The reply is older than ``stale_after_s`` or its device tick did not advance."""
    MOTOR_ERROR = 4
    """The motor reports an error bit (``RobotState.motor_error``)."""
    MALFORMED = 5
    """The reply had a wrong length, header or field and was discarded."""
    DISCONNECTED = 6
    """The bus or device is gone (port closed, process died)."""
    OVER_TEMPERATURE = 7
    """The motor reports a temperature above the backend's limit."""


@dataclass(eq=False)
class RobotState:
    """The robot as one backend read saw it. Filled in place by ``HardwareBackend.read``."""

    joint_names: tuple[str, ...]
    q: np.ndarray
    """Joint positions, rad. Shape: (num_joints,)."""
    dq: np.ndarray
    """Joint velocities, rad/s. Shape: (num_joints,)."""
    tau_est: np.ndarray
    """Estimated joint torques, N·m (from motor current). Shape: (num_joints,)."""
    temperature: np.ndarray
    """Motor temperature, °C (NaN if the motor does not report one). Shape: (num_joints,)."""
    motor_error: np.ndarray
    """Error bits as the motor reports them, 0 = none; meaning is per protocol. Shape: (num_joints,), uint32."""
    joint_fault: np.ndarray
    """JointFault code per joint this cycle. Shape: (num_joints,), uint8."""
    joint_stamp: np.ndarray
    """Monotonic time of each joint's last good reply, s (−inf before the first). Shape: (num_joints,)."""
    imu_quat: np.ndarray
    """Base IMU orientation, quaternion (w, x, y, z), body → world. Shape: (4,)."""
    imu_gyro: np.ndarray
    """Base IMU angular velocity in the body frame, rad/s. Shape: (3,)."""
    imu_accel: np.ndarray
    """Base IMU specific force in the body frame, m/s² (≈ +9.81 z at rest). Shape: (3,)."""
    has_imu: bool = False
    """True when the backend provides the IMU fields (otherwise they hold identity / zeros)."""
    wireless_remote: np.ndarray = field(default_factory=lambda: np.zeros(40, dtype=np.uint8))
    """The G1 wireless remote bytes from LowState_ (zeros where the backend has no remote). Shape: (40,)."""
    timestamp: float = float("-inf")
    """time.monotonic() when this state was read, s."""
    seq: int = 0
    """Number of reads that brought fresh data (does not advance on a failed or stale read)."""
    device_tick: int = -1
    """The device's own clock, ms, where the protocol has one (LowState_.tick); −1 otherwise."""
    healthy: bool = False
    """True when this read brought fresh data and every joint is JointFault.OK."""

    @classmethod
    def allocate(cls, joint_names: tuple[str, ...], *, has_imu: bool = False) -> RobotState:
        n = len(joint_names)
        return cls(
            joint_names=tuple(joint_names),
            q=np.zeros(n),
            dq=np.zeros(n),
            tau_est=np.zeros(n),
            temperature=np.full(n, np.nan),
            motor_error=np.zeros(n, dtype=np.uint32),
            joint_fault=np.zeros(n, dtype=np.uint8),
            joint_stamp=np.full(n, -np.inf),
            imu_quat=np.array([1.0, 0.0, 0.0, 0.0]),
            imu_gyro=np.zeros(3),
            imu_accel=np.zeros(3),
            has_imu=has_imu,
        )

    def copy(self) -> RobotState:
        """A deep copy (for logs and tests; not for the control tick)."""
        out = RobotState.allocate(self.joint_names, has_imu=self.has_imu)
        out.copy_from(self)
        return out

    def copy_from(self, other: RobotState) -> None:
        """Copy every field of ``other`` (same joints) into this state, without allocating."""
        for name in ("q", "dq", "tau_est", "temperature", "motor_error", "joint_fault", "joint_stamp",
                     "imu_quat", "imu_gyro", "imu_accel", "wireless_remote"):  # fmt: skip
            np.copyto(getattr(self, name), getattr(other, name))
        self.has_imu, self.timestamp, self.seq = other.has_imu, other.timestamp, other.seq
        self.device_tick, self.healthy = other.device_tick, other.healthy


@dataclass(eq=False)
class JointCommand:
    """Per-joint motor command: τ = tau + kp·(q − q_measured) + kd·(dq − dq_measured), computed by the motor."""

    joint_names: tuple[str, ...]
    q: np.ndarray
    """Position targets, rad. Shape: (num_joints,)."""
    dq: np.ndarray
    """Velocity targets, rad/s. Shape: (num_joints,)."""
    kp: np.ndarray
    """Position gains, N·m/rad (0 = no position control). Shape: (num_joints,)."""
    kd: np.ndarray
    """Velocity gains, N·m·s/rad. Shape: (num_joints,)."""
    tau: np.ndarray
    """Feed-forward torques, N·m. Shape: (num_joints,)."""

    @classmethod
    def zeros(cls, joint_names: tuple[str, ...]) -> JointCommand:
        """Zero torque on every joint (PASSIVE)."""
        n = len(joint_names)
        return cls(tuple(joint_names), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))

    @classmethod
    def damping(cls, joint_names: tuple[str, ...], kd: float | np.ndarray) -> JointCommand:
        """Pure damping: kp = 0, dq = 0, kd given (N·m·s/rad)."""
        cmd = cls.zeros(joint_names)
        cmd.kd[:] = kd
        return cmd

    def copy_from(self, other: JointCommand) -> None:
        for name in ("q", "dq", "kp", "kd", "tau"):
            np.copyto(getattr(self, name), getattr(other, name))

    def copy(self) -> JointCommand:
        out = JointCommand.zeros(self.joint_names)
        out.copy_from(self)
        return out


@dataclass
class BusHealth:
    """Counters a backend keeps for its bus; monotonically increasing, never reset while open."""

    reads: int = 0
    """Calls of read()."""
    fresh_reads: int = 0
    """Reads that brought fresh data."""
    writes: int = 0
    """Commands handed to the protocol layer."""
    timeouts: int = 0
    """Joint replies that did not arrive in time (summed over joints)."""
    crc_errors: int = 0
    """Frames discarded for a bad checksum."""
    malformed_frames: int = 0
    """Frames discarded for a wrong length, header or field."""
    stale_reads: int = 0
    """Reads whose data did not advance."""
    clamped_commands: int = 0
    """Commands in which at least one field was clamped to the limits before encoding."""
    rejected_commands: int = 0
    """Commands with NaN/Inf that were replaced by a damping command."""
    backend_errors: int = 0
    """Exceptions raised by the protocol layer and caught by the template methods."""
    motor_errors: int = 0
    """Reads in which at least one motor reported an error bit."""
    last_fault: str = ""
    """Human-readable description of the most recent fault."""
    last_fault_time: float = float("-inf")
    """time.monotonic() of the most recent fault, s."""

    def as_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class JointLimits:
    """What a command may ask of each joint; the HAL clamps every command into these before encoding it.

    Shapes: (num_joints,), in ``joint_names`` order.
    """

    joint_names: tuple[str, ...]
    lower: np.ndarray
    """Position limit, rad."""
    upper: np.ndarray
    """Position limit, rad."""
    velocity: np.ndarray
    """|dq target| limit, rad/s."""
    effort: np.ndarray
    """|tau| feed-forward limit, N·m."""
    kp_max: np.ndarray
    """Largest position gain accepted, N·m/rad."""
    kd_max: np.ndarray
    """Largest velocity gain accepted, N·m·s/rad."""

    DEFAULT_KP_MAX = 500.0
    """N·m/rad: above the stiffest gain in use on the G1 (the 350 N·m/rad standby hold of the hips)."""
    DEFAULT_KD_MAX = 50.0
    """N·m·s/rad."""

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if len(set(self.joint_names)) != n:
            raise HardwareError(f"duplicate joint names in {self.joint_names}")
        for name in ("lower", "upper", "velocity", "effort", "kp_max", "kd_max"):
            array = np.asarray(getattr(self, name), dtype=np.float64)
            if array.shape != (n,) or not np.all(np.isfinite(array)):
                raise HardwareError(f"joint limits: {name} must be {n} finite numbers")
            array.flags.writeable = False
            object.__setattr__(self, name, array)
        if np.any(self.lower >= self.upper):
            bad = [self.joint_names[i] for i in np.flatnonzero(self.lower >= self.upper)]
            raise HardwareError(f"joint limits: lower must be below upper for {bad}")
        for name in ("velocity", "effort", "kp_max", "kd_max"):
            if np.any(getattr(self, name) < 0.0):
                raise HardwareError(f"joint limits: {name} must be >= 0")

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @classmethod
    def from_robot_spec(
        cls,
        robot: RobotSpec,
        joint_names: tuple[str, ...] | None = None,
        *,
        kp_max: float = DEFAULT_KP_MAX,
        kd_max: float = DEFAULT_KD_MAX,
    ) -> JointLimits:
        """Hard limits of ``robot`` for ``joint_names`` (default: all its joints, canonical order)."""
        names = tuple(joint_names) if joint_names is not None else robot.joint_names
        idx = np.array([robot.joint_index(n) for n in names], dtype=np.int64)
        n = len(names)
        return cls(
            joint_names=names,
            lower=robot.lower[idx],
            upper=robot.upper[idx],
            velocity=robot.velocity[idx],
            effort=robot.effort[idx],
            kp_max=np.full(n, kp_max),
            kd_max=np.full(n, kd_max),
        )

    def subset(self, joint_names: tuple[str, ...]) -> JointLimits:
        """The limits of some of the joints, in the given order."""
        index = {n: i for i, n in enumerate(self.joint_names)}
        missing = [n for n in joint_names if n not in index]
        if missing:
            raise HardwareError(f"joint limits: unknown joint(s) {missing}")
        idx = np.array([index[n] for n in joint_names], dtype=np.int64)
        return JointLimits(
            tuple(joint_names), self.lower[idx], self.upper[idx], self.velocity[idx], self.effort[idx],
            self.kp_max[idx], self.kd_max[idx],
        )  # fmt: skip
