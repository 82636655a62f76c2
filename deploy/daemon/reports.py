"""What the daemon reports about itself: ``ctl status``, and the metadata of every blackbox dump and journal segment.

Both are read from other threads than the loops' (the control server's, the telemetry worker's, the journal's)
and copy only what they show: a status poll reads the last 10 s of the columns it lists, not the whole blackbox.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.deploy.safety import TRIGGERS
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import CommandKind, stats_us

if TYPE_CHECKING:
    from g1stack.deploy.daemon.lifecycle import Daemon

STATUS_COLUMNS = ("t", "mode", "t_obs", "t_inference", "t_safety", "t_tick", "state_age")
"""The blackbox columns ``status`` reads."""
STATUS_WRITER_COLUMNS = ("w_t", "w_read", "w_write", "w_late")
"""The writer log's columns ``status`` reads."""


def status(daemon: Daemon) -> dict[str, Any]:
    """Everything ``ctl status`` shows; safe to call from any thread."""
    machine, bb, wl = daemon.machine, daemon.blackbox, daemon.writer_log
    out: dict[str, Any] = {"session_dir": str(daemon.session_dir)}
    if machine is None or bb is None or wl is None:
        return {**out, "state": "STARTING"}
    now = time.monotonic()
    # Only the columns shown, over the last 10 s: a status poll copies ~30 kB, not the whole 60 s blackbox
    # (two clients polling a full snapshot pushed the writer's p99 to 5.8 ms).
    rows = bb.tail(math.ceil(10.0 / daemon.period_s) + 1, STATUS_COLUMNS)
    wrows = wl.tail(math.ceil(10.0 * daemon.config.loop.writer_rate_hz) + 1, STATUS_WRITER_COLUMNS)
    recent = rows["t"] >= now - 10.0
    wrecent = wrows["w_t"] >= now - 10.0
    latency = {
        "read": stats_us(wrows["w_read"][wrecent]),
        "obs": stats_us(rows["t_obs"][recent & (rows["mode"] == Mode.RUN)]),
        "inference": stats_us(rows["t_inference"][recent & (rows["mode"] == Mode.RUN)]),
        "safety": stats_us(rows["t_safety"][recent]),
        "write": stats_us(wrows["w_write"][wrecent]),
        "tick": stats_us(rows["t_tick"][recent]),
        "state_age": stats_us(rows["state_age"][recent]),
        "writer_lateness": stats_us(wrows["w_late"][wrecent]),
    }
    tick, policy_loop, writer_loop, writer = daemon.tick, daemon.policy_loop, daemon.writer_loop, daemon.writer
    events = tick.safety_events if tick is not None else []
    heartbeat_ms = daemon.writer_heartbeat_age(now) * 1e3
    wedged = bool(writer_loop is not None and heartbeat_ms >= daemon.config.safety.writer_max_gap_ms)
    backend, writer_process = daemon.backend, daemon._writer_process
    state = tick.state if tick is not None else None
    out.update(
        state=machine.mode.name,
        since_s=now - machine.entered_at if math.isfinite(machine.entered_at) else None,
        blend=machine.blend_progress(now),
        policy=daemon.runtime.summary() if daemon.runtime is not None else None,
        velocity_command=tick.velocity.tolist() if tick is not None else None,
        latency_us=latency,
        loop={
            "period_s": daemon.period_s,
            "ticks": policy_loop.ticks if policy_loop else 0,
            "overruns": policy_loop.overruns if policy_loop else 0,
            "missed_deadlines": policy_loop.missed_deadlines if policy_loop else 0,
            "rebases": policy_loop.rebases if policy_loop else 0,
            "alive": bool(policy_loop and policy_loop.is_alive()),
            "realtime": policy_loop.realtime_note if policy_loop else "",
        },
        writer={
            "rate_hz": daemon.config.loop.writer_rate_hz,
            "cycles": writer_loop.ticks if writer_loop else 0,
            "overruns": writer_loop.overruns if writer_loop else 0,
            "rebases": writer_loop.rebases if writer_loop else 0,
            # Alive means cycling: a thread stuck inside backend.read is alive to the OS and useless to the robot.
            "alive": bool(writer_loop and writer_loop.is_alive()) and not wedged,
            "wedged": wedged,
            "heartbeat_age_ms": heartbeat_ms if math.isfinite(heartbeat_ms) else None,
            "watchdog_trips": writer.watchdog_trips if writer else 0,
            "write_failures": writer.write_failures if writer else 0,
            "last_kind": writer.last_kind.name if writer else "NONE",
            "realtime": writer_loop.realtime_note if writer_loop else "",
            "process": writer_process is not None,
        },
        memory=daemon.memory_note,
        safety={
            "events": len(events),
            "recent": [e.as_dict() for e in events[-5:]],
            "filter": dict(daemon.safety.filter_stats) if daemon.safety else {},
        },
        backend={
            "name": backend.backend_name if backend else "",
            "lifecycle": (writer_process.proxy.lifecycle if writer_process is not None else backend.lifecycle.value)
            if backend
            else "",
            "healthy": bool(state.healthy) if state is not None else False,
            "state_age_ms": (now - state.timestamp) * 1e3 if state is not None else None,
            "health": (writer_process.proxy.health() if writer_process is not None else backend.health.as_dict())
            if backend
            else {},
        },
        control_socket=str(daemon.socket_path) if daemon.socket_path else None,
        telemetry={
            "journal_segments": daemon.journal.segments if daemon.journal else 0,
            "journal_failed": daemon.journal.failed if daemon.journal else 0,
            "errors": list(daemon.journal.errors) if daemon.journal else [],
            "dumps_failed": daemon._worker.failed if daemon._worker else 0,
        },
    )
    return out


