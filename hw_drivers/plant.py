"""The physics behind every simulated device: a Plant holds joint shafts (and optionally an IMU).

Simulated devices (a CAN motor, an RS-485 motor, a Dynamixel servo, the DDS G1 peer) never compute physics
themselves: they decode the real protocol bytes into per-joint motor commands, hand them to a Plant with
``set_motor_command``, and encode the Plant's joint state into replies. Each motor's law is the MIT/Unitree one,
recomputed by the plant at every physics step from the latest command (as a motor driver does at its own rate):

    τ = clip(tau + kp·(q* − q) + kd·(dq* − dq), −effort, +effort)

Two plants:
- :class:`JointSpacePlant` (numpy only): independent 1-DoF joints with an inertia and viscous friction, no
  gravity or contacts. Fast and deterministic, for codec/device unit tests and small hand/gripper buses.
- ``g1stack.hw_drivers.mujoco_plant.MuJoCoPlant``: the full MuJoCo G1 of ``g1stack.sim``.

Plants are thread-safe: a device thread may call ``set_motor_command`` / ``read_joints`` while the owner steps
the physics (``step``) from another thread. Stepping is the owner's job: lock-step in tests (call ``step``
between exchanges) or real time with :class:`PlantRunner`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from g1stack.hw_drivers.types import HardwareError


class Plant(Protocol):
    """What simulated devices need from the physics. Per-joint arrays are in ``joint_names`` order."""

    joint_names: tuple[str, ...]
    dt: float
    """Physics step, s."""

    def joint_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """Indices of ``names`` in ``joint_names``; HardwareError naming unknown joints."""
        ...

    def set_motor_command(
        self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray
    ) -> None:
        """Latest joint-side motor command for joints ``idx`` (rad, rad/s, N·m/rad, N·m·s/rad, N·m)."""
        ...

    def read_joints(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of (q [rad], dq [rad/s], applied motor torque [N·m]) of joints ``idx``."""
        ...

    def read_imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(quaternion w,x,y,z body→world, gyro rad/s body, specific force m/s² body) of the base IMU."""
        ...

    def step(self, n: int = 1) -> None:
        """Advance the physics by n steps of ``dt``."""
        ...

    @property
    def time(self) -> float:
        """Simulated time since start, s."""
        ...


@runtime_checkable
class SteppedPlant(Plant, Protocol):
    """A plant that calls back before each physics step (the sim device's command latency ring needs it)."""

    def add_step_callback(self, callback: Callable[[float], None]) -> None:
        """Call ``callback(t)`` before every step, t = the simulated time the step starts at, s."""
        ...

    def remove_step_callback(self, callback: Callable[[float], None]) -> None: ...


@runtime_checkable
class BufferedReadPlant(Plant, Protocol):
    """A plant that reads joints and IMU into preallocated arrays (no allocation on a device tick)."""

    def read_joints_into(self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> None:
        """:meth:`Plant.read_joints` into arrays of shape (len(idx),)."""
        ...

    def read_imu_into(self, quat: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """:meth:`Plant.read_imu` into arrays of shapes (4,), (3,), (3,)."""
        ...


@runtime_checkable
class VelocimeterPlant(Plant, Protocol):
    """A plant that knows the pelvis linear velocity (privileged: no real sensor measures it)."""

    def read_base_lin_vel(self, out: np.ndarray | None = None) -> np.ndarray:
        """Pelvis linear velocity in the pelvis frame, m/s, (3,); written into ``out`` when given."""
        ...


def joint_positions(index: dict[str, int], names: tuple[str, ...] | list[str]) -> np.ndarray:
    """Each of ``names``' position in a plant's joint order (``index``: joint name → position), for ``joint_index``.

    Shape: (len(names),), int64. HardwareError naming the joints the plant does not have.
    """
    missing = [n for n in names if n not in index]
    if missing:
        raise HardwareError(f"plant has no joint(s) {missing}; it has {list(index)}")
    return np.array([index[n] for n in names], dtype=np.int64)


class JointSpacePlant:
    """Independent joints: I·q̈ = τ_motor − b·q̇, semi-implicit Euler (damping integrated implicitly).

    Args:
        joint_names: the joints.
        inertia: kg·m² per joint (motor armature + link), scalar or (n,).
        effort: torque limit per joint, N·m, scalar or (n,).
        friction: viscous friction, N·m·s/rad, scalar or (n,).
        dt: physics step, s.
        q0: initial positions, rad.
    """

    def __init__(
        self,
        joint_names: tuple[str, ...],
        *,
        inertia: float | np.ndarray = 0.05,
        effort: float | np.ndarray = 50.0,
        friction: float | np.ndarray = 0.05,
        dt: float = 0.001,
        q0: np.ndarray | None = None,
    ) -> None:
        n = len(joint_names)
        self.joint_names = tuple(joint_names)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self.dt = float(dt)
        self.inertia = np.broadcast_to(np.asarray(inertia, dtype=np.float64), (n,)).copy()
        self.effort = np.broadcast_to(np.asarray(effort, dtype=np.float64), (n,)).copy()
        self.friction = np.broadcast_to(np.asarray(friction, dtype=np.float64), (n,)).copy()
        self.q = np.zeros(n) if q0 is None else np.asarray(q0, dtype=np.float64).copy()
        self.dq = np.zeros(n)
        self.tau = np.zeros(n)
        # Latest motor command per joint; zero gains = a free shaft.
        self.cmd_q, self.cmd_dq = np.zeros(n), np.zeros(n)
        self.cmd_kp, self.cmd_kd, self.cmd_tau = np.zeros(n), np.zeros(n), np.zeros(n)
        self._time = 0.0
        self._lock = threading.Lock()

    def joint_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        return joint_positions(self._index, names)

    def set_motor_command(
        self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray
    ) -> None:
        with self._lock:
            self.cmd_q[idx], self.cmd_dq[idx] = q, dq
            self.cmd_kp[idx], self.cmd_kd[idx], self.cmd_tau[idx] = kp, kd, tau

    def read_joints(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with self._lock:
            return self.q[idx].copy(), self.dq[idx].copy(), self.tau[idx].copy()

    def read_imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, 9.81])

    @property
    def time(self) -> float:
        return self._time

    def step(self, n: int = 1) -> None:
        with self._lock:
            for _ in range(n):
                # Semi-implicit Euler with the damping (kd + friction) implicit: stable for any kd at this dt.
                # I·(dq' − dq)/dt = tau + kp·(q* − q) + kd·(dq* − dq') − b·dq'
                tau_p = self.cmd_tau + self.cmd_kp * (self.cmd_q - self.q) + self.cmd_kd * self.cmd_dq
                dq_next = (self.inertia * self.dq + self.dt * tau_p) / (
                    self.inertia + self.dt * (self.cmd_kd + self.friction)
                )
                tau_motor = tau_p - self.cmd_kd * dq_next
                clipped = np.clip(tau_motor, -self.effort, self.effort)
                saturated = clipped != tau_motor
                if saturated.any():  # the driver saturates: the torque is the limit, only friction stays implicit
                    dq_sat = (self.inertia * self.dq + self.dt * clipped) / (self.inertia + self.dt * self.friction)
                    dq_next = np.where(saturated, dq_sat, dq_next)
                self.tau = clipped
                self.dq = dq_next
                self.q = self.q + self.dt * dq_next
                self._time += self.dt


class PlantRunner:
    """Steps a plant in real time on its own thread (for daemons and live demos, not for lock-step tests)."""

    def __init__(self, plant: Plant, *, realtime_factor: float = 1.0) -> None:
        self.plant = plant
        self.realtime_factor = realtime_factor
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.overruns = 0
        """Steps that started late by more than one dt (the machine could not keep up)."""

    def start(self) -> PlantRunner:
        if self._thread is None:
            self._stop.clear()  # a runner may be started again after stop()
            self._thread = threading.Thread(target=self._run, name="plant-runner", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        period = self.plant.dt / self.realtime_factor
        deadline = time.monotonic()
        while not self._stop.is_set():
            self.plant.step(1)
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -period:
                self.overruns += 1
                deadline = time.monotonic()  # re-base rather than sprint to catch up

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> PlantRunner:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
