"""The backend registry: name → "module:Class", imported lazily, so a missing SDK breaks only its backend.

``open_backend(profile)`` builds a backend from a profile (see profile.py); ``simulated_pair(name, …)`` builds
the backend together with its simulated device for tests and ``g1stack hw selftest``.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.profile import BackendProfile, load_profile
from g1stack.hw_drivers.types import BackendUnavailable, HardwareError

if TYPE_CHECKING:
    from g1stack.hw_drivers.simulated.pair import SimPair


@dataclass(frozen=True)
class BackendEntry:
    name: str
    target: str
    """``"package.module:Class"`` of the backend."""
    simulated: str
    """``"package.module:function"`` building a SimPair for this backend (tests, selftest)."""
    extra: str | None
    """The pip extra that installs the backend's dependencies (None: core dependencies only)."""
    requires: tuple[str, ...]
    """Importable module names the backend needs."""
    description: str


_HW = "g1stack.hw_drivers"
_BACKENDS: dict[str, BackendEntry] = {}


def register_backend(entry: BackendEntry) -> None:
    """Add a backend; a duplicate name is an error (never silently replaced)."""
    if entry.name in _BACKENDS:
        raise HardwareError(f"backend {entry.name!r} is already registered ({_BACKENDS[entry.name].target})")
    _BACKENDS[entry.name] = entry


for _entry in (
    BackendEntry("sim", f"{_HW}.backends.sim:SimBackend", f"{_HW}.backends.sim:simulated_pair", "sim", ("mujoco",),
                 "MuJoCo G1 in real time or lock-step (PD at every physics step, latency, noise, elastic band)"),
    BackendEntry("unitree_dds", f"{_HW}.backends.unitree_dds:UnitreeDdsBackend",
                 f"{_HW}.simulated.dds_g1:simulated_pair", "dds", ("cyclonedds",),
                 "the real G1 low-level interface: rt/lowcmd and rt/lowstate over Cyclone DDS 0.10"),
    BackendEntry("can", f"{_HW}.backends.can_mit:CanMitBackend", f"{_HW}.simulated.can_motors:simulated_pair", "can",
                 ("can",), "MIT-protocol motors (original, CubeMars AK, Damiao DM) over python-can"),
    BackendEntry("serial", f"{_HW}.backends.serial_gom8010:GoM8010Backend",
                 f"{_HW}.simulated.gom8010_bus:simulated_pair", "serial", ("serial",),
                 "Unitree GO-M8010-6 motors on RS-485 ports via pyserial"),
    BackendEntry("dynamixel", f"{_HW}.backends.dynamixel:DynamixelBackend",
                 f"{_HW}.simulated.dynamixel_bus:simulated_pair", "dynamixel", ("dynamixel_sdk", "serial"),
                 "Dynamixel Protocol 2.0 servos (X series) via dynamixel-sdk"),
    BackendEntry("composite", f"{_HW}.backends.composite:CompositeBackend",
                 f"{_HW}.backends.composite:simulated_pair", None, (),
                 "several backends joined into one robot (e.g. body on DDS, hands on Dynamixel)"),
):  # fmt: skip
    register_backend(_entry)


def backend_names() -> tuple[str, ...]:
    return tuple(_BACKENDS)


def backend_entry(name: str) -> BackendEntry:
    try:
        return _BACKENDS[name]
    except KeyError:
        raise HardwareError(f"unknown backend {name!r}; known: {', '.join(_BACKENDS)}") from None


def missing_requirements(name: str) -> list[str]:
    """Modules the backend needs that are not installed (empty = usable)."""
    return [m for m in backend_entry(name).requires if importlib.util.find_spec(m) is None]


INSTALL_NOTES: dict[str, str] = {"unitree_dds": ".g1stack-no-dds"}
"""Backend → the file in the environment's prefix where `make install` says why it left the backend out."""


def unavailable_reason(name: str) -> str | None:
    """Why the backend cannot be used here and how to enable it, in one line (None: usable).

    The install's own note (INSTALL_NOTES, e.g. "DDS is off: … cannot be installed without root …") is the hint
    where there is one; else the pip extra to install."""
    missing = missing_requirements(name)
    if not missing:
        return None
    entry = backend_entry(name)
    note = Path(sys.prefix) / INSTALL_NOTES[name] if name in INSTALL_NOTES else None
    if note is not None and note.is_file():
        hint = note.read_text(encoding="utf-8").strip()
    elif entry.extra == "dds":
        hint = "scripts/install_cyclonedds.sh builds it (cyclonedds 0.10.2 against Debian's cyclonedds-dev)"
    else:
        hint = f"pip install 'g1stack[{entry.extra}]'" if entry.extra else "reinstall g1stack"
    return f"backend {name!r} needs {', '.join(missing)}, which is not installed: {hint}"


def _load(target: str, name: str) -> Any:
    module_name, _, attr = target.partition(":")
    reason = unavailable_reason(name)
    if reason is not None:
        raise BackendUnavailable(reason)
    module = importlib.import_module(module_name)
    return getattr(module, attr)


def backend_class(name: str) -> type[HardwareBackend]:
    """The backend class (imports its module and SDK now)."""
    cls: type[HardwareBackend] = _load(backend_entry(name).target, name)
    return cls


def open_backend(profile: str | os.PathLike[str] | dict[str, Any] | BackendProfile) -> HardwareBackend:
    """Build (not configure) the backend a profile describes."""
    parsed = profile if isinstance(profile, BackendProfile) else load_profile(profile)
    return backend_class(parsed.backend).from_profile(parsed)


def simulated_pair(name: str, **kwargs: Any) -> SimPair:
    """The backend ``name`` wired to its simulated device (see each device module for the keyword options)."""
    pair: SimPair = _load(backend_entry(name).simulated, name)(**kwargs)
    return pair
