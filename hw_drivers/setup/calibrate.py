"""``g1stack hw calibrate``: zero offsets and joint limits measured by moving each joint by hand.

The backend is configured but never activated: no motor is enabled, every shaft turns freely, and the tool only
reads. For each joint:

1. the user holds the joint at its zero pose (the pose the robot model calls 0 rad, or ``zero_pose`` rad) and
   confirms; the median of a few readings is ``q0``;
2. the user moves the joint slowly to both ends of its range and confirms; every reading on the way is kept.

The backends report ``q = mounting(raw) + zero_offset``, so with the profile's current offset ``z`` the new one
is ``z' = z + zero_pose − q0``, and a reading ``q`` becomes ``q − q0 + zero_pose``: the measured range is
``[min − q0, max − q0] + zero_pose``. The new ``zero_offset`` goes into the joint's motor entry; the range goes
into ``extra_joints`` for joints the profile declares there. A robot-model joint keeps the model's limits (a
profile cannot widen them), so its measured range is checked against them instead.

Refusals (HardwareError; the profile is not touched): a profile that does not parse or has no motor table, a bus
that does not answer (configure fails), a joint without valid readings, a joint that barely moved, and a
robot-model joint moved past its limit by more than ``tolerance`` (a wrong direction or a wrong offset in the
profile, or a mechanism that does not match the model).

The user is a :class:`Hand`: :class:`KeyboardHand` asks at the terminal; :class:`PlantHand` moves a simulated
device's plant instead, which is how the tests (and ``--simulated`` runs) drive the whole procedure.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import yaml

from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.plant import JointSpacePlant
from g1stack.hw_drivers.profile import BackendProfile, load_profile
from g1stack.hw_drivers.setup.profile_edit import Edit, apply_edits, motor_entries, unified_diff
from g1stack.hw_drivers.types import HardwareError

ZERO_SAMPLES = 5
"""Readings whose median is the zero pose."""
MIN_RANGE_RAD = 0.05
"""A sweep narrower than this, rad, is refused as "the joint barely moved"."""
DEFAULT_TOLERANCE_RAD = 0.05
"""How far past a robot-model limit a sweep may go before it is refused, rad."""
CALIBRATABLE = ("dynamixel", "serial", "can")


class Hand(Protocol):
    """Whoever moves the joints."""

    def pose_zero(self, joint: str, zero_pose: float) -> None:
        """Return once ``joint`` is held at its zero pose."""
        ...

    def sweep(self, joint: str) -> Iterator[None]:
        """Yield after each bit of motion (the tool reads then); stop when the joint has been to both ends."""
        ...


@dataclass
class KeyboardHand:
    """A person at the terminal: prompts on ``say``, Enter on ``ask``; the sweep runs until Enter."""

    ask: Callable[[str], str] = field(default=lambda prompt: input(prompt))  # looked up when called
    say: Callable[[str], None] = print
    period_s: float = 0.02
    """Time between readings during a sweep, s."""
    live: Callable[[str], None] = field(default=lambda text: print(f"\r{text}", end="", file=sys.stderr, flush=True))

    def pose_zero(self, joint: str, zero_pose: float) -> None:
        self.ask(f"{joint}: hold it at its zero pose ({zero_pose:+.3f} rad in the robot model), then press Enter. ")

    def sweep(self, joint: str) -> Iterator[None]:
        done = threading.Event()
        prompt = f"{joint}: move it slowly to both ends of its range, then press Enter. "

        def wait_for_enter() -> None:
            self.ask(prompt)
            done.set()

        threading.Thread(target=wait_for_enter, daemon=True).start()
        while not done.is_set():
            time.sleep(self.period_s)
            yield
        self.live("\n")


@dataclass
class PlantHand:
    """Moves a simulated device's plant joints (a JointSpacePlant: its ``q``/``dq`` arrays) instead of a person.

    ``zero[joint]``: the plant angle of the zero pose; ``sweep_to[joint] = (lo, hi)``: the plant angles of the two
    ends the sweep reaches (zero → lo → hi → zero, ``steps`` readings per leg).
    """

    plant: JointSpacePlant
    zero: dict[str, float]
    sweep_to: dict[str, tuple[float, float]]
    steps: int = 20

    def _set(self, joint: str, q: float) -> None:
        plant = self.plant
        i = int(plant.joint_index([joint])[0])
        with plant._lock:  # the device thread reads the plant
            plant.q[i], plant.dq[i] = q, 0.0

    def pose_zero(self, joint: str, zero_pose: float) -> None:
        self._set(joint, self.zero.get(joint, zero_pose))

    def sweep(self, joint: str) -> Iterator[None]:
        lo, hi = self.sweep_to[joint]
        q0 = self.zero.get(joint, 0.0)
        path = np.concatenate([np.linspace(q0, lo, self.steps), np.linspace(lo, hi, 2 * self.steps),
                               np.linspace(hi, q0, self.steps)])  # fmt: skip
        for q in path:
            self._set(joint, float(q))
            yield


@dataclass(frozen=True)
class JointCalibration:
    """What was measured for one joint, rad."""

    joint: str
    old_offset: float
    new_offset: float
    lower: float
    """Measured range, in the calibrated frame."""
    upper: float
    model_limits: tuple[float, float] | None
    """The robot model's (lower, upper) for a model joint; None for an extra joint (its range is written)."""

    def line(self) -> str:
        where = "written to extra_joints" if self.model_limits is None else (
            f"model limits [{self.model_limits[0]:+.3f}, {self.model_limits[1]:+.3f}]")  # fmt: skip
        return (f"{self.joint:<28} zero_offset {self.old_offset:+.4f} → {self.new_offset:+.4f}   "
                f"range [{self.lower:+.4f}, {self.upper:+.4f}] ({where})")  # fmt: skip


