"""A reference motion baked into the policy's ONNX graph, read through a ``time_step`` input (contract v2).

BeyondMimic and mjlab export their tracking policies with the whole reference clip inside the graph: a second input
``time_step`` (shape (1, 1)) indexes the clip, clamped to its last frame, and extra outputs return that frame's joint
positions and velocities and the tracked bodies' world poses. Such a policy has no motion file; its PolicySpec says
how deploy feeds the time step and reads the reference back with an ``OnnxReferenceSpec`` instead of a MotionRef.

The conventions a deploy stack must get right, each a field below:

- which step's reference the observation pairs with (``pairing``). Both supported conventions give the observation
  of tick k the reference of step ``start_step + k`` (what training paired); they differ in the time step fed:
  ``previous_call`` (BeyondMimic's motion_tracking_controller): one priming call at reset feeds ``start_step``, the
  call of tick k feeds ``start_step + k + 1`` and its outputs are the next tick's reference; ``same_call``: the call
  of tick k feeds ``start_step + k``;
- what happens past the clip's end (``past_end``): ``hold_last``, the exporters' clamp;
- which body is the anchor (``anchor_body``, one of ``body_names``: often ``torso_link``, not the pelvis);
- how the heading is aligned at start (``heading``): ``align_start_yaw`` rotates the reference about world z so its
  first anchor yaw equals the robot's at reset (the reference's first-frame yaw and the robot's start yaw both
  removed); ``none`` uses the world frame of the clip as it is (a simulator that starts the robot on the clip).

stdlib only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from g1stack.contract.errors import SpecError

PAIRINGS = ("previous_call", "same_call")
"""Supported ``pairing`` conventions (see the module text)."""
PAST_END = ("hold_last",)
"""Supported ``past_end`` behaviours."""
HEADINGS = ("align_start_yaw", "none")
"""Supported ``heading`` alignments."""


def _name(field: str, value: object) -> str:
    if not isinstance(value, str) or not value:
        raise SpecError(f"onnx_reference.{field}", f"must be a non-empty string, got {value!r}")
    return value


def _choice(field: str, value: object, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise SpecError(f"onnx_reference.{field}", f"{value!r} is not supported; one of {', '.join(choices)}")
    return str(value)


@dataclass(frozen=True)
class OnnxReferenceSpec:
    """How a policy's graph holds its reference motion, and how deploy reads it (see the module text)."""

    time_step_input: str
    """Graph input fed the time step, shape (1, 1) (float32 or int64, as the graph declares)."""
    joint_pos_output: str
    """Graph output: reference joint positions, rad, policy joint order. Shape: (1, num_joints)."""
    joint_vel_output: str
    """Graph output: reference joint velocities, rad/s, policy joint order. Shape: (1, num_joints)."""
    body_pos_output: str
    """Graph output: tracked bodies' positions in the clip's world frame, m. Shape: (1, num_bodies, 3)."""
    body_quat_output: str
    """Graph output: tracked bodies' orientations, unit (w, x, y, z), body → world. Shape: (1, num_bodies, 4)."""
    body_names: tuple[str, ...]
    """The bodies of the body outputs, in their order."""
    anchor_body: str
    """The anchor body (one of ``body_names``) the anchor observation terms read."""
    num_frames: int
    """Frames in the baked clip; a time step past the last one is clamped to it."""
    start_step: int
    """Time step of the first tick (0: the clip's start)."""
    pairing: str
    """``previous_call`` or ``same_call`` (see the module text)."""
    past_end: str
    """``hold_last``: past the end the graph returns the last frame and deploy reports the motion finished."""
    heading: str
    """``align_start_yaw`` or ``none``."""

    def __post_init__(self) -> None:
        for field in ("time_step_input", "joint_pos_output", "joint_vel_output", "body_pos_output", "body_quat_output"):
            _name(field, getattr(self, field))
        if not isinstance(self.body_names, tuple | list) or not self.body_names:
            raise SpecError("onnx_reference.body_names", f"must list the bodies, got {self.body_names!r}")
        names = tuple(_name(f"body_names[{i}]", n) for i, n in enumerate(self.body_names))
        if len(set(names)) != len(names):
            raise SpecError("onnx_reference.body_names", f"names a body twice: {list(names)}")
        object.__setattr__(self, "body_names", names)
        if self.anchor_body not in names:
            raise SpecError("onnx_reference.anchor_body", f"{self.anchor_body!r} is not among body_names {list(names)}")
        for field, minimum in (("num_frames", 1), ("start_step", 0)):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise SpecError(f"onnx_reference.{field}", f"must be an integer >= {minimum}, got {value!r}")
        if self.start_step >= self.num_frames:
            raise SpecError(
                "onnx_reference.start_step", f"{self.start_step} is past the clip's last frame ({self.num_frames - 1})"
            )
        _choice("pairing", self.pairing, PAIRINGS)
        _choice("past_end", self.past_end, PAST_END)
        _choice("heading", self.heading, HEADINGS)

    @property
    def anchor_index(self) -> int:
        """Row of the anchor body in the body outputs."""
        return self.body_names.index(self.anchor_body)

    @property
    def num_ticks(self) -> int:
        """Ticks from ``start_step`` to the clip's last frame, inclusive."""
        return self.num_frames - self.start_step

    def time_step_fed(self, tick: int) -> int:
        """The time step the call of ``tick`` feeds (ticks count from 0 after reset)."""
        return self.start_step + tick + (1 if self.pairing == "previous_call" else 0)

    def duration_s(self, control_dt: float) -> float:
        """Length of the clip from ``start_step``, s, at one frame per policy tick."""
        if not (math.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be > 0 s, got {control_dt!r}")
        return (self.num_ticks - 1) * control_dt
