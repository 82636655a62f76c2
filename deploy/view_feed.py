"""What the live view reads from a running daemon: the control API's ``view`` and ``view-info`` ops.

The view (``g1stack view``, in g1stack.sim.view) polls ``view`` at its own rate, ~30 Hz, on one persistent
connection. Each reply copies only the rows committed since the view's last call (at most ``MAX_ROWS``) of the six
columns it draws, from the blackbox ring, on the control thread: never on the policy tick or the writer, and never
the whole ring (``status`` copies 10 s; a ``view`` reply at 50 Hz copies ~2 rows, ~1 kB). ``view-info`` is asked
once per policy: the joint names, the period and the policy's reference clip, if it has one.

``view`` reply. The rows travel as bytes, not as JSON numbers: base64 of little-endian float64, row-major (R rows,
oldest first; ``n`` backend joints). Encoding is a copy (µs, exact, NaN kept); ~2 rows as JSON numbers cost the
control thread ~0.5 ms of float formatting per request, time the GIL is not given to the tick or a thread writer.

===================  ==========  =====================================================================================
key                  shape       meaning
===================  ==========  =====================================================================================
``count``            —           R, the rows in this reply
``rows.t``           (R,)        tick start, s since the daemon started
``rows.mode``        (R,)        state_machine.Mode value after the tick
``rows.q``           (R, n)      measured joint positions, rad, backend order
``rows.imu_quat``    (R, 4)      pelvis orientation from the IMU (w, x, y, z)
``rows.cmd_q``       (R, n)      commanded targets, rad (NaN before the first command)
``rows.ref_frame``   (R,)        row of the policy's reference clip read by the tick (−1: none)
``next``             —           the row number to pass as ``since`` next time
``state``            —           the mode's name now
``events``           —           the events numbered ``events_since`` on (absent: the last ``MAX_EVENTS``)
``event_count``      —           events since the start (``index`` of the next one)
``base``             —           ``{"pos": [x, y, z] m, "quat": [w, x, y, z]}`` from the simulator; null on a robot
``policy_sha256``    —           the loaded policy's hash (the view asks ``view-info`` again when it changes)
===================  ==========  =====================================================================================

:func:`decode_rows` turns ``rows`` back into arrays.
"""

from __future__ import annotations

import base64
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.contract.dataclass_io import json_float, json_safe

if TYPE_CHECKING:
    from g1stack.deploy.daemon import Daemon

VIEW_COLUMNS = ("t", "mode", "q", "imu_quat", "cmd_q", "ref_frame")
"""The blackbox columns a ``view`` reply carries."""
MAX_ROWS = 100
"""Rows one reply carries at most (2 s at 50 Hz): a view that fell behind gets the newest, not a backlog."""
MAX_EVENTS = 10
"""Events one reply carries (the newest)."""


def _floats(values: np.ndarray) -> list[Any]:
    """JSON-ready nested lists with NaN and ±inf as null (JSON has no NaN)."""
    nested: list[Any] = json_safe(np.asarray(values, dtype=np.float64))  # an array's plain form is a list
    return nested


def _encode(values: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype="<f8").tobytes()).decode("ascii")


def decode_rows(rows: dict[str, str], count: int, num_joints: int) -> dict[str, np.ndarray]:
    """The arrays of a ``view`` reply's ``rows`` (module docstring): float64, ``mode`` and ``ref_frame`` as int64."""
    widths = {"t": 1, "mode": 1, "q": num_joints, "imu_quat": 4, "cmd_q": num_joints, "ref_frame": 1}
    out = {}
    for name, width in widths.items():
        array = np.frombuffer(base64.b64decode(rows[name]), dtype="<f8")
        if array.size != count * width:
            raise ValueError(f"view reply: {name} holds {array.size} values, expected {count} × {width}")
        out[name] = array.reshape(count, width) if name in ("q", "imu_quat", "cmd_q") else array
    out["mode"] = out["mode"].astype(np.int64)
    out["ref_frame"] = out["ref_frame"].astype(np.int64)
    return out