@dataclass(frozen=True)
class CalibrationResult:
    joints: tuple[JointCalibration, ...]
    diff: str
    """``diff -u`` of the profile ("" when nothing changes)."""
    written: bool
    kept_layout: bool


def _joint_reading(backend: HardwareBackend, joint: str) -> float:
    state = backend.read()
    i = state.joint_names.index(joint)
    if int(state.joint_fault[i]) != 0:
        from g1stack.hw_drivers.types import JointFault

        raise HardwareError(f"calibrate: {joint}: no valid reading ({JointFault(int(state.joint_fault[i])).name})")
    return float(state.q[i])


def calibrate_profile(
    path: str | os.PathLike[str],
    hand: Hand,
    *,
    joints: tuple[str, ...] | None = None,
    zero_pose: dict[str, float] | None = None,
    tolerance: float = DEFAULT_TOLERANCE_RAD,
    dry_run: bool = False,
    confirm: Callable[[str], bool] | None = None,
    open_backend: Callable[[BackendProfile], HardwareBackend] | None = None,
) -> CalibrationResult:
    """Measure ``joints`` (default: every joint of the profile) and write the result into the profile at ``path``.

    ``confirm(diff) -> bool`` is asked before writing (None: write); ``open_backend(profile) -> backend`` builds the
    backend (default: the registry's). Nothing is written when ``dry_run``, when ``confirm`` says no, or when any
    joint is refused.
    """
    from g1stack.contract.g1_constants import g1_robot_spec

    path = Path(path)
    profile = load_profile(path)  # a profile that does not parse is refused here
    if profile.backend not in CALIBRATABLE:
        raise HardwareError(
            f"calibrate: {path} is a {profile.backend!r} profile; calibrate edits the motor table of a "
            f"{', '.join(CALIBRATABLE)} profile"
        )
    text = path.read_text()
    raw = yaml.safe_load(text)
    entries = motor_entries(raw)
    extra = set((raw.get("extra_joints") or {}).keys())
    names = tuple(joints) if joints else profile.limits.joint_names
    unknown = [j for j in names if j not in profile.limits.joint_names]
    if unknown:
        raise HardwareError(f"calibrate: {unknown} are not joints of {path}; it has {list(profile.limits.joint_names)}")
    missing = [j for j in names if j not in entries]
    if missing:
        raise HardwareError(f"calibrate: {path} has no motor entry (with a joint: key) for {missing}")
    zero_pose = dict(zero_pose or {})
    robot = g1_robot_spec(profile.robot)
    if open_backend is None:
        from g1stack.hw_drivers.registry import open_backend as registry_open_backend

        open_backend = registry_open_backend
    backend = open_backend(profile)
    results = []
    try:
        backend.configure()  # a bus that does not answer is refused here; nothing is activated
        for joint in names:
            pose = float(zero_pose.get(joint, 0.0))
            hand.pose_zero(joint, pose)
            q0 = statistics.median(_joint_reading(backend, joint) for _ in range(ZERO_SAMPLES))
            seen = [q0]
            for _ in hand.sweep(joint):
                seen.append(_joint_reading(backend, joint))
                if isinstance(hand, KeyboardHand):
                    hand.live(f"{joint}: q {seen[-1] - q0 + pose:+.4f}  range [{min(seen) - q0 + pose:+.4f}, "
                              f"{max(seen) - q0 + pose:+.4f}] rad")  # fmt: skip
            old = float(entries[joint].get("zero_offset", 0.0))
            lower, upper = min(seen) - q0 + pose, max(seen) - q0 + pose
            limits = None
            if joint not in extra and joint in robot.joint_names:
                spec = robot.joint(joint)
                limits = (float(spec.lower), float(spec.upper))
            results.append(JointCalibration(joint, old, old + pose - q0, lower, upper, limits))
    finally:
        backend.close()
    _check(results, tolerance)
    edits = []
    for r in results:
        edits.append(Edit(("motor", r.joint), "zero_offset", r.new_offset))
        if r.model_limits is None:
            edits += [
                Edit(("extra_joint", r.joint), "lower", r.lower),
                Edit(("extra_joint", r.joint), "upper", r.upper),
            ]
    edited = apply_edits(text, edits, str(path))
    new_raw = yaml.safe_load(edited.text)
    load_profile(new_raw)  # the edited profile must still be a valid one
    diff = unified_diff(text, edited.text, str(path))
    written = False
    if not dry_run and diff and (confirm is None or confirm(diff)):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        with os.fdopen(fd, "w") as f:
            f.write(edited.text)
        os.replace(tmp, path)
        written = True
    return CalibrationResult(tuple(results), diff, written, edited.kept_layout)


def _check(results: list[JointCalibration], tolerance: float) -> None:
    problems = []
    for r in results:
        if r.upper - r.lower < MIN_RANGE_RAD:
            problems.append(f"{r.joint} barely moved (range {r.upper - r.lower:.4f} rad < {MIN_RANGE_RAD}): move it "
                            "to both ends of its range")  # fmt: skip
        elif r.model_limits is not None:
            lo, hi = r.model_limits
            if r.lower < lo - tolerance or r.upper > hi + tolerance:
                problems.append(
                    f"{r.joint} moved past its limit: measured [{r.lower:+.4f}, {r.upper:+.4f}] rad, the robot model "
                    f"allows [{lo:+.4f}, {hi:+.4f}] (± {tolerance}); check the motor's direction and the zero pose"
                )
    if problems:
        raise HardwareError("calibrate: nothing was written: " + "; ".join(problems))
