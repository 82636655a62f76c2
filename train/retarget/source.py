"""The human motion a retarget starts from: named joint positions over time, in metres, in the project's frame.

Both readers produce a :class:`SourceMotion`: the BVH reader (:mod:`.bvh`, positions by forward kinematics) and the
keypoint reader (:mod:`.keypoints`, positions as captured). World frame: z up, x forward, y left, m. numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from g1stack.contract.errors import SpecError

MIN_FRAMES = 2
"""Fewest frames a source motion may have (velocities and stance need at least two)."""
MIN_DURATION_S = 0.5
"""Shortest source clip ``retarget`` takes, s: stance detection needs a few frames of each foot on the ground, and a
trainer's episode (its adaptive start bins are 1 s) needs something to track."""


@dataclass(frozen=True, eq=False)
class SourceMotion:
    """Named 3-D joint positions sampled at a fixed rate. Validated at construction (SpecError naming the field)."""

    joint_names: tuple[str, ...]
    """Name of each joint (unique)."""
    positions: np.ndarray
    """World joint positions, m, z up. Shape: (T, J, 3)."""
    fps: float
    """Frame rate, Hz (> 0)."""
    source: str = ""
    """Where it came from (file, format), recorded in the retargeted clip."""
    parents: tuple[int, ...] | None = None
    """Parent index of each joint (−1 for a root), when the source is a skeleton (BVH): bones for renders."""

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.joint_names)
        object.__setattr__(self, "joint_names", names)
        if not names or any(not n for n in names):
            raise SpecError("joint_names", "must be a non-empty list of non-empty names")
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise SpecError("joint_names", f"duplicate joint names {dupes}")
        pos = np.array(self.positions, dtype=np.float64, copy=True)
        if pos.ndim != 3 or pos.shape[1:] != (len(names), 3):
            raise SpecError("positions", f"has shape {pos.shape}, expected (T, {len(names)}, 3) (T × joints × xyz)")
        if pos.shape[0] < MIN_FRAMES:
            raise SpecError("positions", f"{pos.shape[0]} frame(s): a clip needs at least {MIN_FRAMES} frames")
        bad = ~np.isfinite(pos)
        if bad.any():
            t, j, _ = (int(i) for i in np.argwhere(bad)[0])
            raise SpecError(
                "positions",
                f"not finite at frame {t}, joint {names[j]!r} "
                f"({int(bad.any(axis=-1).sum())} joint sample(s) in all); fill or cut missing frames",
            )
        pos.flags.writeable = False
        object.__setattr__(self, "positions", pos)
        fps = float(self.fps)
        if not (math.isfinite(fps) and fps > 0.0):
            raise SpecError("fps", f"must be a number > 0 Hz, got {self.fps!r}")
        object.__setattr__(self, "fps", fps)
        if self.parents is not None:
            parents = tuple(int(p) for p in self.parents)
            if len(parents) != len(names) or any(p < -1 or p >= len(names) for p in parents):
                raise SpecError("parents", f"must give one parent index in [-1, {len(names)}) per joint")
            object.__setattr__(self, "parents", parents)

    @property
    def bones(self) -> tuple[tuple[int, int], ...]:
        """``(joint, parent)`` index pairs (empty without ``parents``)."""
        if self.parents is None:
            return ()
        return tuple((j, p) for j, p in enumerate(self.parents) if p >= 0)

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def duration_s(self) -> float:
        """Time of the last frame, s: (T − 1) / fps."""
        return (self.num_frames - 1) / self.fps

    def index(self, name: str) -> int:
        """Index of joint ``name``; SpecError listing the joints if there is none."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise SpecError(
                "joint_names", f"the source has no joint {name!r} (joints: {', '.join(self.joint_names)})"
            ) from None

    def joint(self, name: str) -> np.ndarray:
        """Positions of one joint, m. Shape: (T, 3)."""
        return self.positions[:, self.index(name)]

    def joints(self, names: Sequence[str]) -> np.ndarray:
        """Positions of several joints, m. Shape: (T, len(names), 3)."""
        return self.positions[:, [self.index(n) for n in names]]

    def slice_time(self, start_s: float = 0.0, end_s: float | None = None) -> SourceMotion:
        """Frames with ``start_s ≤ t ≤ end_s`` (s from the first frame); SpecError when fewer than 2 remain."""
        t = np.arange(self.num_frames) / self.fps
        end = t[-1] if end_s is None else end_s
        keep = np.flatnonzero((t >= start_s - 1e-9) & (t <= end + 1e-9))
        if keep.size < MIN_FRAMES:
            raise SpecError(
                "positions",
                f"the time range {start_s:g}…{end:g} s holds {keep.size} frame(s) of a "
                f"{self.duration_s:.3f} s clip; at least {MIN_FRAMES} are needed",
            )
        return SourceMotion(
            self.joint_names, self.positions[keep[0] : keep[-1] + 1], self.fps, self.source, self.parents
        )

    def resample(self, fps: float) -> SourceMotion:
        """The motion at another rate (linear interpolation), spanning the same time: frame k at k / fps."""
        from g1stack.contract.motion import resample_times

        position = resample_times(self.num_frames, self.fps, float(fps))
        i0 = np.floor(position).astype(np.int64)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = (position - i0)[:, None, None]
        pos = self.positions[i0] * (1.0 - w) + self.positions[i1] * w
        return SourceMotion(self.joint_names, pos, fps, self.source, self.parents)
