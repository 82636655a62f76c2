"""CompositeBackend: several backends joined into one robot (e.g. legs on CAN, arms on RS-485, hands on Dynamixel).

The composite's joints are the parts' joints concatenated in part order (names must not repeat). Each part
keeps its own bus, lifecycle, clamping and health; the composite clamps again against the joined limits (the
same figures), splits every command into per-part commands (preallocated) and joins the parts' states. The IMU
comes from the first part that has one. Health counters of the buses (timeouts, checksum and frame errors,
protocol exceptions) are the sums over the parts.

Profile::

    backend: composite
    options:
      parts:
        - configs/hw/can_g1.yaml               # a path (relative to the composite profile) …
        - {backend: dynamixel, options: {…}}   # … or an inline profile
"""

from __future__ import annotations

import contextlib
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.hw_drivers.base import BackendTiming, HardwareBackend
from g1stack.hw_drivers.devices.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.devices.pair import SimPair
from g1stack.hw_drivers.profile import BackendProfile, load_profile
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointLimits, RobotState

_SUMMED = ("timeouts", "crc_errors", "malformed_frames", "backend_errors")


class CompositeBackend(HardwareBackend):
    backend_name = "composite"

    def __init__(self, parts: list[HardwareBackend], *, timing: BackendTiming | None = None) -> None:
        if not parts:
            raise HardwareError("composite: needs at least one part")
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
        self._imu_part = imu_parts[0] if imu_parts else None
        self.provides = frozenset().union(*(p.provides for p in parts))
        bounds = np.cumsum([0] + [len(p.joint_names) for p in parts])
        self._slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        self._part_cmds = [JointCommand.zeros(p.joint_names) for p in parts]
        self._part_seq = [0] * len(parts)

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> CompositeBackend:
        from g1stack.hw_drivers.registry import open_backend

        options = dict(profile.options)
        raw_parts = options.pop("parts", None)
        if options:
            raise HardwareError(f"{profile.source}: options: unknown key(s) {sorted(options)}; known: ['parts']")
        if not isinstance(raw_parts, list) or not raw_parts:
            raise HardwareError(f"{profile.source}: options.parts must list the part profiles")
        base = Path(profile.source).parent if Path(profile.source).is_file() else Path.cwd()
        parts = []
        for i, raw in enumerate(raw_parts):
            source: Any = raw if isinstance(raw, dict) else base / str(raw)
            try:
                parts.append(open_backend(load_profile(source)))
            except HardwareError as exc:
                raise HardwareError(f"{profile.source}: options.parts[{i}]: {exc}") from None
        return cls(parts, timing=profile.timing)

    # -- lifecycle: all parts or none -------------------------------------------------------------------------

    def _configure(self) -> None:
        done = []
        try:
            for part in self.parts:
                part.configure()
                done.append(part)
        except BaseException:
            for part in done:
                part.close()
            raise

    def _activate(self) -> None:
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
        errors = []
        for part in self.parts:
            try:
                part.deactivate()
            except Exception as exc:  # deactivate every part, report the first failure
                errors.append(exc)
        if errors:
            raise errors[0]

    def _close(self) -> None:
        for part in self.parts:
            with contextlib.suppress(Exception):
                part.close()

    # -- I/O ----------------------------------------------------------------------------------------------------

    def _read(self, state: RobotState) -> bool:
        fresh = False
        for i, (part, cols) in enumerate(zip(self.parts, self._slices, strict=True)):
            ps = part.read()
            fresh |= ps.seq != self._part_seq[i]  # seq advances only on reads that brought fresh data
            self._part_seq[i] = ps.seq
            for name in ("q", "dq", "tau_est", "temperature", "motor_error", "joint_fault", "joint_stamp"):
                np.copyto(getattr(state, name)[cols], getattr(ps, name))
        if self._imu_part is not None:
            ps = self._imu_part.state
            np.copyto(state.imu_quat, ps.imu_quat)
            np.copyto(state.imu_gyro, ps.imu_gyro)
            np.copyto(state.imu_accel, ps.imu_accel)
            np.copyto(state.wireless_remote, ps.wireless_remote)
            state.device_tick = ps.device_tick
        for field in _SUMMED:
            setattr(self.health, field, sum(getattr(p.health, field) for p in self.parts))
        return fresh

    def _write(self, cmd: JointCommand) -> None:
        for part, cols, part_cmd in zip(self.parts, self._slices, self._part_cmds, strict=True):
            for name in ("q", "dq", "kp", "kd", "tau"):
                np.copyto(getattr(part_cmd, name), getattr(cmd, name)[cols])
            part.write(part_cmd)


# -- simulated pair ------------------------------------------------------------------------------------------------


class _FanOutFaults(FaultConfig):
    """A FaultConfig whose every assignment is forwarded to each part's device (joint lists split by owner)."""

    def __init__(self, devices: list[Any], joint_sets: list[frozenset[str]]) -> None:
        object.__setattr__(self, "_devices", devices)
        object.__setattr__(self, "_joint_sets", joint_sets)
        super().__init__()

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        if name.startswith("_"):
            return
        for device, joints in zip(self._devices, self._joint_sets, strict=True):
            if name.endswith("_joints"):
                setattr(device.faults, name, tuple(j for j in value if j in joints))
            else:
                setattr(device.faults, name, value)


class _JoinedLog(CommandLog):
    """The parts' command logs seen as one, in composite joint order (read-only view)."""

    def __init__(self, logs: list[CommandLog], slices: list[slice], joint_names: tuple[str, ...]) -> None:
        super().__init__(joint_names)
        self._logs, self._parts = logs, slices

    @property  # type: ignore[override]
    def count(self) -> int:
        return min(log.count for log in self._logs)

    @count.setter
    def count(self, value: int) -> None:  # CommandLog.__init__ assigns it
        pass

    @property  # type: ignore[override]
    def non_finite(self) -> int:
        return sum(log.non_finite for log in self._logs)

    @non_finite.setter
    def non_finite(self, value: int) -> None:
        pass

    @property  # type: ignore[override]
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
    devices: list[Any]
    faults: FaultConfig
    received: CommandLog

    def start(self) -> None:
        for device in self.devices:
            device.start()

    def stop(self) -> None:
        for device in self.devices:
            device.stop()


def simulated_pair(
    *, parts: tuple[tuple[str, tuple[str, ...]], ...] | None = None, seed: int = 0, plant: Any = None
) -> SimPair:
    """A composite over several simulated buses sharing one plant.

    Default: the G1 legs and waist (15 joints) on CAN MIT motors and the arms (14 joints) on RS-485 GO-M8010
    motors, both driving one fixed-base MuJoCo G1.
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
            pairs.append(part_pair(backend, joint_names=joints, seed=seed + i, plant=plant))
    except BaseException:
        for p in pairs:
            p.close()
        raise
    composite = CompositeBackend([p.backend for p in pairs])
    devices = [p.device for p in pairs]
    device = _JoinedDevice(
        devices=devices,
        faults=_FanOutFaults(devices, [frozenset(j) for _, j in parts]),
        received=_JoinedLog([d.received for d in devices], composite._slices, composite.joint_names),
    )
    tolerance = max(float(p.notes.get("q_tolerance", 2e-3)) for p in pairs)
    return SimPair(backend=composite, device=device, plant=plant, lock_step=all(p.lock_step for p in pairs),
                   settle_s=max(p.settle_s for p in pairs), notes={"q_tolerance": tolerance})  # fmt: skip
