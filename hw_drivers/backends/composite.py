"""CompositeBackend: several backends joined into one robot — the buses of one robot (four CAN buses, each its own
``can`` part), or different kinds (legs on CAN, arms on RS-485, hands on Dynamixel).

The composite's joints are the parts' joints concatenated in part order (names must not repeat). Each part
keeps its own bus, lifecycle, clamping and health; the composite clamps again against the joined limits (the
same figures), splits every command into per-part commands (preallocated) and joins the parts' states into one
RobotState with one timestamp. The IMU comes from the first part that has one. Health counters of the buses
(timeouts, checksum and frame errors, protocol exceptions) are the sums over the parts.

Parallel buses (``parallel: true``, the default with more than one part): every part runs on its own
:class:`~g1stack.hw_drivers.bus_workers.BusWorker` thread. ``write()`` hands each worker its slice of the command
and returns; ``read()`` asks every worker for a read and waits for all of them (at most the slowest part's
``read_timeout_s`` plus the composite's own), so one cycle takes as long as the busiest bus, not the sum of the
buses. ``parallel: false`` runs the parts one after the other on the caller's thread (the old behaviour; the
bench compares the two). In parallel, ``write()``'s ``WriteResult.sent`` means the command was handed to every
worker; a part whose bus refuses it counts it in its own health (summed into ``health.backend_errors``) and in
``worker_stats()``. In sequence the parts' results were never looked at either.

A bus that stops answering while the others go on (``bus_lost_after_s``): a part none of whose joints has
answered (every joint TIMEOUT or DISCONNECTED) for that long is *lost*. Its joints — exactly those — read
DISCONNECTED (the deploy safety layer damps at once on it, naming the joint), ``health.last_fault`` names the
bus and its joints, and the composite stops waiting for that part: the other buses keep their cycle time. A read
of the lost part is still requested every cycle; the first one with an answering joint brings it back.

Profile::

    backend: composite
    options:
      parallel: true                           # one worker thread per part (default); false: one after the other
      bus_lost_after_s: 0.05                   # s a part may be silent before its joints read DISCONNECTED
      parts:
        - configs/hw/can_g1.yaml               # a path (relative to the composite profile) …
        - {backend: dynamixel, options: {…}}   # … or an inline profile
"""

from __future__ import annotations

import contextlib
import itertools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.contract.dataclass_io import Range, check_number
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend, hardware_field_error
from g1stack.hw_drivers.bus_workers import BusWorker, LostBuses
from g1stack.hw_drivers.plant import Plant
from g1stack.hw_drivers.profile import BackendProfile, load_profile
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.simulated.pair import SimPair, SimulatedDevice
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState

_SUMMED = ("timeouts", "crc_errors", "malformed_frames", "backend_errors")
_COPIED = ("q", "dq", "tau_est", "temperature", "motor_error", "joint_fault", "joint_stamp")
_OPTION_KEYS = ("parts", "parallel", "bus_lost_after_s")
_TIMEOUT, _DISCONNECTED = int(JointFault.TIMEOUT), int(JointFault.DISCONNECTED)