def collect(daemon: Daemon) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, meta) of a blackbox dump (called on the telemetry thread or at shutdown)."""
    blackbox, writer_log = daemon.blackbox, daemon.writer_log
    assert blackbox is not None and writer_log is not None  # built before the telemetry worker starts
    arrays = blackbox.snapshot()
    arrays.update(writer_log.snapshot())
    return arrays, daemon._meta()


def dump_meta(daemon: Daemon) -> dict[str, Any]:
    """The metadata of a dump or a journal segment (no arrays)."""
    safety, backend, tick, writer = daemon.safety, daemon.backend, daemon.tick, daemon.writer
    assert safety is not None and backend is not None  # built before the telemetry worker and the journal start
    writer_process = daemon._writer_process
    with daemon._events_lock:
        events = list(daemon.events)
    limits = backend.limits
    meta: dict[str, Any] = {
        "name": daemon.config.name,
        "joint_names": list(backend.joint_names),
        "control_dt": daemon.period_s,
        "writer_rate_hz": daemon.config.loop.writer_rate_hz,
        "start_time": daemon.started_at,
        "mode_names": {str(int(m)): m.name for m in Mode},
        "kind_names": {str(int(k)): k.name for k in CommandKind},
        "trigger_names": [t.value for t in TRIGGERS],
        "limits": {
            "lower": limits.lower.tolist(),
            "upper": limits.upper.tolist(),
            "soft_lower": safety.soft_lower.tolist(),
            "soft_upper": safety.soft_upper.tolist(),
            "velocity": limits.velocity.tolist(),
            "effort": limits.effort.tolist(),
            "torque_cap": safety.torque_cap.tolist(),
        },
        "default_pos": [daemon.robot.joint(n).default_pos for n in backend.joint_names],
        "policy": daemon.runtime.summary() if daemon.runtime is not None else None,
        "events": events,
        "safety_events": [e.as_dict() for e in tick.safety_events] if tick else [],
        "last_command": {
            "kind": writer.last_kind.name,
            **{k: getattr(writer.last_sent, k).tolist() for k in ("q", "dq", "kp", "kd", "tau")},
        }
        if writer
        else None,
        "stop_reason": daemon.stop_reason,
        # With the writer in its own process, the backend (and its counters) live there.
        "health": writer_process.proxy.health() if writer_process is not None else backend.health.as_dict(),
    }
    return meta