def view_rows(daemon: Daemon, since: Any, events_since: Any = None) -> dict[str, Any]:
    """The ``view`` reply (module docstring): rows since row number ``since`` (an int; −1 or absent: the newest)
    and the events numbered ``events_since`` on (absent: the newest ``MAX_EVENTS``)."""
    bb, machine = daemon.blackbox, daemon.machine
    if bb is None or machine is None:
        return {"ok": True, "state": "STARTING", "count": 0, "rows": None, "next": 0, "events": [], "base": None}
    if since is None:
        since = -1
    if isinstance(since, bool) or not isinstance(since, int):
        return {"ok": False, "error": "view 'since' must be a row number (an integer) from the previous reply"}
    if events_since is not None and (isinstance(events_since, bool) or not isinstance(events_since, int)):
        return {"ok": False, "error": "view 'events_since' must be an event count (an integer) from 'event_count'"}
    start = bb.count - 1 if since < 0 else max(since, bb.count - MAX_ROWS)
    rows, next_row = bb.rows_since(start, VIEW_COLUMNS)
    finite = np.isfinite(rows["t"])
    rows = {name: column[finite] for name, column in rows.items()}
    start_time = daemon.started_at if math.isfinite(daemon.started_at) else 0.0
    with daemon._events_lock:
        count = len(daemon.events)
        # Usually none: a view that passes the count it has gets only what happened since (at most MAX_EVENTS).
        first = max(count - MAX_EVENTS, 0 if events_since is None else min(max(events_since, 0), count))
        recent = [{"index": first + k, **e} for k, e in enumerate(daemon.events[first:count])]
    for event in recent:
        if isinstance(event.get("time"), float):
            event["time"] = event["time"] - start_time
    runtime = daemon.runtime
    return {
        "ok": True,
        "state": machine.mode.name,
        "count": int(rows["t"].size),
        "rows": {
            "t": _encode(rows["t"] - start_time),
            "mode": _encode(rows["mode"]),
            "q": _encode(rows["q"]),
            "imu_quat": _encode(rows["imu_quat"]),
            "cmd_q": _encode(rows["cmd_q"]),
            "ref_frame": _encode(rows["ref_frame"]),
        },
        "next": int(next_row),
        "events": [_jsonable_event(e) for e in recent],
        "event_count": count,
        "base": _base_pose(daemon),
        "policy_sha256": runtime.sha256 if runtime is not None else None,
    }


def view_info(daemon: Daemon) -> dict[str, Any]:
    """The ``view-info`` reply: ``joint_names`` (backend order), ``variant``, ``period_s``, ``policy`` (its summary
    or null) and ``reference``: null, or the clip the policy tracks, resampled at its period, in the policy's joint
    order: ``{"joint_names", "joint_pos" (T, J) rad, "anchor_pos_w" (T, 3) m | null, "anchor_quat_w" (T, 4) |
    null}``."""
    backend, runtime = daemon.backend, daemon.runtime
    reference = None
    if runtime is not None and runtime.motion is not None:
        motion = runtime.motion
        reference = {
            "joint_names": list(runtime.spec.robot.joint_names),
            "joint_pos": _floats(motion.joint_pos),
            "anchor_pos_w": None if motion.anchor_pos_w is None else _floats(motion.anchor_pos_w),
            "anchor_quat_w": None if motion.anchor_quat_w is None else _floats(motion.anchor_quat_w),
        }
    return {
        "ok": True,
        "joint_names": list(backend.joint_names) if backend is not None else [],
        "variant": daemon.config.robot,
        "period_s": daemon.period_s,
        "policy": runtime.summary() if runtime is not None else None,
        "policy_sha256": runtime.sha256 if runtime is not None else None,
        "reference": reference,
    }


def _base_pose(daemon: Daemon) -> dict[str, list[float]] | None:
    """The simulator's pelvis pose (privileged: only the sim backend has one), else None."""
    plant = getattr(daemon.backend, "plant", None)
    if plant is None or not hasattr(plant, "pelvis_pose"):
        return None
    try:
        pos, quat = plant.pelvis_pose()
    except Exception:  # the plant is going away at shutdown
        return None
    return {"pos": _floats(pos), "quat": _floats(quat)}


def _jsonable_event(event: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, str | int | float | None] = {}
    for key, value in event.items():
        if isinstance(value, float):
            out[key] = json_float(value)
        elif isinstance(value, (str, int, bool)) or value is None:
            out[key] = value
        else:
            out[key] = str(value)
    return out
