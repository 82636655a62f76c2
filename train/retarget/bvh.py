"""BVH reader: the skeleton (hierarchy, offsets, channel orders), per-frame local rotations, and world joint
positions by forward kinematics.

A BVH file has a ``HIERARCHY`` part (``ROOT``/``JOINT`` blocks with an ``OFFSET`` from the parent, a ``CHANNELS``
list, ``End Site`` leaves) and a ``MOTION`` part (``Frames: N``, ``Frame Time: dt``, then N lines of numbers, one per
channel in hierarchy order). Conventions used here (those of the CMU conversion, Blender and MotionBuilder):

- Rotation channels are Euler angles in degrees applied in the order listed: ``Zrotation Yrotation Xrotation``
  means ``R = Rz(z) · Ry(y) · Rx(x)`` (intrinsic), and a joint's world rotation is ``R_parent_world · R_local``.
- A joint's position is ``p_parent + R_parent_world · (offset + position channels)``; position channels (usually
  only on the root) add to the offset.
- ``End Site`` leaves become joints named ``<parent>_end`` with no channels (toe and finger tips).

World frame conversion: BVH files are usually Y-up; :data:`UP_AXES` maps them into the project's frame (z up, x
forward, y left, right-handed) by a proper rotation, so a subject facing +z in a Y-up file faces +x. Units: file
units × ``unit_m`` = metres (the CMU clips: 1 unit = 1/0.45 inch, ``unit_m`` = 0.0254 / 0.45 ≈ 0.0564).

Errors are :class:`BvhError` with ``file:line`` and the joint or channel named. numpy only.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from g1stack.contract.dataclass_io import Range, check_number, parse_float
from g1stack.contract.errors import G1StackError
from g1stack.train.retarget.source import SourceMotion

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
"""Channels a BVH file may use (case-sensitive, as the format defines them)."""

UP_AXES: dict[str, np.ndarray] = {
    # rows: world x, y, z as combinations of file x, y, z (rotation matrices, det = +1)
    "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),  # file z → world x, x → y, y → z
    "z": np.eye(3),
}
"""File frame → world frame for a file whose up axis is y (most BVH) or z (already the project's frame)."""

CMU_UNIT_M = 0.0254 / 0.45
"""Metres per unit of the CMU BVH conversion: the ASF ``length 0.45`` (units are 0.45 in), ≈ 0.05644 m."""

END_SITE_SUFFIX = "_end"


class BvhError(G1StackError, ValueError):
    """A BVH file cannot be read; the message starts with ``file:line`` and names the joint or channel."""


_SECONDS = Range(gt=0.0, unit="s")


def _bvh_error(field: str, message: str) -> BvhError:
    return BvhError(f"{field}: {message}")


@dataclass(frozen=True, eq=False)
class BvhSkeleton:
    """Joints of a BVH hierarchy in file order (parents before children). Shapes: J joints."""

    names: tuple[str, ...]
    """Joint names (End Sites as ``<parent>_end``), unique."""
    parents: np.ndarray
    """Parent index of each joint, −1 for the root. Shape: (J,), int."""
    offsets: np.ndarray
    """Offset of each joint from its parent in the parent's frame, file units, file axes. Shape: (J, 3)."""
    channels: tuple[tuple[str, ...], ...]
    """Channel names of each joint, in file order (empty for End Sites)."""

    def __post_init__(self) -> None:
        j = len(self.names)
        if len(set(self.names)) != j:
            dupes = sorted({n for n in self.names if self.names.count(n) > 1})
            raise BvhError(f"duplicate joint names {dupes}")
        if self.parents.shape != (j,) or self.offsets.shape != (j, 3) or len(self.channels) != j:
            raise BvhError(
                f"skeleton arrays disagree: {j} names, parents {self.parents.shape}, "
                f"offsets {self.offsets.shape}, {len(self.channels)} channel lists"
            )
        if j and (self.parents[0] != -1 or np.any(self.parents[1:] >= np.arange(1, j)) or np.any(self.parents[1:] < 0)):
            raise BvhError("joints must come after their parent, with a single root first")

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def index(self, name: str) -> int:
        """Index of joint ``name``; BvhError listing the joints if there is none."""
        try:
            return self.names.index(name)
        except ValueError:
            raise BvhError(f"the skeleton has no joint {name!r} (joints: {', '.join(self.names)})") from None


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """A BVH clip: skeleton, frame time and channel values, with FK in metres in the world frame (z up)."""

    skeleton: BvhSkeleton
    frame_time: float
    """Seconds per frame (> 0)."""
    values: np.ndarray
    """Channel values per frame, in file order: degrees for rotations, file units for positions. Shape: (T, C)."""
    unit_m: float = 1.0
    """Metres per file unit (> 0)."""
    up: str = "y"
    """Up axis of the file: ``"y"`` or ``"z"`` (see :data:`UP_AXES`)."""
    path: str = ""
    """File it was read from (for messages)."""
    _fk: dict[str, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        check_number(self.frame_time, _SECONDS, f"{self.path}: Frame Time", _bvh_error)
        check_number(self.unit_m, Range(gt=0.0, unit="m per file unit"), "unit_m", _bvh_error)
        if self.up not in UP_AXES:
            raise BvhError(f"up must be one of {sorted(UP_AXES)}, got {self.up!r}")
        if self.values.ndim != 2 or self.values.shape[1] != self.skeleton.num_channels:
            raise BvhError(
                f"{self.path}: values have shape {self.values.shape}, expected "
                f"(T, {self.skeleton.num_channels}) (one column per channel)"
            )

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second, 1 / frame_time."""
        return 1.0 / self.frame_time

    def local_rotations(self) -> np.ndarray:
        """Rotation of each joint relative to its parent, file axes (Euler channels composed in file order).

        Shape: (T, J, 3, 3); identity for joints without rotation channels.
        """
        sk = self.skeleton
        out = np.tile(np.eye(3), (self.num_frames, sk.num_joints, 1, 1))
        col = 0
        for j, chans in enumerate(sk.channels):
            for name in chans:
                if name.endswith("rotation"):
                    out[:, j] = out[:, j] @ _axis_rotation(name[0], np.radians(self.values[:, col]))
                col += 1
        return out

    def local_translations(self) -> np.ndarray:
        """Translation of each joint in its parent's frame: offset + position channels, file units, file axes.

        Shape: (T, J, 3).
        """
        sk = self.skeleton
        out = np.tile(sk.offsets, (self.num_frames, 1, 1))
        col = 0
        for j, chans in enumerate(sk.channels):
            for name in chans:
                if name.endswith("position"):
                    out[:, j, "XYZ".index(name[0])] += self.values[:, col]
                col += 1
        return out

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (m) and rotations of every joint, project frame (z up). Cached.

        Shapes: positions (T, J, 3), rotations (T, J, 3, 3) (columns: the joint's file-frame axes in world axes).
        """
        if not self._fk:
            rot_l, trans_l = self.local_rotations(), self.local_translations()
            sk = self.skeleton
            rot = np.empty_like(rot_l)
            pos = np.empty_like(trans_l)
            # world rotation of the file frame: the file→world change of axes applied on the left of everything
            axes = UP_AXES[self.up]
            for j in range(sk.num_joints):  # parents first; batched over frames
                p = int(sk.parents[j])
                if p < 0:
                    rot[:, j] = axes @ rot_l[:, j]
                    pos[:, j] = (trans_l[:, j] * self.unit_m) @ axes.T
                else:
                    rot[:, j] = rot[:, p] @ rot_l[:, j]
                    pos[:, j] = pos[:, p] + np.einsum("tab,tb->ta", rot[:, p], trans_l[:, j]) * self.unit_m
            self._fk["pos"], self._fk["rot"] = pos, rot
        return self._fk["pos"], self._fk["rot"]

    def positions(self) -> np.ndarray:
        """World joint positions, m, z up. Shape: (T, J, 3)."""
        return self.forward_kinematics()[0]

    def to_source(self) -> SourceMotion:
        """The joint positions as a :class:`~g1stack.train.retarget.source.SourceMotion` (m, z up)."""
        name = Path(self.path).name if self.path else "<bvh>"
        return SourceMotion(
            self.skeleton.names,
            self.positions(),
            self.fps,
            source=f"{name} (BVH, {self.fps:g} fps)",
            parents=tuple(int(p) for p in self.skeleton.parents),
        )


def _axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotations about file axis ``"X"``/``"Y"``/``"Z"`` by ``angle`` rad. Shape: (T,) → (T, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


# -- parsing -------------------------------------------------------------------------------------------------------


class _Tokens:
    """Whitespace tokens with their line numbers, for messages ``file:line``."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.items = [(tok, n) for n, line in enumerate(lines, start=1) for tok in line.split()]
        self.i = 0
        self.path = path
        self.last_line = len(lines)

    def where(self) -> str:
        line = self.items[self.i][1] if self.i < len(self.items) else self.last_line
        return f"{self.path}:{line}"

    def next(self, what: str) -> str:
        if self.i >= len(self.items):
            raise BvhError(f"{self.path}:{self.last_line}: the file ends early: expected {what}")
        tok = self.items[self.i][0]
        self.i += 1
        return tok

    def expect(self, word: str) -> None:
        where = self.where()
        tok = self.next(repr(word))
        if tok != word:
            raise BvhError(f"{where}: expected {word!r}, got {tok!r}")

    def number(self, what: str) -> float:
        where = self.where()
        tok = self.next(what)
        value = parse_float(tok)
        if value is None:
            raise BvhError(f"{where}: {what} must be a number, got {tok!r}")
        if not math.isfinite(value):
            raise BvhError(f"{where}: {what} is not finite ({tok!r})")
        return value


MAX_DEPTH = 200
"""Deepest joint nesting a BVH may have (a mocap skeleton is ~10 deep, a finger chain ~15): beyond it the file is
refused with its line, before Python's own recursion limit would end the parse in a bare RecursionError."""


def _parse_joint(
    toks: _Tokens,
    name: str,
    parent: int,
    out: list[tuple[str, int, tuple[float, float, float], tuple[str, ...]]],
    depth: int = 1,
) -> None:
    """One ``{ OFFSET … CHANNELS … JOINT…/End Site… }`` block (the name was read by the caller); ``depth``: 1 for
    the root."""
    if depth > MAX_DEPTH:
        raise BvhError(
            f"{toks.where()}: joint {name!r} is nested {depth} deep, more than the {MAX_DEPTH} levels a skeleton "
            "may have (a corrupt or hostile file?)"
        )
    toks.expect("{")
    toks.expect("OFFSET")
    offset = tuple(toks.number(f"OFFSET {axis} of joint {name!r}") for axis in "xyz")
    toks.expect("CHANNELS")
    where = toks.where()
    count_tok = toks.next(f"the channel count of joint {name!r}")
    if not count_tok.isdigit():
        raise BvhError(f"{where}: the channel count of joint {name!r} must be a whole number, got {count_tok!r}")
    chans = []
    for _ in range(int(count_tok)):
        where = toks.where()
        chan = toks.next(f"a channel name of joint {name!r}")
        if chan not in CHANNEL_NAMES:
            raise BvhError(f"{where}: unknown channel {chan!r} of joint {name!r} (known: {', '.join(CHANNEL_NAMES)})")
        if chan in chans:
            raise BvhError(f"{where}: channel {chan!r} appears twice in joint {name!r}")
        chans.append(chan)
    me = len(out)
    out.append((name, parent, offset, tuple(chans)))  # type: ignore[arg-type]
    while True:
        where = toks.where()
        tok = toks.next(f"JOINT, End Site or '}}' in joint {name!r}")
        if tok == "}":
            return
        if tok == "JOINT":
            _parse_joint(toks, toks.next("a joint name"), me, out, depth + 1)
        elif tok == "End":
            toks.expect("Site")
            toks.expect("{")
            toks.expect("OFFSET")
            end = tuple(toks.number(f"End Site OFFSET {axis} of joint {name!r}") for axis in "xyz")
            toks.expect("}")
            out.append((name + END_SITE_SUFFIX, me, end, ()))  # type: ignore[arg-type]
        else:
            raise BvhError(f"{where}: expected JOINT, End Site or '}}' in joint {name!r}, got {tok!r}")


def parse_bvh(text: str, *, path: str = "<bvh>", unit_m: float = 1.0, up: str = "y") -> BvhMotion:
    """A BVH document → :class:`BvhMotion` (``path`` only names the file in messages). See :func:`read_bvh`."""
    lines = text.splitlines()
    try:
        motion_at = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    except StopIteration:
        raise BvhError(f"{path}:{len(lines)}: no MOTION section (is the file truncated?)") from None
    toks = _Tokens(lines[:motion_at], path)
    toks.expect("HIERARCHY")
    toks.expect("ROOT")
    joints: list[tuple[str, int, tuple[float, float, float], tuple[str, ...]]] = []
    _parse_joint(toks, toks.next("the root joint's name"), -1, joints)
    if toks.i != len(toks.items):
        raise BvhError(f"{toks.where()}: unexpected {toks.items[toks.i][0]!r} after the root joint's block")
    names = [j[0] for j in joints]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise BvhError(f"{path}: duplicate joint names {dupes}")
    skeleton = BvhSkeleton(
        names=tuple(names),
        parents=np.array([j[1] for j in joints], dtype=np.int64),
        offsets=np.array([j[2] for j in joints], dtype=np.float64).reshape(-1, 3),
        channels=tuple(j[3] for j in joints),
    )

    def header(index: int, key: str) -> str:
        if index >= len(lines):
            raise BvhError(f"{path}:{len(lines)}: the file ends before '{key}'")
        line = lines[index].strip()
        if not line.startswith(key):
            raise BvhError(f"{path}:{index + 1}: expected '{key} …', got {line[:40]!r}")
        return line[len(key) :].strip()

    frames_text = header(motion_at + 1, "Frames:")
    if not frames_text.isdigit():
        raise BvhError(f"{path}:{motion_at + 2}: 'Frames:' must be a whole number, got {frames_text!r}")
    num_frames = int(frames_text)
    time_text = header(motion_at + 2, "Frame Time:")
    frame_time = parse_float(time_text)
    if frame_time is None:
        raise BvhError(f"{path}:{motion_at + 3}: 'Frame Time:' must be a number of seconds, got {time_text!r}")
    if not (math.isfinite(frame_time) and frame_time > 0.0):
        raise BvhError(f"{path}:{motion_at + 3}: 'Frame Time:' must be > 0 s, got {time_text!r}")

    first = motion_at + 3  # index of the first frame line
    body = lines[first:]
    while body and not body[-1].strip():  # trailing blank lines are harmless
        body.pop()
    if len(body) < num_frames:
        raise BvhError(
            f"{path}:{first + len(body)}: the header says {num_frames} frames but the file has "
            f"{len(body)} frame line(s) (truncated?)"
        )
    if len(body) > num_frames:
        raise BvhError(
            f"{path}:{first + num_frames + 1}: {len(body) - num_frames} line(s) after the {num_frames} "
            "frames the header announces"
        )
    c = skeleton.num_channels
    values = np.empty((num_frames, c))
    for k, line in enumerate(body):
        parts = line.split()
        if len(parts) != c:
            raise BvhError(f"{path}:{first + k + 1}: frame {k} has {len(parts)} values, expected {c} (one per channel)")
        try:
            values[k] = [float(v) for v in parts]
        except ValueError:
            bad = next(v for v in parts if parse_float(v) is None)
            raise BvhError(f"{path}:{first + k + 1}: frame {k}: {bad!r} is not a number") from None
    bad = ~np.isfinite(values)
    if bad.any():
        k, col = (int(i) for i in np.argwhere(bad)[0])
        joint, chan = _channel_owner(skeleton, col)
        raise BvhError(
            f"{path}:{first + k + 1}: frame {k}: {chan} of joint {joint!r} is not finite "
            f"({values[k, col]!r}; {int(bad.sum())} non-finite value(s) in all)"
        )
    return BvhMotion(skeleton=skeleton, frame_time=frame_time, values=values, unit_m=unit_m, up=up, path=path)


def read_bvh(path: str | os.PathLike[str], *, unit_m: float = 1.0, up: str = "y") -> BvhMotion:
    """Read a BVH file. ``unit_m``: metres per file unit; ``up``: the file's up axis (``"y"`` or ``"z"``).

    Raises BvhError (``file:line: …``) for a missing file, a malformed hierarchy, an unknown channel, a frame
    count that disagrees with the header, a line with the wrong number of values, or a non-numeric/NaN value.
    """
    p = Path(path)
    if not p.is_file():
        raise BvhError(f"{p}: no such file")
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise BvhError(f"{p}: not a text file ({exc})") from None
    return parse_bvh(text, path=str(p), unit_m=unit_m, up=up)


def _channel_owner(skeleton: BvhSkeleton, column: int) -> tuple[str, str]:
    """(joint name, channel name) of value column ``column``."""
    col = 0
    for name, chans in zip(skeleton.names, skeleton.channels, strict=True):
        if column < col + len(chans):
            return name, chans[column - col]
        col += len(chans)
    raise IndexError(column)
