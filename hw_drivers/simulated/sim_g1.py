"""SimG1Device: the motor side of the sim backend (drivers, IMU, the plant they are bolted to), beside the other
simulated devices.

It behaves like the firmware of a real robot: the motor law at every physics step, command latency in a
preallocated ring, fault injection on what the backend reads and a record of every command handed to the plant
(the behaviour is described in :mod:`g1stack.hw_drivers.backends.sim`, whose backend talks to it through function
calls: there is no wire). ``g1stack.hw_drivers.backends.sim`` re-exports it.
"""

from __future__ import annotations

import enum
import math
import threading
import time

import numpy as np

from g1stack.hw_drivers.plant import BufferedReadPlant, Plant, PlantRunner, SteppedPlant, VelocimeterPlant
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.types import HardwareError, JointCommand

MOTOR_ERROR_SIMULATED = 0x1
"""The error bit a motor in ``faults.motor_error_joints`` reports (the sim has no error codes of its own)."""


class Reply(enum.Enum):
    """What one poll of the device brought back."""

    OK = "ok"
    DROPPED = "dropped"
    CORRUPT = "corrupt"
    TIMED_OUT = "timed out"
    DISCONNECTED = "disconnected"


class DeviceReply:
    """The device's reply buffer, preallocated; filled in place by :meth:`SimG1Device.poll`."""

    def __init__(self, n: int) -> None:
        self.q, self.dq, self.tau = np.zeros(n), np.zeros(n), np.zeros(n)
        """Joint position rad, velocity rad/s, motor torque N·m. Shape: (n,)."""
        self.motor_error = np.zeros(n, dtype=np.uint32)
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.gyro, self.accel, self.lin_vel = np.zeros(3), np.zeros(3), np.zeros(3)
        self.tick_ms = -1
        """Plant time of the reply, ms (the device clock; stops when the reply is stale)."""
        self.seq = 0
        """Reply counter, +1 per fresh reply (a stale reply repeats it)."""


class _CommandRing:
    """Pending commands with the physics step index at which each takes effect; preallocated, thread-safe.

    Invariant: step indices strictly increase from oldest to newest (a command due at the same step as the newest
    one replaces it), so at most ⌈latency/dt⌉ + 1 entries are ever pending.
    """

    def __init__(self, n: int, capacity: int) -> None:
        self.due = np.zeros(capacity, dtype=np.int64)
        self.cmd = np.zeros((capacity, 5, n))  # rows: q, dq, kp, kd, tau
        self.head = 0  # oldest
        self.count = 0
        self.overflows = 0
        self.lock = threading.Lock()

    def push(self, due: int, cmd: JointCommand) -> None:
        with self.lock:
            cap = len(self.due)
            newest = (self.head + self.count - 1) % cap
            if self.count and self.due[newest] >= due:
                slot = newest  # same step (or a clock that did not advance): the newer command wins
            elif self.count == cap:
                slot = newest  # cannot happen with the capacity chosen; keep the newest command rather than fail
                self.overflows += 1
            else:
                slot = (self.head + self.count) % cap
                self.count += 1
            self.due[slot] = due
            rows = self.cmd[slot]
            rows[0], rows[1], rows[2], rows[3], rows[4] = cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau

    def pop_due(self, step: int, out: np.ndarray) -> int:
        """Move every command due at or before ``step`` out; ``out`` (5, n) gets the latest. Returns how many."""
        popped = 0
        with self.lock:
            cap = len(self.due)
            while self.count and self.due[self.head] <= step:
                np.copyto(out, self.cmd[self.head])
                self.head = (self.head + 1) % cap
                self.count -= 1
                popped += 1
        return popped

    def clear(self) -> None:
        with self.lock:
            self.count = 0


