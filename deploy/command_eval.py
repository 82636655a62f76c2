"""Evaluating a velocity-commanded policy (a walk) through the daemon: a schedule of commands, what the robot did.

``evaluate_commands`` runs the identical daemon against the MuJoCo backend (``deploy.sim2sim``) and sends each
command of a schedule at its time with ``set-command``. The report adds, per segment of the schedule:

- the command (vx, vy m/s in the heading frame, yaw rate rad/s);
- the pelvis velocity measured over the segment's second half (the first half is the transition), in the
  heading frame at each sample (forward, lateral, m/s; yaw rate rad/s), and its error against the command;
- the travel (m, world xy) and whether the robot stayed up;

and the smoothness of the commanded targets in RUN: mean and p99 of |Δq*| per tick (rad), the largest single
jump, and the share of the target-rate energy above 5 Hz (what chatters on a real robot).
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NotRequired, TypedDict

import numpy as np

from g1stack.deploy.config import DeployConfig
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.errors import DeployConfigError
from g1stack.deploy.sim2sim import PELVIS_FILE, run_sim2sim
from g1stack.deploy.state_machine import Mode

STAND_S = 5.0
WALK_S = 10.0
DEFAULT_SCHEDULE: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (0.0, (0.0, 0.0, 0.0)),
    (STAND_S, (0.5, 0.0, 0.0)),
    (STAND_S + WALK_S, (0.0, 0.0, 0.0)),
)
"""Stand 5 s, walk at 0.5 m/s for 10 s, stand again (start time s, (vx, vy, yaw rate))."""
DEFAULT_DURATION_S = STAND_S + WALK_S + 3.0


@dataclass(frozen=True)
class Segment:
    start_s: float
    command: tuple[float, float, float]


def parse_schedule(text: str) -> tuple[Segment, ...]:
    """``"0:0,0,0;5:0.5,0,0;15:0,0,0"`` (start s: vx, vy, yaw rate; ascending starts, the first at 0)."""
    segments = []
    for i, part in enumerate(p for p in text.split(";") if p.strip()):
        try:
            when, _, values = part.partition(":")
            cmd = tuple(float(v) for v in values.split(","))
            start = float(when)
        except ValueError:
            raise DeployConfigError("schedule", f"segment {i} {part!r}: expected START:VX,VY,WZ") from None
        if len(cmd) != 3 or not all(math.isfinite(v) for v in (*cmd, start)):
            raise DeployConfigError("schedule", f"segment {i} {part!r}: expected START:VX,VY,WZ, finite numbers")
        segments.append(Segment(start, (cmd[0], cmd[1], cmd[2])))
    return _checked(segments)


def _checked(segments: Sequence[Segment]) -> tuple[Segment, ...]:
    if not segments or segments[0].start_s != 0.0:
        raise DeployConfigError("schedule", "the first segment must start at 0 s")
    starts = [s.start_s for s in segments]
    if any(b <= a for a, b in itertools.pairwise(starts)):
        raise DeployConfigError("schedule", f"segment starts must increase, got {starts}")
    return tuple(segments)


def default_schedule() -> tuple[Segment, ...]:
    return _checked([Segment(t, c) for t, c in DEFAULT_SCHEDULE])


def _yaw(quat: np.ndarray) -> np.ndarray:
    """Heading (rad) of (T, 4) w, x, y, z orientations."""
    w, x, y, z = quat.T
    heading: np.ndarray = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return heading


class SegmentFigures(TypedDict):
    """What ``segment_figures`` measured of one segment (a row of the report's ``command_following.segments``)."""

    start_s: float
    end_s: float
    command: list[float]
    """Commanded (vx m/s, vy m/s, yaw rate rad/s)."""
    measured: NotRequired[list[float]]
    """Mean heading-frame (forward m/s, lateral m/s, yaw rate rad/s) over the segment's second half (≥ 3 samples)."""
    error: NotRequired[list[float]]
    """measured − command, element by element."""
    travel_m: NotRequired[float]
    """Straight-line distance the pelvis covered in the segment, m (≥ 2 samples)."""


def segment_figures(
    t: np.ndarray, pos: np.ndarray, quat: np.ndarray, segments: Sequence[Segment], end_s: float
) -> list[SegmentFigures]:
    """Per segment: measured heading-frame velocity over its second half, error, travel. ``t`` s from the start of
    the schedule; ``pos`` (T, 3) m; ``quat`` (T, 4)."""
    yaw = np.unwrap(_yaw(quat))
    out: list[SegmentFigures] = []
    bounds = [*[s.start_s for s in segments[1:]], end_s]
    for seg, stop in zip(segments, bounds, strict=True):
        inside = (t >= seg.start_s) & (t < stop)
        late = inside & (t >= seg.start_s + 0.5 * (stop - seg.start_s))
        figures: SegmentFigures = {"start_s": seg.start_s, "end_s": stop, "command": list(seg.command)}
        idx = np.flatnonzero(late)
        if idx.size >= 3:
            dt = np.diff(t[idx])
            v_world = np.diff(pos[idx, :2], axis=0) / dt[:, None]
            heading = yaw[idx[:-1]]
            c, s = np.cos(heading), np.sin(heading)
            forward = c * v_world[:, 0] + s * v_world[:, 1]
            lateral = -s * v_world[:, 0] + c * v_world[:, 1]
            yaw_rate = np.diff(yaw[idx]) / dt
            measured = [float(forward.mean()), float(lateral.mean()), float(yaw_rate.mean())]
            figures["measured"] = measured
            figures["error"] = [m - c for m, c in zip(measured, seg.command, strict=True)]
        all_idx = np.flatnonzero(inside)
        if all_idx.size >= 2:
            figures["travel_m"] = float(np.hypot(*(pos[all_idx[-1], :2] - pos[all_idx[0], :2])))
        out.append(figures)
    return out


def evaluate_commands(
    config: DeployConfig,
    *,
    report_dir: str | Path,
    schedule: Sequence[Segment] | None = None,
    duration_s: float | None = None,
    plots: bool = True,
) -> dict[str, Any]:
    """Run the daemon on ``config`` (a sim backend), command ``schedule``, and return the sim2sim report with
    ``command_following`` added (also written into report.json)."""
    import json

    segments = tuple(schedule) if schedule is not None else default_schedule()
    duration = float(duration_s) if duration_s is not None else max(DEFAULT_DURATION_S, segments[-1].start_s + 3.0)
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    daemon = Daemon(config, session_dir=out, console_log=False)
    replies: list[dict[str, Any]] = []
    clock: dict[str, float] = {}
    stop = threading.Event()

    def send() -> None:
        # The schedule's clock starts when the daemon is in RUN (after its STAND blend).
        while not stop.is_set() and (daemon.tick is None or daemon.tick.machine.mode is not Mode.RUN):
            stop.wait(0.01)
        t0 = clock["t0"] = time.monotonic()
        for seg in segments:
            if stop.wait(max(0.0, t0 + seg.start_s - time.monotonic())):
                return
            replies.append({"t_s": time.monotonic() - t0, **daemon.set_velocity(list(seg.command))})

    sender = threading.Thread(target=send, name="command-schedule", daemon=True)
    sender.start()
    try:
        report = run_sim2sim(config, duration_s=duration, report_dir=out, plots=plots, daemon=daemon)
    finally:
        stop.set()
        sender.join(timeout=2.0)
    refused = [r for r in replies if not r.get("ok")]
    figures: dict[str, Any] = {"schedule_replies": replies, "segments": []}
    pelvis = out / PELVIS_FILE
    started = float(getattr(daemon, "started_at", math.nan))
    if pelvis.is_file() and "t0" in clock and math.isfinite(started):
        samples = np.load(pelvis)
        t = samples["t"] + started - clock["t0"]  # pelvis times are s since the daemon started
        figures["segments"] = segment_figures(t, samples["pos"], samples["quat"], segments, duration)
    figures["smoothness"] = report.get("tracking", {}).get("smoothness")
    report["command_following"] = figures
    report["ok"] = bool(report.get("ok")) and not refused
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str))
    return report