class CompositeBackend(HardwareBackend):
    """Several backends as one robot (module docstring).

    Args:
        parts: the backends (built, not configured); their joints, concatenated in this order, are the composite's.
        timing: the composite's own timing (its read waits the slowest part's ``read_timeout_s`` plus this one's).
        parallel: one worker thread per part (None: when there is more than one part).
        bus_lost_after_s: how long a part may answer nothing before its joints read DISCONNECTED, s.
    """

    backend_name = "composite"

    def __init__(
        self,
        parts: list[HardwareBackend],
        *,
        timing: BackendTiming | None = None,
        parallel: bool | None = None,
        bus_lost_after_s: float = 0.05,
    ) -> None:
        if not parts:
            raise HardwareError("composite: needs at least one part")
        check_number(bus_lost_after_s, Range(gt=0.0, unit="s"), "composite: bus_lost_after_s", hardware_field_error)
        names = [n for p in parts for n in p.joint_names]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise HardwareError(f"composite: joint(s) {dupes} appear in more than one part")
        limits = JointLimits(
            joint_names=tuple(names),
            **{f: np.concatenate([getattr(p.limits, f) for p in parts])
               for f in ("lower", "upper", "velocity", "effort", "kp_max", "kd_max")},
        )  # fmt: skip
        imu_parts = [p for p in parts if p.state.has_imu]
        super().__init__(limits, timing=timing, has_imu=bool(imu_parts))
        self.parts = list(parts)
        self.parallel = len(parts) > 1 if parallel is None else bool(parallel)
        """True: every part on its own worker thread (read() takes as long as the slowest part)."""
        self.bus_lost_after_s = float(bus_lost_after_s)
        self.provides = frozenset().union(*(p.provides for p in parts))
        bounds = np.cumsum([0] + [len(p.joint_names) for p in parts])
        self._slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        self._part_cmds = [JointCommand.zeros(p.joint_names) for p in parts]
        self._part_seq = [0] * len(parts)
        self._labels = [f"part{i}(" + ",".join(label for label, _ in p.buses()) + ")" for i, p in enumerate(parts)]
        self._workers: list[BusWorker] = []
        # How long read() waits for the parts: the slowest part's own read timeout, plus the composite's.
        self._join_s = max(p.timing.read_timeout_s for p in parts) + self.timing.read_timeout_s
        part_buses = [(label, p.joint_names) for label, p in zip(self._labels, parts, strict=True)]
        self.bus_loss = LostBuses(part_buses, bus_lost_after_s, self._fault)
        """Which parts are lost (``bus_loss.lost``: silent for ``bus_lost_after_s``, their joints DISCONNECTED)."""
        self._done = np.zeros(len(parts), dtype=bool)
        self._answered = np.zeros(len(names), dtype=bool)
        self._scratch = np.zeros(len(names), dtype=bool)
        self._imu_index = parts.index(imu_parts[0]) if imu_parts else -1
        # Views made once (the states are filled in place, never replaced): the per-read copy allocates nothing.
        self._copies = [
            [(getattr(self.state, f)[cols], getattr(p.state, f)) for f in _COPIED]
            for p, cols in zip(parts, self._slices, strict=True)
        ]
        self._part_views = [
            (self.state.joint_fault[cols], self._answered[cols], self._scratch[cols]) for cols in self._slices
        ]

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> CompositeBackend:
        from g1stack.hw_drivers.registry import open_backend

        options = dict(profile.options)
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise HardwareError(f"{profile.source}: options: unknown key(s) {unknown}; known: {list(_OPTION_KEYS)}")
        raw_parts = options.get("parts")
        if not isinstance(raw_parts, list) or not raw_parts:
            raise HardwareError(f"{profile.source}: options.parts must list the part profiles")
        parallel = options.get("parallel")
        if parallel is not None and not isinstance(parallel, bool):
            raise HardwareError(f"{profile.source}: options.parallel must be true or false, got {parallel!r}")
        lost = options.get("bus_lost_after_s", 0.05)
        if isinstance(lost, bool) or not isinstance(lost, (int, float)):
            raise HardwareError(f"{profile.source}: options.bus_lost_after_s must be a number of seconds")
        base = Path(profile.source).parent if Path(profile.source).is_file() else Path.cwd()
        parts = []
        for i, raw in enumerate(raw_parts):
            source: dict[str, Any] | Path = raw if isinstance(raw, dict) else base / str(raw)
            try:
                parts.append(open_backend(load_profile(source)))
            except HardwareError as exc:
                raise HardwareError(f"{profile.source}: options.parts[{i}]: {exc}") from None
        with profile.naming_errors():
            return cls(parts, timing=profile.timing, parallel=parallel, bus_lost_after_s=float(lost))

    def buses(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        return tuple(bus for p in self.parts for bus in p.buses())

    # -- lifecycle: all parts or none -------------------------------------------------------------------------

    def _quiesce(self) -> None:
        for w in self._workers:
            if not w.quiesce():
                self._fault(f"{w.label}: worker still busy after 2 s (stuck in its I/O)")

    def _configure(self) -> None:
        done = []
        try:
            for part in self.parts:
                if part.io_thread_priority is None:
                    part.io_thread_priority = self.io_thread_priority  # a part's own reader: the writer's priority
                part.configure()
                done.append(part)
            if self.parallel:
                self._workers = [
                    BusWorker(p, label, on_start=self.apply_io_thread_priority)
                    for p, label in zip(self.parts, self._labels, strict=True)
                ]
                for w in self._workers:
                    w.start()
        except BaseException:
            self._stop_workers()
            for part in done:
                part.close()
            raise

    def _activate(self) -> None:
        self._quiesce()
        done = []
        try:
            for part in self.parts:
                part.activate()
                done.append(part)
        except BaseException:
            for part in done:
                with contextlib.suppress(Exception):
                    part.deactivate()
            raise

    def _deactivate(self) -> None:
        self._quiesce()  # the damping command the template just posted has reached every bus
        errors = []
        for part in self.parts:
            try:
                part.deactivate()
            except Exception as exc:  # deactivate every part, report the first failure
                errors.append(exc)
        if errors:
            raise errors[0]

    def _stop_workers(self) -> None:
        workers, self._workers = self._workers, []
        for w in workers:
            w.quiesce(timeout_s=0.5)
            w.stop()

    def _close(self) -> None:
        self._stop_workers()
        for part in self.parts:
            with contextlib.suppress(Exception):
                part.close()

    # -- I/O ----------------------------------------------------------------------------------------------------

    def _read(self, state: RobotState) -> bool:
        done, fresh = self._done, False
        if self._workers:
            lost = self.bus_loss.lost
            for i, w in enumerate(self._workers):
                if lost[i]:
                    # A lost bus is not waited for: the others keep their cycle time. Its read asked for in an
                    # earlier cycle is taken if it has finished (before the next is asked for: the worker would
                    # write the part's state while it is copied), and a new one is asked for every cycle.
                    done[i] = w.read_ready()
                    if done[i]:
                        fresh |= self._take(i)
                w.post_read()
            deadline = time.monotonic() + self._join_s
            for i, w in enumerate(self._workers):
                if not lost[i]:
                    done[i] = w.wait_read(deadline)
                    if done[i]:
                        fresh |= self._take(i)
        else:
            for i, part in enumerate(self.parts):
                part.read()
                fresh |= self._take(i)
            done[:] = True
        now = time.monotonic()
        for i in range(len(self.parts)):
            faults, answered, scratch = self._part_views[i]
            if not done[i]:  # its worker is still in the part's read: the values stay, the joints did not answer
                faults[:] = _TIMEOUT
            np.not_equal(faults, _TIMEOUT, out=answered)
            np.not_equal(faults, _DISCONNECTED, out=scratch)
            answered &= scratch
            if self.bus_loss.update(i, bool(answered.any()), now):
                faults[:] = _DISCONNECTED
        health = self.health
        for field in _SUMMED:
            setattr(health, field, sum(getattr(p.health, field) for p in self.parts))
        health.backend_errors += sum(w.errors for w in self._workers)
        return fresh

    def _take(self, i: int) -> bool:
        """Copy part ``i``'s state (its read has finished) into the composite's; True if it brought fresh data."""
        part, state = self.parts[i], self.state
        seq = part.state.seq
        fresh = seq != self._part_seq[i]  # seq advances only on reads that brought fresh data
        self._part_seq[i] = seq
        for dst, src in self._copies[i]:
            np.copyto(dst, src)
        if i == self._imu_index:
            ps = part.state
            np.copyto(state.imu_quat, ps.imu_quat)
            np.copyto(state.imu_gyro, ps.imu_gyro)
            np.copyto(state.imu_accel, ps.imu_accel)
            np.copyto(state.wireless_remote, ps.wireless_remote)
            state.device_tick = ps.device_tick
        return fresh

    def _write(self, cmd: JointCommand) -> None:
        if self._workers:
            for w, cols in zip(self._workers, self._slices, strict=True):
                w.post_write(cmd, cols)
            return
        for part, cols, part_cmd in zip(self.parts, self._slices, self._part_cmds, strict=True):
            for name in ("q", "dq", "kp", "kd", "tau"):
                np.copyto(getattr(part_cmd, name), getattr(cmd, name)[cols])
            part.write(part_cmd)

    # -- diagnostics ------------------------------------------------------------------------------------------

    def worker_stats(self) -> list[dict[str, Any]]:
        """Per part worker (parallel only): writes, reads, failed writes, escaped exceptions, last read time."""
        return [
            {"label": w.label, "writes": w.writes, "reads": w.reads, "write_failures": w.write_failures,
             "errors": w.errors, "last_error": w.last_error, "last_read_s": w.read_s}
            for w in self._workers
        ]  # fmt: skip


# -- simulated pair ------------------------------------------------------------------------------------------------


class _FanOutFaults(FaultConfig):
    """A FaultConfig whose every assignment is forwarded to each part's device (joint lists split by owner; bus
    indices, numbered over the composite's ``buses()``, turned into each part's own)."""

    _devices: list[SimulatedDevice]
    _joint_sets: list[frozenset[str]]
    _bus_offsets: list[int]
    """Where each part's buses start in the composite's numbering, and the total last."""

    def __init__(self, devices: list[SimulatedDevice], joint_sets: list[frozenset[str]], bus_counts: list[int]) -> None:
        object.__setattr__(self, "_devices", devices)
        object.__setattr__(self, "_joint_sets", joint_sets)
        object.__setattr__(self, "_bus_offsets", [0, *itertools.accumulate(bus_counts)])
        super().__init__()

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        if name.startswith("_"):
            return
        for k, (device, joints) in enumerate(zip(self._devices, self._joint_sets, strict=True)):
            if name.endswith("_joints"):
                setattr(device.faults, name, tuple(j for j in value if j in joints))
            elif name.endswith("_buses"):
                lo, hi = self._bus_offsets[k], self._bus_offsets[k + 1]
                setattr(device.faults, name, tuple(int(b) - lo for b in value if lo <= int(b) < hi))
            else:
                setattr(device.faults, name, value)


class _JoinedLog(CommandLog):
    """The parts' command logs seen as one, in composite joint order (read-only view)."""

    def __init__(self, logs: list[CommandLog], slices: list[slice], joint_names: tuple[str, ...]) -> None:
        super().__init__(joint_names)
        self._logs, self._parts = logs, slices

    @property
    def count(self) -> int:
        return min(log.count for log in self._logs)

    @count.setter
    def count(self, value: int) -> None:  # CommandLog.__init__ assigns it
        pass

    @property
    def non_finite(self) -> int:
        return sum(log.non_finite for log in self._logs)

    @non_finite.setter
    def non_finite(self, value: int) -> None:
        pass

    @property
    def enabled(self) -> np.ndarray:
        return np.concatenate([log.enabled for log in self._logs])

    @enabled.setter
    def enabled(self, value: np.ndarray) -> None:
        pass

    def within(self, lower: dict[str, np.ndarray], upper: dict[str, np.ndarray]) -> list[str]:
        problems = []
        for log, cols in zip(self._logs, self._parts, strict=True):
            problems += log.within({k: v[cols] for k, v in lower.items()}, {k: v[cols] for k, v in upper.items()})
        return problems


@dataclass(eq=False)
class _JoinedDevice:
    devices: list[SimulatedDevice]
    faults: FaultConfig
    received: CommandLog

    def start(self) -> None:
        for device in self.devices:
            device.start()

    def stop(self) -> None:
        for device in self.devices:
            device.stop()


def simulated_pair(
    *,
    parts: tuple[tuple[str, tuple[str, ...]], ...] | None = None,
    seed: int = 0,
    plant: Plant | None = None,
    parallel: bool | None = None,
    bus_lost_after_s: float = 0.05,
    part_options: dict[str, dict[str, Any]] | None = None,
) -> SimPair:
    """A composite over several simulated buses sharing one plant.

    Default: the G1 legs and waist (15 joints) on CAN MIT motors and the arms (14 joints) on RS-485 GO-M8010
    motors, both driving one fixed-base MuJoCo G1. ``parts``: (backend name, joints) per part, e.g.
    :func:`g1_can_buses` for the 29 joints on four CAN buses. ``parallel``, ``bus_lost_after_s``: as
    :class:`CompositeBackend`. ``part_options``: per backend name, keyword arguments of that backend's
    ``simulated_pair`` for each of its parts (e.g. ``{"can": {"wire_bitrate": 1e6}}``). ``pair.notes["buses"]``:
    the joints of each bus (``device.faults.disconnected_buses`` numbers them in this order).
    """
    from g1stack.contract import G1_JOINT_NAMES_SDK_ORDER
    from g1stack.hw_drivers.mujoco_plant import make_g1_plant
    from g1stack.hw_drivers.registry import simulated_pair as part_pair

    names = G1_JOINT_NAMES_SDK_ORDER
    parts = parts or (("can", names[:15]), ("serial", names[15:]))
    all_joints = tuple(j for _, joints in parts for j in joints)
    plant = plant if plant is not None else make_g1_plant(all_joints)
    pairs: list[SimPair] = []
    try:
        for i, (backend, joints) in enumerate(parts):
            extra = (part_options or {}).get(backend, {})
            pairs.append(part_pair(backend, joint_names=joints, seed=seed + i, plant=plant, **extra))
        composite = CompositeBackend([p.backend for p in pairs], parallel=parallel, bus_lost_after_s=bus_lost_after_s)
    except BaseException:
        for p in pairs:
            p.close()
        raise
    devices = [p.device for p in pairs]
    device = _JoinedDevice(
        devices=devices,
        faults=_FanOutFaults(devices, [frozenset(j) for _, j in parts], [len(p.backend.buses()) for p in pairs]),
        received=_JoinedLog([d.received for d in devices], composite._slices, composite.joint_names),
    )
    tolerance = max(_q_tolerance(p) for p in pairs)
    return SimPair(backend=composite, device=device, plant=plant, lock_step=all(p.lock_step for p in pairs),
                   settle_s=max(p.settle_s for p in pairs),
                   notes={"q_tolerance": tolerance, "buses": [joints for _, joints in composite.buses()]})  # fmt: skip


def _q_tolerance(pair: SimPair) -> float:
    """How far a read ``state.q`` may be from the plant's q, rad: the pair's ``notes["q_tolerance"]`` (2e-3 if it
    names none)."""
    value = pair.notes.get("q_tolerance", 2e-3)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
        raise HardwareError(f"simulated pair {pair.backend.backend_name}: notes q_tolerance is not a number: {value!r}")
    return float(value)


def g1_can_buses(buses: int = 4) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The 29 G1 joints on ``buses`` CAN buses (4: per limb, as configs/hw/can_g1_4bus.yaml wires them), as
    ``simulated_pair(parts=…)`` takes them. 4 buses: left leg + waist yaw (7), right leg + waist roll (7),
    waist pitch + left arm (8), right arm (7); at most 8 motors per 1 Mbit/s bus at 500 Hz (docs/hw/can.md).
    1 bus: all 29 (the bandwidth limit ignored)."""
    from g1stack.contract import G1_JOINT_NAMES_SDK_ORDER as n

    split: tuple[tuple[str, ...], ...]
    if buses == 4:
        split = (n[0:6] + n[12:13], n[6:12] + n[13:14], n[14:22], n[22:29])
    elif buses == 1:
        split = (tuple(n),)
    else:
        raise HardwareError(f"g1_can_buses: a split for 1 or 4 buses, not {buses}")
    return tuple(("can", tuple(joints)) for joints in split)