class SimG1Device:
    """The motor side of the sim backend: the plant, its runner, fault injection and the command record.

    Args:
        plant: the physics (a MuJoCoPlant; any Plant with ``add_step_callback`` works, and without it only
            ``latency_s = 0``).
        joint_names: the joints the backend drives (must be joints of the plant).
        latency_s: command latency, s (see the module docstring).
        realtime: step the plant on a PlantRunner thread while started.
        realtime_factor: simulated seconds per wall-clock second.
        seed: seed of the fault draws.
    """

    def __init__(
        self,
        plant: Plant,
        joint_names: tuple[str, ...],
        *,
        latency_s: float = 0.0,
        realtime: bool = False,
        realtime_factor: float = 1.0,
        seed: int = 0,
    ) -> None:
        self.plant = plant
        self.joint_names = tuple(joint_names)
        self.idx = plant.joint_index(self.joint_names)  # HardwareError naming joints the plant lacks
        n = len(self.joint_names)
        self.faults = FaultConfig(seed=seed)
        self.received = CommandLog(self.joint_names)
        self.latency_s = float(latency_s)
        self.realtime = realtime
        self.realtime_factor = realtime_factor
        self._runner: PlantRunner | None = None  # a fresh one per start(): a stopped PlantRunner cannot restart
        self._all = np.arange(n)
        self._enabled = False
        self._lock = threading.Lock()  # enable state vs. commands
        self._last = DeviceReply(n)  # the last reply sent (what a stale firmware repeats)
        # The plant's optional capabilities, found once (isinstance on a Protocol is too slow for every tick).
        self._velocimeter = plant if isinstance(plant, VelocimeterPlant) else None
        self._buffered = plant if isinstance(plant, BufferedReadPlant) else None
        self._stepped = plant if isinstance(plant, SteppedPlant) else None
        self.has_lin_vel = self._velocimeter is not None
        """The plant has a velocimeter (MuJoCoPlant): replies carry the pelvis linear velocity."""
        # Faults by joint, recomputed only when the test changes the tuple of names.
        self._stuck_names: tuple[str, ...] = ()
        self._stuck = np.zeros(n, dtype=bool)
        self._stuck_q, self._stuck_dq = np.zeros(n), np.zeros(n)
        self._error_names: tuple[str, ...] = ()
        self._error = np.zeros(n, dtype=bool)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self._ring: _CommandRing | None = None
        self._due = np.zeros((5, n))
        if self.latency_s > 0.0:
            if self._stepped is None:
                raise HardwareError("sim: latency_s > 0 needs a plant with add_step_callback (a MuJoCoPlant)")
            self._latency_steps = math.ceil(self.latency_s / plant.dt - 1e-9)
            self._ring = _CommandRing(n, self._latency_steps + 2)
        self._started = False

    # -- lifecycle -----------------------------------------------------------------------------------------

    def start(self) -> None:
        """Attach to the plant (the latency ring's step callback) and, in real time, start the physics thread."""
        if not self._started:
            self._started = True
            if self._ring is not None:
                assert self._stepped is not None  # __init__ refuses a latency without one
                self._stepped.add_step_callback(self._release)
            if self.realtime:
                self._runner = PlantRunner(self.plant, realtime_factor=self.realtime_factor).start()

    def stop(self) -> None:
        """Stop the physics thread (real time) and detach from the plant. Idempotent."""
        if self._runner is not None:
            self._runner.stop()
        if self._started and self._ring is not None and self._stepped is not None:
            self._stepped.remove_step_callback(self._release)
        self._started = False

    @property
    def overruns(self) -> int:
        """Physics steps the real-time runner started late by more than one step."""
        return self._runner.overruns if self._runner is not None else 0

    def enable(self, on: bool) -> None:
        """Motor mode on/off. Off: pending commands are discarded and the motors go passive (zero torque)."""
        with self._lock:
            self._enabled = on
            if not on:
                if self._ring is not None:
                    self._ring.clear()
                zeros = np.zeros(len(self._all))
                self.plant.set_motor_command(self.idx, zeros, zeros, zeros, zeros, zeros)
        self.received.set_enabled(self._all, on)

    # -- commands ------------------------------------------------------------------------------------------

    def command(self, cmd: JointCommand) -> None:
        """A command from the backend (already clamped): applied now, or after ``latency_s`` via the ring."""
        if self.faults.disconnected or not self._enabled:
            return  # nobody listening: an unplugged device, or motors not in motor mode
        if self._ring is None:
            with self._lock:
                self.plant.set_motor_command(self.idx, cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
            self.received.record(self._all, q=cmd.q, dq=cmd.dq, kp=cmd.kp, kd=cmd.kd, tau=cmd.tau)
            return
        with self._lock:  # not interleaved with enable(False) emptying the ring
            if self._enabled:
                now_step = round(self.plant.time / self.plant.dt)
                self._ring.push(now_step + self._latency_steps, cmd)

    def _release(self, t: float) -> None:
        """Plant step callback (plant lock held): hand the plant the commands due at the step starting at t."""
        ring = self._ring
        if ring is None or not ring.count:
            return
        if ring.pop_due(round(t / self.plant.dt), self._due):
            q, dq, kp, kd, tau = self._due
            self.plant.set_motor_command(self.idx, q, dq, kp, kd, tau)
            self.received.record(self._all, q=q, dq=dq, kp=kp, kd=kd, tau=tau)

    def pending_commands(self) -> int:
        """Commands written but not yet in effect (latency)."""
        return self._ring.count if self._ring is not None else 0

    # -- replies -------------------------------------------------------------------------------------------

    def _joint_mask(self, names: tuple[str, ...], mask: np.ndarray) -> None:
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise HardwareError(f"sim device: fault names joint(s) {unknown} it does not drive")
        mask[:] = False
        mask[[self._index[n] for n in names]] = True

    def poll(self, reply: DeviceReply, timeout_s: float) -> Reply:
        """Ask the device for its state (a read request); fill ``reply`` unless the answer is lost.

        Blocks for ``faults.delay_s`` (at most ``timeout_s``: a later reply counts as lost).
        """
        faults = self.faults
        if faults.disconnected:
            return Reply.DISCONNECTED
        if faults.delay_s > 0.0:
            if faults.delay_s > timeout_s:
                time.sleep(timeout_s)  # the host waits its whole read timeout in vain
                return Reply.TIMED_OUT
            time.sleep(faults.delay_s)
        if faults.drop():
            return Reply.DROPPED
        last = self._last
        if not (faults.stale and last.seq > 0):
            self._sample(last)
        np.copyto(reply.q, last.q)
        np.copyto(reply.dq, last.dq)
        np.copyto(reply.tau, last.tau)
        np.copyto(reply.motor_error, last.motor_error)
        np.copyto(reply.quat, last.quat)
        np.copyto(reply.gyro, last.gyro)
        np.copyto(reply.accel, last.accel)
        np.copyto(reply.lin_vel, last.lin_vel)
        reply.tick_ms, reply.seq = last.tick_ms, last.seq
        if faults.corrupt():
            return Reply.CORRUPT
        return Reply.OK

    def _sample(self, out: DeviceReply) -> None:
        """A fresh reply from the plant (joints and IMU read atomically), with stuck joints and error bits."""
        plant, faults = self.plant, self.faults
        lock = getattr(plant, "lock", None)
        with lock if lock is not None else _NO_LOCK:
            buffered = self._buffered
            if buffered is not None:
                buffered.read_joints_into(self.idx, out.q, out.dq, out.tau)
                buffered.read_imu_into(out.quat, out.gyro, out.accel)
            else:
                out.q[:], out.dq[:], out.tau[:] = plant.read_joints(self.idx)
                out.quat[:], out.gyro[:], out.accel[:] = plant.read_imu()
            if self._velocimeter is not None:
                self._velocimeter.read_base_lin_vel(out.lin_vel)
            out.tick_ms = round(plant.time * 1000.0)
        out.seq += 1
        if faults.stuck_joints != self._stuck_names:
            was = self._stuck.copy()
            self._joint_mask(faults.stuck_joints, self._stuck)
            self._stuck_names = faults.stuck_joints
            newly = self._stuck & ~was
            self._stuck_q[newly], self._stuck_dq[newly] = out.q[newly], out.dq[newly]
        if self._stuck_names:
            np.copyto(out.q, self._stuck_q, where=self._stuck)
            np.copyto(out.dq, self._stuck_dq, where=self._stuck)
        if faults.motor_error_joints != self._error_names:
            self._joint_mask(faults.motor_error_joints, self._error)
            self._error_names = faults.motor_error_joints
        out.motor_error[:] = 0
        out.motor_error[self._error] = MOTOR_ERROR_SIMULATED


class _NoLock:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc_info: object) -> None:
        return None


_NO_LOCK = _NoLock()
