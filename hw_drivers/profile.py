"""Backend profiles: which backend, which joints, which limits, and the backend's own options, from YAML.

A profile file (see configs/hw/)::

    backend: can                 # registry name (g1stack hw list)
    robot: g1_29dof              # joint limits come from this RobotSpec …
    joints: [left_hip_pitch_joint, left_knee_joint]   # … for these joints (default: all of the robot's)
    extra_joints:                # joints the robot spec does not know (a gripper, a home-built arm)
      left_gripper_joint: {lower: 0.0, upper: 1.2, velocity: 6.0, effort: 3.0}
    limits: {kp_max: 500.0, kd_max: 50.0}             # optional overrides, N·m/rad and N·m·s/rad
    timing: {read_timeout_s: 0.005, stale_after_s: 0.05, damping_kd: 2.0}
    options: { … }               # the backend's own settings (bus, ports, ids, directions, offsets, motors)

Every key is checked: an unknown key is an error naming where it is, never silently ignored.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np

from g1stack.contract.dataclass_io import Range, check_fields, from_mapping
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.hw_drivers.base import BackendTiming
from g1stack.hw_drivers.types import HardwareError, JointLimits
from g1stack.yaml_io import read_yaml

T = TypeVar("T")

_PROFILE_KEYS = {"backend", "robot", "joints", "extra_joints", "limits", "timing", "options"}


@dataclass(frozen=True)
class ExtraJoint:
    """Limits of a joint outside the robot spec (rad, rad/s, N·m)."""

    lower: Annotated[float, Range(unit="rad")]
    upper: Annotated[float, Range(unit="rad")]
    velocity: Annotated[float, Range(ge=0.0, unit="rad/s")]
    effort: Annotated[float, Range(ge=0.0, unit="N·m")]

    def __post_init__(self) -> None:
        check_fields(self)  # a ValueError: parse_options puts the file and the joint in front


@dataclass(frozen=True)
class LimitOverrides:
    """The profile's ``limits:``: gain caps of every joint, over JointLimits' defaults."""

    kp_max: Annotated[float, Range(ge=0.0, unit="N·m/rad")] = JointLimits.DEFAULT_KP_MAX
    kd_max: Annotated[float, Range(ge=0.0, unit="N·m·s/rad")] = JointLimits.DEFAULT_KD_MAX

    def __post_init__(self) -> None:
        check_fields(self)  # a ValueError: parse_options puts the file and "limits" in front


@dataclass(frozen=True)
class BackendProfile:
    """A parsed profile. ``options`` is left as a mapping for the backend to parse with :func:`parse_options`."""

    backend: str
    limits: JointLimits
    timing: BackendTiming = field(default_factory=BackendTiming)
    options: dict[str, Any] = field(default_factory=dict)
    source: str = "<dict>"
    """Where the profile came from (file path), for error messages."""
    robot: str = "g1_29dof"
    """The profile's robot variant (``robot:``); backends that check the variant on the bus default to it."""

    @contextmanager
    def naming_errors(self) -> Iterator[None]:
        """Inside, a HardwareError (building the backend from this profile) is raised again led by ``source``."""
        try:
            yield
        except HardwareError as exc:
            raise HardwareError(f"{self.source}: {exc}") from None


def parse_options(cls: type[T], raw: Any, where: str) -> T:
    """Build dataclass ``cls`` from a mapping, strictly (contract.dataclass_io): unknown keys, missing keys and
    wrong types are HardwareErrors; ``where`` prefixes every message (e.g. ``"configs/hw/can.yaml: options"``)."""
    return from_mapping(cls, raw, where, error=HardwareError)


def load_profile(source: str | os.PathLike[str] | dict[str, Any], *, base_dir: Path | None = None) -> BackendProfile:
    """Parse a profile from a YAML file or an already-loaded mapping."""
    if isinstance(source, dict):
        raw, where = source, "<profile>"
    else:
        path = Path(source).expanduser()
        raw = read_yaml(path, error=HardwareError, what="profile")
        where = str(path)
    if not isinstance(raw, dict):
        raise HardwareError(f"{where}: a profile is a mapping with a 'backend' key")
    unknown = sorted(set(raw) - _PROFILE_KEYS)
    if unknown:
        raise HardwareError(f"{where}: unknown key(s) {unknown}; known: {sorted(_PROFILE_KEYS)}")
    backend = raw.get("backend")
    if not isinstance(backend, str):
        raise HardwareError(f"{where}: 'backend' must name a backend (see `g1stack hw list`)")
    try:
        robot = g1_robot_spec(raw.get("robot", "g1_29dof"))
    except ValueError as exc:
        raise HardwareError(f"{where}: robot: {exc}") from None
    joints = raw.get("joints")
    if joints is not None and (not isinstance(joints, list) or not all(isinstance(j, str) for j in joints)):
        raise HardwareError(f"{where}: joints must be a list of joint names")
    limits = _limits(robot, joints, raw, where)
    timing = parse_options(BackendTiming, raw.get("timing", {}), f"{where}: timing")
    options = raw.get("options", {})
    if not isinstance(options, dict):
        raise HardwareError(f"{where}: options must be a mapping")
    return BackendProfile(
        backend=backend, limits=limits, timing=timing, options=options, source=where, robot=robot.variant
    )


def _limits(robot: RobotSpec, joints: list[str] | None, raw: dict[str, Any], where: str) -> JointLimits:
    extra_raw = raw.get("extra_joints", {}) or {}
    if not isinstance(extra_raw, dict):
        raise HardwareError(f"{where}: extra_joints must map joint names to limits")
    extra = {n: parse_options(ExtraJoint, v, f"{where}: extra_joints.{n}") for n, v in extra_raw.items()}
    clash = sorted(set(extra) & set(robot.joint_names))
    if clash:
        raise HardwareError(f"{where}: extra_joints {clash} are already joints of {robot.variant}")
    names = tuple(joints) if joints else robot.joint_names
    unknown = [n for n in names if n not in extra and n not in robot.joint_names]
    if unknown:
        raise HardwareError(f"{where}: joints {unknown} are neither joints of {robot.variant} nor in extra_joints")
    overrides = parse_options(LimitOverrides, raw.get("limits", {}), f"{where}: limits")

    def figure(name: str, attr: str) -> float:
        return getattr(extra[name], attr) if name in extra else float(getattr(robot.joint(name), attr))

    return JointLimits(
        joint_names=names,
        lower=np.array([figure(n, "lower") for n in names]),
        upper=np.array([figure(n, "upper") for n in names]),
        velocity=np.array([figure(n, "velocity") for n in names]),
        effort=np.array([figure(n, "effort") for n in names]),
        kp_max=np.full(len(names), overrides.kp_max),
        kd_max=np.full(len(names), overrides.kd_max),
    )
