"""Parent-side mirrors of the peer's state: a FaultConfig whose assignments reach the peer, the peer's CommandLog
fetched on access, and a read-only view of its plant."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.types import HardwareError

if TYPE_CHECKING:
    from g1stack.hw_drivers.simulated.dds_g1.device import DdsG1Device

_FAULT_FIELDS = frozenset(("drop_rate", "corrupt_crc_rate", "delay_s", "stale", "stuck_joints", "disconnected",
                           "motor_error_joints", "seed"))  # fmt: skip


class RemoteFaultConfig(FaultConfig):
    """A FaultConfig whose field assignments are forwarded to the peer process (and acknowledged) before they return."""

    _send: Callable[[dict[str, Any]], None] | None
    """Forwards one assignment (None while the dataclass __init__ assigns the fields)."""

    def __init__(self, send: Callable[[dict[str, Any]], None], **fields: Any) -> None:
        object.__setattr__(self, "_send", None)  # the dataclass __init__ assigns fields: not forwarded
        super().__init__(**fields)
        object.__setattr__(self, "_send", send)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _FAULT_FIELDS and self._send is not None:
            if name in ("stuck_joints", "motor_error_joints"):
                value = tuple(value)
            self._send({name: list(value) if isinstance(value, tuple) else value})
        super().__setattr__(name, value)


class _Mirrored:
    """A CommandLog field read from the peer on every access."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: RemoteCommandLog | None, owner: type | None = None) -> Any:
        if obj is None:
            return self
        obj.refresh()
        return obj._values[self.name]

    def __set__(self, obj: RemoteCommandLog, value: Any) -> None:
        obj._values[self.name] = value


class RemoteCommandLog(CommandLog):
    """The peer's CommandLog, fetched on access; keeps the last snapshot once the peer is gone. Read-only here."""

    count = _Mirrored()
    non_finite = _Mirrored()
    enabled = _Mirrored()
    last = _Mirrored()
    min = _Mirrored()
    max = _Mirrored()

    def __init__(self, joint_names: tuple[str, ...], fetch: Callable[[], dict[str, Any] | None]) -> None:
        self._values: dict[str, Any] = {}
        self._fetch: Callable[[], dict[str, Any] | None] | None = None
        super().__init__(joint_names)
        self._fetch = fetch

    def refresh(self, snapshot: dict[str, Any] | None = None) -> None:
        """Fetch the peer's log now (or apply ``snapshot``); keep what we have if the peer is gone."""
        if snapshot is None and self._fetch is not None:
            snapshot = self._fetch()
        if snapshot is None:
            return
        values = self._values
        values["count"] = int(snapshot["count"])
        values["non_finite"] = int(snapshot["non_finite"])
        values["enabled"] = np.array(snapshot["enabled"], dtype=bool)
        for kind in ("last", "min", "max"):
            values[kind] = {k: np.array(v, dtype=np.float64) for k, v in snapshot[kind].items()}

    def snapshot(self) -> CommandLog:
        """A plain, local CommandLog holding the peer's log as of now."""
        self.refresh()
        out = CommandLog(self.joint_names)
        out.count, out.non_finite = self._values["count"], self._values["non_finite"]
        out.enabled = self._values["enabled"].copy()
        for kind in ("last", "min", "max"):
            setattr(out, kind, {k: v.copy() for k, v in self._values[kind].items()})
        return out

    def within(self, lower: dict[str, np.ndarray], upper: dict[str, np.ndarray]) -> list[str]:
        return self.snapshot().within(lower, upper)

    def record(self, idx: np.ndarray, **fields: np.ndarray) -> None:
        raise HardwareError("the DDS peer process records its commands; this log only mirrors it")

    def set_enabled(self, idx: np.ndarray, enabled: bool) -> None:
        raise HardwareError("the DDS peer process records its commands; this log only mirrors it")


class RemotePlant:
    """Read-only view of the peer's plant (for tests comparing the reported state with the physics)."""

    def __init__(self, device: DdsG1Device, joint_names: tuple[str, ...], dt: float) -> None:
        self._device = device
        self.joint_names = tuple(joint_names)
        self.dt = dt
        self._index = {n: i for i, n in enumerate(self.joint_names)}

    def joint_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        missing = [n for n in names if n not in self._index]
        if missing:
            raise HardwareError(f"plant has no joint(s) {missing}")
        return np.array([self._index[n] for n in names], dtype=np.int64)

    def read_joints(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        reply = self._device.request("plant", idx=[int(i) for i in idx])
        return np.array(reply["q"]), np.array(reply["dq"]), np.array(reply["tau"])

    def read_imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        reply = self._device.request("plant", idx=[])
        return np.array(reply["quat"]), np.array(reply["gyro"]), np.array(reply["accel"])

    @property
    def time(self) -> float:
        return float(self._device.request("plant", idx=[])["time"])

    def set_motor_command(
        self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray
    ) -> None:
        raise HardwareError("the DDS peer's plant is commanded over rt/lowcmd only")

    def step(self, n: int = 1) -> None:
        raise HardwareError("the DDS peer steps its plant in real time; use SimPair.advance (it sleeps)")
