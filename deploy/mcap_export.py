"""A deploy blackbox as MCAP for Foxglove, and back: ``g1stack log export SESSION --mcap``.

``write_mcap_blackbox`` turns the (arrays, meta) of a blackbox (``telemetry.load_log``: a ``blackbox*.npz``, a
session folder or its journal) into an MCAP file of JSON messages with ``jsonschema`` schemas, one message per
policy tick on each tick topic and one per writer cycle on ``/writer_timing``; ``read_mcap_blackbox`` rebuilds the
arrays and the meta from that file alone, equal to the npz's in key set, dtype, shape and value (NaN included).

Topics (``N`` policy ticks, ``M`` writer cycles, ``n`` joints in backend order; "←" names the blackbox array):

=======================  =====================  ===========================================================
topic                    schema                 one message per … and its fields
=======================  =====================  ===========================================================
``/tick``                g1stack.Tick           tick: ``t`` ← t, ``tick``, ``seq``, ``mode`` (+ ``mode_name``),
                                                ``verdict`` (+ ``trigger``), ``verdict_action``
``/joint_states``        g1stack.JointState     tick: sensor_msgs/JointState names: ``header.stamp``, ``name``,
                                                ``position`` ← q rad, ``velocity`` ← dq rad/s, ``effort`` []
``/imu``                 g1stack.Imu            tick: ``orientation`` {x, y, z, w} ← imu_quat (stored w, x, y,
                                                z), ``angular_velocity`` {x, y, z} ← imu_gyro rad/s
``/pelvis_orientation``  foxglove.PoseInFrame   tick with a finite quaternion: the IMU attitude in frame
                                                ``world`` at the origin, for the 3D panel (derived, not read)
``/command``             g1stack.Command        tick: ``name``, ``cmd_q`` rad, ``cmd_dq`` rad/s, ``cmd_kp``
                                                N·m/rad, ``cmd_kd`` N·m·s/rad, ``cmd_tau`` N·m
``/policy``              g1stack.Policy         tick: ``obs`` (D), ``action`` (A), ``ref_frame``
``/loop_timing``         g1stack.LoopTiming     tick: ``lateness``, ``t_obs``, ``t_inference``, ``t_safety``,
                                                ``t_tick``, ``state_age`` s, ``overrun``
``/writer_timing``       g1stack.WriterTiming   writer cycle: ``w_t``, ``w_late``, ``w_read``, ``w_write`` s,
                                                ``w_kind`` (+ ``w_kind_name``), ``w_tick``
``/mode``                g1stack.ModeChange     the first tick and every tick whose mode differs from the one
                                                before: ``mode``, ``mode_name``, ``previous_mode(_name)``
``/events``              foxglove.Log           every ``meta["events"]`` entry (transitions, safety, watchdog,
                                                errors, refusals)
``/safety_events``       foxglove.Log           the events of kind ``safety``
=======================  =====================  ===========================================================

Clock: message log and publish times are the blackbox's own clock, ``time.monotonic()`` of the robot computer
in ns (seconds since it booted, not wall-clock: Foxglove shows them as dates in January 1970). A tick whose ``t``
is not finite takes the time of the tick before it (the first finite one for leading rows).

Non-finite numbers: JSON has none, so NaN is written as ``null`` (a gap in Foxglove's Plot panel) and ±inf as the
strings ``"Infinity"`` / ``"-Infinity"``. Floats are written as the shortest decimal that reads back as the same
float64, so float32 values come back bit for bit (NaN payload bits excepted).

Exactness: the metadata record ``g1stack.layout`` names, for every array, its dtype, shape and the (topic, field)
it is read back from, or the attachment (``arrays/<key>.npy``) holding an array that fits no topic (an unknown key,
a row count that differs from its topic's). The record ``g1stack.meta`` holds the meta as JSON. Rows are placed by
the message ``sequence`` (the row index), so ties in time never reorder them.

The writer and the reader stay one module past ~600 lines on purpose: they are the two halves of one file format,
and the topic table, the codecs and the layout record above are read by both; apart, a change to one half could
no longer be checked against the other by reading one file.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1
"""Version of the layout record; ``read_mcap_blackbox`` refuses a newer one."""
LAYOUT_RECORD = "g1stack.layout"
"""Metadata record: ``{"json": {"format_version", "clock", "arrays": {key: {dtype, shape, topic, field, codec}}}}``."""
META_RECORD = "g1stack.meta"
"""Metadata record: ``{"json": the blackbox meta}`` (Python's JSON: NaN as the token NaN)."""
ATTACHMENT_PREFIX = "arrays/"
"""Attachments ``arrays/<key>.npy`` (numpy .npy bytes) hold the arrays no topic carries."""
CLOCK = "time.monotonic() of the robot computer, ns (not wall-clock)"
REQUIRED_ARRAYS = ("t", "mode", "q")
"""A blackbox has at least these (``telemetry.Blackbox``); anything else npz is refused."""
LOG_LEVEL = {"error": 4, "watchdog": 4, "safety": 3, "refused": 3}
"""foxglove.LogLevel of an event kind (2, INFO, otherwise): 3 WARNING, 4 ERROR."""

# -- the layout: which array lives in which message field ------------------------------------------------------

SCALAR, VECTOR, QUAT_XYZW, VEC3_XYZ = "scalar", "vector", "quat_xyzw", "vec3_xyz"
"""Codecs of a row: one JSON value; a JSON list; (w, x, y, z) ↔ {x, y, z, w}; (x, y, z) ↔ {x, y, z}."""
_CODEC_WIDTH = {QUAT_XYZW: 4, VEC3_XYZ: 3}


@dataclass(frozen=True)
class ArrayField:
    """Where one blackbox array is carried: ``topic``'s message field ``field``, encoded by ``codec``."""

    array: str
    topic: str
    field: str
    codec: str
    unit: str = ""
    """For the schema's description: rad, s, N·m, …"""


TICK_FIELDS: tuple[ArrayField, ...] = (
    ArrayField("t", "/tick", "t", SCALAR, "s, time.monotonic() at the start of the tick"),
    ArrayField("tick", "/tick", "tick", SCALAR, "policy tick index since start"),
    ArrayField("seq", "/tick", "seq", SCALAR, "RobotState.seq the tick used"),
    ArrayField("mode", "/tick", "mode", SCALAR, "state_machine.Mode value after the tick"),
    ArrayField("verdict", "/tick", "verdict", SCALAR, "safety trigger reported: 0 none, 1 + index in trigger_names"),
    ArrayField("verdict_action", "/tick", "verdict_action", SCALAR, "safety.SafetyAction value"),
    ArrayField("q", "/joint_states", "position", VECTOR, "rad, measured"),
    ArrayField("dq", "/joint_states", "velocity", VECTOR, "rad/s, measured"),
    ArrayField("imu_quat", "/imu", "orientation", QUAT_XYZW, "pelvis orientation quaternion"),
    ArrayField("imu_gyro", "/imu", "angular_velocity", VEC3_XYZ, "rad/s, pelvis angular velocity"),
    ArrayField("cmd_q", "/command", "cmd_q", VECTOR, "rad, position target"),
    ArrayField("cmd_dq", "/command", "cmd_dq", VECTOR, "rad/s, velocity target"),
    ArrayField("cmd_kp", "/command", "cmd_kp", VECTOR, "N·m/rad, position gain"),
    ArrayField("cmd_kd", "/command", "cmd_kd", VECTOR, "N·m·s/rad, velocity gain"),
    ArrayField("cmd_tau", "/command", "cmd_tau", VECTOR, "N·m, feed-forward torque"),
    ArrayField("obs", "/policy", "obs", VECTOR, "observation fed to the policy (RUN ticks; null otherwise)"),
    ArrayField("action", "/policy", "action", VECTOR, "raw policy output (RUN ticks; null otherwise)"),
    ArrayField("ref_frame", "/policy", "ref_frame", SCALAR, "row of the reference motion read (-1: none)"),
    ArrayField("lateness", "/loop_timing", "lateness", SCALAR, "s, wake-up time − deadline"),
    ArrayField("t_obs", "/loop_timing", "t_obs", SCALAR, "s, observation stage"),
    ArrayField("t_inference", "/loop_timing", "t_inference", SCALAR, "s, inference stage"),
    ArrayField("t_safety", "/loop_timing", "t_safety", SCALAR, "s, safety check, state machine, filter"),
    ArrayField("t_tick", "/loop_timing", "t_tick", SCALAR, "s, the whole tick up to its row write"),
    ArrayField("state_age", "/loop_timing", "state_age", SCALAR, "s, age of the state at the tick"),
    ArrayField("overrun", "/loop_timing", "overrun", SCALAR, "the tick woke up more than a period late"),
)
"""The policy tick's arrays (one row per tick, clock ``t``)."""
WRITER_FIELDS: tuple[ArrayField, ...] = (
    ArrayField("w_t", "/writer_timing", "w_t", SCALAR, "s, scheduled send time (time.monotonic())"),
    ArrayField("w_late", "/writer_timing", "w_late", SCALAR, "s, send − scheduled"),
    ArrayField("w_read", "/writer_timing", "w_read", SCALAR, "s, backend.read duration"),
    ArrayField("w_write", "/writer_timing", "w_write", SCALAR, "s, backend.write duration"),
    ArrayField("w_kind", "/writer_timing", "w_kind", SCALAR, "telemetry.CommandKind of what was sent"),
    ArrayField("w_tick", "/writer_timing", "w_tick", SCALAR, "policy tick of the command"),
)
"""The command writer's arrays (one row per cycle, clock ``w_t``)."""

TOPIC_SCHEMAS: dict[str, str] = {
    "/tick": "g1stack.Tick",
    "/joint_states": "g1stack.JointState",
    "/imu": "g1stack.Imu",
    "/pelvis_orientation": "foxglove.PoseInFrame",
    "/command": "g1stack.Command",
    "/policy": "g1stack.Policy",
    "/loop_timing": "g1stack.LoopTiming",
    "/writer_timing": "g1stack.WriterTiming",
    "/mode": "g1stack.ModeChange",
    "/events": "foxglove.Log",
    "/safety_events": "foxglove.Log",
}
"""Every topic an export writes (a topic without messages still gets its channel) and its schema name."""


@dataclass
class McapExport:
    """What ``export_mcap`` wrote."""

    path: Path
    messages: dict[str, int] = field(default_factory=dict)
    """Messages per topic."""
    attachments: list[str] = field(default_factory=list)
    """Arrays carried as .npy attachments (no topic fits them)."""
    seconds: float = 0.0
    """Wall time the export took, s."""


# -- writing -------------------------------------------------------------------------------------------------------


def export_mcap(source: str | Path, output: str | Path | None = None, *, overwrite: bool = False) -> McapExport:
    """Export a session folder, blackbox*.npz or journal folder to MCAP; returns what was written.

    output: the .mcap path (default: beside the npz with the suffix .mcap; for a session read from its journal,
    ``<session>/blackbox.mcap``). Raises FileNotFoundError (no such source), FileExistsError (``output`` exists
    and not ``overwrite``), ValueError (not a blackbox); nothing is written then, and a failed write leaves no
    partial file (temp file beside ``output``, renamed over it when complete).
    """
    from g1stack.deploy.telemetry import load_log

    started = time.perf_counter()
    arrays, meta = load_log(source)
    # The file named, else the npz or journal load_log chose (a stored meta's own "source" never wins over a file).
    named = Path(source).expanduser()
    origin = named if named.is_file() else Path(str(meta.get("source", source)))
    check_blackbox(arrays, origin)
    if output is None:
        output = origin.with_suffix(".mcap") if origin.suffix == ".npz" else _journal_session(origin) / "blackbox.mcap"
    out = Path(output).expanduser()
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (pass --force to overwrite it)")
    result = write_mcap_blackbox(out, arrays, meta)
    result.seconds = time.perf_counter() - started
    return result


def _journal_session(journal: Path) -> Path:
    """The session folder of a journal folder (``load_log``'s source for a session without its blackbox.npz)."""
    from g1stack.deploy.journal import JOURNAL_DIR

    return journal.parent if journal.name == JOURNAL_DIR else journal


def check_blackbox(arrays: dict[str, np.ndarray], origin: Path | str) -> None:
    """Raise ValueError unless ``arrays`` look like a blackbox (``REQUIRED_ARRAYS``, one row per tick)."""
    missing = [k for k in REQUIRED_ARRAYS if k not in arrays]
    if missing:
        raise ValueError(f"{origin} is not a deploy blackbox: it has no {', '.join(missing)} array")
    rows = arrays["t"].shape[:1]
    if arrays["t"].ndim != 1 or arrays["mode"].shape != rows or arrays["q"].shape[:1] != rows:
        raise ValueError(f"{origin} is not a deploy blackbox: t, mode and q do not have one row per tick")


def write_mcap_blackbox(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> McapExport:
    """Write ``arrays`` and ``meta`` (a blackbox, as ``load_log`` returns it) to ``path`` as MCAP, atomically."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer

    from g1stack.deploy.telemetry import atomic_file

    path = Path(path)
    layout, carried = _layout(arrays)
    messages = sorted(_messages(arrays, meta, carried), key=lambda m: m[0])  # stable: rows keep their order
    counts = dict.fromkeys(TOPIC_SCHEMAS, 0)
    with atomic_file(path) as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="g1stack")
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        for topic, schema_name in TOPIC_SCHEMAS.items():
            if schema_name not in schema_ids:
                schema = json.dumps(_schema(schema_name, arrays)).encode()
                schema_ids[schema_name] = writer.register_schema(schema_name, SchemaEncoding.JSONSchema, schema)
            channel_ids[topic] = writer.register_channel(topic, MessageEncoding.JSON, schema_ids[schema_name])
        for log_time, topic, sequence, message in messages:
            data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
            writer.add_message(channel_ids[topic], log_time, data, log_time, sequence=sequence)
            counts[topic] += 1
        attachment_time = messages[0][0] if messages else 0
        for key in sorted(set(arrays) - set(carried)):
            buffer = io.BytesIO()
            np.save(buffer, arrays[key], allow_pickle=False)
            writer.add_attachment(attachment_time, attachment_time, f"{ATTACHMENT_PREFIX}{key}.npy",
                                  "application/x-npy", buffer.getvalue())  # fmt: skip
        record = {"format_version": FORMAT_VERSION, "clock": CLOCK, "arrays": layout}
        writer.add_metadata(LAYOUT_RECORD, {"json": json.dumps(record)})
        writer.add_metadata(META_RECORD, {"json": json.dumps(meta)})
        writer.finish()  # type: ignore[no-untyped-call]  # mcap's Writer.finish carries no annotations
    return McapExport(path, counts, sorted(set(arrays) - set(carried)))


def _layout(arrays: dict[str, np.ndarray]) -> tuple[dict[str, dict[str, Any]], dict[str, ArrayField]]:
    """The layout record's ``arrays`` entry for every array, and the arrays a topic carries (the rest: attached)."""
    carried: dict[str, ArrayField] = {}
    for fields, clock in ((TICK_FIELDS, "t"), (WRITER_FIELDS, "w_t")):
        if clock not in arrays or arrays[clock].ndim != 1:
            continue
        rows = arrays[clock].shape[0]
        for f in fields:
            a = arrays.get(f.array)
            if a is not None and _fits(a, f.codec, rows):
                carried[f.array] = f
    layout: dict[str, dict[str, Any]] = {}
    for key, a in arrays.items():
        entry: dict[str, Any] = {"dtype": a.dtype.str, "shape": list(a.shape)}
        on_topic = carried.get(key)
        if on_topic is None:
            entry["attachment"] = f"{ATTACHMENT_PREFIX}{key}.npy"
        else:
            entry.update(topic=on_topic.topic, field=on_topic.field, codec=on_topic.codec)
        layout[key] = entry
    return layout, carried


def _fits(a: np.ndarray, codec: str, rows: int) -> bool:
    if a.dtype.kind not in "biuf" or a.shape[:1] != (rows,):
        return False
    if codec == SCALAR:
        return a.ndim == 1
    if codec == VECTOR:
        return a.ndim == 2
    return a.ndim == 2 and a.shape[1] == _CODEC_WIDTH[codec]


def json_values(a: np.ndarray) -> list[Any]:
    """``a.tolist()`` made JSON-safe: NaN → None, +inf → "Infinity", −inf → "-Infinity" (other values as they are;
    Python's float repr reads back to the same float64, so float32 values survive exactly)."""
    plain: list[Any]
    if a.dtype.kind != "f" or np.isfinite(a).all():
        plain = a.tolist()
        return plain
    values = a.astype(object)
    values[np.isnan(a)] = None
    values[a == np.inf] = "Infinity"
    values[a == -np.inf] = "-Infinity"
    plain = values.tolist()
    return plain


def _encode(a: np.ndarray, codec: str) -> list[Any]:
    """One JSON value per row of ``a`` for ``codec``."""
    values = json_values(a)
    if codec == QUAT_XYZW:
        return [{"x": x, "y": y, "z": z, "w": w} for w, x, y, z in values]
    if codec == VEC3_XYZ:
        return [{"x": x, "y": y, "z": z} for x, y, z in values]
    return values


def log_times_ns(t: np.ndarray) -> np.ndarray:
    """MCAP log times (ns, uint64-safe) of clock values ``t`` in s: a non-finite (or negative) value takes the time
    before it (the first valid one for leading rows; 0 when none is valid). Shape: (N,) int64."""
    t = np.asarray(t, dtype=np.float64)
    finite = np.isfinite(t) & (t >= 0.0)
    if not finite.any():
        return np.zeros(t.shape, dtype=np.int64)
    index = np.where(finite, np.arange(t.size), 0)
    np.maximum.accumulate(index, out=index)
    index[: np.argmax(finite)] = np.argmax(finite)
    return np.rint(t[index] * 1e9).astype(np.int64)


def _stamp(ns: int) -> dict[str, int]:
    """A foxglove time (``{sec, nsec}``) of a time in ns."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


Message = tuple[int, str, int, dict[str, Any]]
"""(log time ns, topic, sequence, JSON message)."""


def _messages(arrays: dict[str, np.ndarray], meta: dict[str, Any], carried: dict[str, ArrayField]) -> Iterator[Message]:
    """Every message of the export (unsorted)."""
    names = _joint_names(meta, arrays["q"].shape[1] if arrays["q"].ndim == 2 else 0)
    mode_names = {int(k): v for k, v in meta.get("mode_names", {}).items()}
    triggers = ["none", *meta.get("trigger_names", [])]
    kinds = _kind_names(meta)
    extras: dict[str, Callable[[int, dict[str, int]], dict[str, Any]]] = {
        "/tick": lambda i, stamp: {
            "mode_name": mode_names.get(int(arrays["mode"][i]), str(int(arrays["mode"][i]))),
            **({"trigger": _name(triggers, arrays["verdict"][i])} if "verdict" in carried else {}),
        },
        "/joint_states": lambda i, stamp: {"header": {"stamp": stamp, "frame_id": ""}, "name": names, "effort": []},
        "/imu": lambda i, stamp: {"header": {"stamp": stamp, "frame_id": "pelvis"}},
        "/command": lambda i, stamp: {"name": names},
        "/writer_timing": lambda i, stamp: (
            {"w_kind_name": kinds.get(int(arrays["w_kind"][i]), str(int(arrays["w_kind"][i])))}
            if "w_kind" in carried
            else {}
        ),
    }
    for fields, clock in ((TICK_FIELDS, "t"), (WRITER_FIELDS, "w_t")):
        present = [f for f in fields if f.array in carried]
        if not present:
            continue
        times = log_times_ns(arrays[clock])
        stamps = [_stamp(ns) for ns in times.tolist()]
        ticks = arrays["tick"].tolist() if clock == "t" and "tick" in carried else None
        topics: dict[str, list[ArrayField]] = {}
        for f in present:
            topics.setdefault(f.topic, []).append(f)
        for topic, topic_fields in topics.items():
            columns = [(f.field, _encode(arrays[f.array], f.codec)) for f in topic_fields]
            extra = extras.get(topic)
            for i, ns in enumerate(times.tolist()):
                message: dict[str, Any] = {"timestamp": stamps[i]}
                if ticks is not None and topic != "/tick":
                    message["tick"] = ticks[i]
                for name, values in columns:
                    message[name] = values[i]
                if extra is not None:
                    message.update(extra(i, stamps[i]))
                yield ns, topic, i, message
    yield from _pose_messages(arrays)
    yield from _mode_messages(arrays, mode_names)
    yield from _event_messages(meta, int(log_times_ns(arrays["t"])[0]) if arrays["t"].size else 0)


def _joint_names(meta: dict[str, Any], n: int) -> list[str]:
    names = [str(x) for x in meta.get("joint_names", [])]
    return names if len(names) == n else [f"joint_{k}" for k in range(n)]


def _kind_names(meta: dict[str, Any]) -> dict[int, str]:
    if "kind_names" in meta:
        return {int(k): str(v) for k, v in meta["kind_names"].items()}
    from g1stack.deploy.telemetry import CommandKind

    return {int(k): k.name for k in CommandKind}


def _name(names: list[str], value: Any) -> str:
    k = int(value)
    return names[k] if 0 <= k < len(names) else str(k)


def _pose_messages(arrays: dict[str, np.ndarray]) -> Iterator[Message]:
    """/pelvis_orientation: the IMU attitude as a foxglove.PoseInFrame (rows with a finite quaternion only)."""
    quat = arrays.get("imu_quat")
    if quat is None or quat.shape != (arrays["t"].shape[0], 4):
        return
    times = log_times_ns(arrays["t"])
    for i in np.flatnonzero(np.isfinite(quat).all(axis=1)).tolist():
        w, x, y, z = quat[i].tolist()
        pose = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": x, "y": y, "z": z, "w": w}}
        yield (
            int(times[i]),
            "/pelvis_orientation",
            i,
            {"timestamp": _stamp(times[i]), "frame_id": "world", "pose": pose},
        )


def _mode_messages(arrays: dict[str, np.ndarray], mode_names: dict[int, str]) -> Iterator[Message]:
    """/mode: the first row's mode (previous null) and every row whose mode differs from the row before."""
    mode = arrays["mode"].astype(np.int64)
    if mode.size == 0:
        return
    times = log_times_ns(arrays["t"])
    ticks = arrays["tick"] if "tick" in arrays and arrays["tick"].shape == mode.shape else None
    changes = np.concatenate([[0], np.flatnonzero(np.diff(mode)) + 1]).tolist()
    for k, i in enumerate(changes):
        previous = int(mode[i - 1]) if i > 0 else None
        change = {
            "timestamp": _stamp(times[i]),
            "tick": int(ticks[i]) if ticks is not None else i,
            "mode": int(mode[i]),
            "mode_name": mode_names.get(int(mode[i]), str(int(mode[i]))),
            "previous_mode": previous,
            "previous_mode_name": None if previous is None else mode_names.get(previous, str(previous)),
        }
        yield int(times[i]), "/mode", k, change


def _event_messages(meta: dict[str, Any], fallback_ns: int) -> Iterator[Message]:
    """/events (every event) and /safety_events (kind ``safety``) as foxglove.Log."""
    safety = 0
    for k, event in enumerate(meta.get("events", [])):
        if not isinstance(event, dict):
            event = {"kind": "event", "reason": str(event)}
        kind = str(event.get("kind", "event"))
        t = event.get("time")
        ns = round(t * 1e9) if isinstance(t, (int, float)) and math.isfinite(t) and t >= 0 else fallback_ns
        log = {
            "timestamp": _stamp(ns),
            "level": LOG_LEVEL.get(kind, 2),
            "message": event_text(event),
            "name": f"g1stack.deploy.{kind}",
            "file": "",
            "line": 0,
        }
        yield ns, "/events", k, log
        if kind == "safety":
            yield ns, "/safety_events", safety, log
            safety += 1


def event_text(event: dict[str, Any]) -> str:
    """One line for a ``meta["events"]`` entry, in the session log's words."""
    kind = event.get("kind")
    reason = str(event.get("reason", "") or "")
    if kind == "transition":
        head = f"{event.get('source')} → {event.get('target')} ({event.get('op')} by {event.get('cause')})"
        return f"{head}: {reason}" if reason else head
    if kind == "safety":
        return (
            f"safety {event.get('trigger')} ({event.get('action')}) in {event.get('mode')} → {event.get('acted')}: "
            f"{reason}"
        )
    if kind == "refused":
        return f"{event.get('cause')} {event.get('op')} refused: {reason}"
    return f"{kind}: {reason}" if reason else str(kind)


# -- schemas -------------------------------------------------------------------------------------------------------

_NUMBER_NOTE = 'null: NaN; "Infinity" / "-Infinity": ±inf'
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_XYZ = {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}


def _json_type(dtype: np.dtype) -> str:
    return {"b": "boolean", "i": "integer", "u": "integer"}.get(dtype.kind, "number")


def _field_schema(f: ArrayField, a: np.ndarray | None) -> dict[str, Any]:
    kind = _json_type(a.dtype) if a is not None else "number"
    note = f"{f.unit}; from blackbox array {f.array}" + (f" ({_NUMBER_NOTE})" if kind == "number" else "")
    if f.codec == SCALAR:
        return {"type": kind, "description": note}
    if f.codec == VECTOR:
        return {"type": "array", "items": {"type": kind}, "description": note}
    props = {**_XYZ, "w": {"type": "number"}} if f.codec == QUAT_XYZW else dict(_XYZ)
    return {"type": "object", "properties": props, "description": note}


def _schema(name: str, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The jsonschema of ``name`` (the g1stack ones list the fields their arrays fill)."""
    if name == "foxglove.Log":
        levels = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
        return {
            "title": "foxglove.Log",
            "type": "object",
            "properties": {
                "timestamp": _TIME,
                "level": {
                    "title": "foxglove.LogLevel",
                    "oneOf": [{"title": t, "const": k} for k, t in enumerate(levels)],
                },
                "message": {"type": "string"},
                "name": {"type": "string"},
                "file": {"type": "string"},
                "line": {"type": "integer", "minimum": 0},
            },
        }
    if name == "foxglove.PoseInFrame":
        pose = {
            "type": "object",
            "properties": {
                "position": {"type": "object", "properties": _XYZ},
                "orientation": {"type": "object", "properties": {**_XYZ, "w": {"type": "number"}}},
            },
        }
        return {
            "title": name,
            "type": "object",
            "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": pose},
        }
    properties: dict[str, Any] = {"timestamp": _TIME}
    if name == "g1stack.ModeChange":
        properties.update(
            tick={"type": "integer"},
            mode={"type": "integer", "description": "state_machine.Mode value from this tick on"},
            mode_name={"type": "string"},
            previous_mode={"type": "integer", "description": "the mode before; null for the first row"},
            previous_mode_name={"type": "string", "description": "null for the first row"},
        )
        return {"title": name, "type": "object", "properties": properties}
    topic = next(t for t, s in TOPIC_SCHEMAS.items() if s == name)
    if topic not in ("/tick", "/writer_timing"):
        properties["tick"] = {"type": "integer", "description": "policy tick index (blackbox tick)"}
    if topic in ("/joint_states", "/imu"):
        properties["header"] = {
            "type": "object",
            "properties": {"stamp": _TIME, "frame_id": {"type": "string"}},
        }
    if topic in ("/joint_states", "/command"):
        properties["name"] = {"type": "array", "items": {"type": "string"}, "description": "joint names"}
    if topic == "/joint_states":
        properties["effort"] = {"type": "array", "items": {"type": "number"}, "description": "empty: not measured"}
    if topic == "/tick":
        properties["mode_name"] = {"type": "string"}
        properties["trigger"] = {"type": "string", "description": "name of the verdict's trigger (none)"}
    if topic == "/writer_timing":
        properties["w_kind_name"] = {"type": "string"}
    for f in (*TICK_FIELDS, *WRITER_FIELDS):
        if f.topic == topic:
            properties[f.field] = _field_schema(f, arrays.get(f.array))
    return {"title": name, "type": "object", "properties": properties}


# -- reading back --------------------------------------------------------------------------------------------------


def read_mcap_blackbox(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The (arrays, meta) an export was made from, rebuilt from the MCAP file alone (messages, the layout and meta
    records, the attachments). Raises ValueError for an MCAP file that is not a g1stack blackbox export or lacks
    rows its layout names."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        if LAYOUT_RECORD not in records or META_RECORD not in records:
            raise ValueError(f"{path} is not a g1stack blackbox export (no {LAYOUT_RECORD} metadata)")
        layout = json.loads(records[LAYOUT_RECORD]["json"])
        if int(layout.get("format_version", 0)) > FORMAT_VERSION:
            raise ValueError(f"{path}: layout version {layout['format_version']} is newer than {FORMAT_VERSION}")
        meta = json.loads(records[META_RECORD]["json"])
        entries: dict[str, dict[str, Any]] = layout["arrays"]
        rows: dict[str, list[Any]] = {}
        for entry in entries.values():
            if "topic" in entry:
                rows[entry["topic"]] = [None] * int(entry["shape"][0])
        attached = {a.name: a.data for a in reader.iter_attachments() if a.name.startswith(ATTACHMENT_PREFIX)}
        if rows:
            for _schema_record, channel, message in reader.iter_messages(topics=list(rows), log_time_order=False):
                slots = rows[channel.topic]
                if message.sequence >= len(slots):
                    raise ValueError(f"{path}: {channel.topic} has a row {message.sequence} beyond its {len(slots)}")
                slots[message.sequence] = json.loads(message.data)
    for topic, slots in rows.items():
        missing = sum(1 for s in slots if s is None)
        if missing:
            raise ValueError(f"{path}: {topic} lacks {missing} of its {len(slots)} rows")
    arrays: dict[str, np.ndarray] = {}
    for key, entry in entries.items():
        dtype, shape = np.dtype(entry["dtype"]), tuple(int(s) for s in entry["shape"])
        if "attachment" in entry:
            if entry["attachment"] not in attached:
                raise ValueError(f"{path}: attachment {entry['attachment']} is missing")
            arrays[key] = np.load(io.BytesIO(attached[entry["attachment"]]), allow_pickle=False)
            continue
        values = [_decode_row(m[entry["field"]], entry["codec"]) for m in rows[entry["topic"]]]
        arrays[key] = decode_values(values, dtype, shape)
    return arrays, meta


def _decode_row(value: Any, codec: str) -> Any:
    if codec == QUAT_XYZW:
        return [value["w"], value["x"], value["y"], value["z"]]
    if codec == VEC3_XYZ:
        return [value["x"], value["y"], value["z"]]
    return value


def decode_values(values: list[Any], dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray:
    """The array of JSON values written by ``json_values`` (None → NaN, "Infinity" → inf), as ``dtype``."""
    if not values:
        return np.empty(shape, dtype=dtype)
    if dtype.kind == "f":
        # float64 first: None → NaN and the Infinity strings parse; the cast back to float32 is exact.
        return np.array(values, dtype=np.float64).astype(dtype).reshape(shape)
    return np.array(values, dtype=dtype).reshape(shape)
