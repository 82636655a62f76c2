"""sim2sim: the identical daemon against the MuJoCo backend, headless, with a JSON report and plots.

``g1stack deploy --backend sim --headless --duration S --report DIR`` (or ``--profile
configs/deploy/sim_standing.yaml``) runs ``Daemon`` unchanged — same loops, safety layer, state machine, control
API — against the sim backend in real time, samples the simulated pelvis (privileged: position and orientation from
the physics, only for the report; nothing of it reaches the policy or the safety layer) and writes
``DIR/report.json``:

==========================  ==================================================================================
key                         meaning
==========================  ==================================================================================
``ok``                      not fell and no safety event
``fell``                    the pelvis dropped below ``FELL_HEIGHT`` or tilted beyond ``FELL_TILT_DEG``
``max_tilt_deg``            largest angle between the pelvis z axis and world up, from the IMU, in STAND and RUN, °
                            (``max_tilt_deg_run``: RUN only; ``max_tilt_deg_simulator``: the simulator's pelvis)
``min_pelvis_height_m``     lowest pelvis height during the run (simulator), m
``tracking``                joint error to the command target and to the default pose (rad, RMS and max), and
                            to the reference motion when the policy has one
``loop`` / ``writer``       timing: tick compute, wake-up lateness and period error (median/p99 µs), overruns
``safety_events``           every trigger, with its reason; ``transitions``: every mode change
==========================  ==================================================================================

plus the blackbox, the session log, the PNG plots of ``g1stack log plot`` (when matplotlib is installed) and
``DIR/pelvis.npz``, the simulator's pelvis samples for a replay (``g1stack.sim.replay`` renders them; nothing here
renders): ``t`` (s since the daemon's start, the clock of the blackbox's ``t − meta.start_time``, shape (T,)),
``pos`` (m, world, (T, 3)) and ``quat`` (w, x, y, z, (T, 4)).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.contract.dataclass_io import json_float, json_safe
from g1stack.deploy.config import DeployConfig
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.state_machine import Mode
from g1stack.deploy.telemetry import load_log, stats_us
from g1stack.sampler import SamplerThread

log = logging.getLogger(__name__)

FELL_HEIGHT = 0.5
"""A pelvis below this height has fallen, m (standing: 0.75 m; the fall trigger's default is 0.35 m)."""
FELL_TILT_DEG = 45.0
"""A pelvis tilted beyond this has fallen, °."""


def tilt_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and world up for (…, 4) quaternions (w, x, y, z), °."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    norm2 = w * w + x * x + y * y + z * z
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.clip((w * w - x * x - y * y + z * z) / norm2, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


PELVIS_FILE = "pelvis.npz"
"""The pelvis samples in the report folder (see the module docstring)."""


class PelvisMonitor(SamplerThread):
    """Samples the simulator's pelvis pose at ``rate_hz`` on its own thread (report only; never fed back)."""

    def __init__(self, plant: Any, rate_hz: float = 50.0) -> None:
        super().__init__(1.0 / rate_hz, "sim2sim-monitor")
        self.plant = plant
        self.t: list[float] = []
        """Sample times, s, ``time.monotonic()`` (the daemon's clock)."""
        self.height: list[float] = []
        """Pelvis height, m."""
        self.tilt: list[float] = []
        """Pelvis tilt from world up, °."""
        self.pos: list[np.ndarray] = []
        """Pelvis position, m, world. Each shape (3,)."""
        self.quat: list[np.ndarray] = []
        """Pelvis orientation, w, x, y, z, body → world. Each shape (4,)."""

    def sample(self) -> bool:
        try:
            pos, quat = self.plant.pelvis_pose()
        except Exception:  # the plant went away at shutdown
            return False
        now = time.monotonic()
        # Appended value lists first, time last: a reader that sees len(t) samples sees them all complete.
        self.pos.append(np.asarray(pos, dtype=np.float64))
        self.quat.append(np.asarray(quat, dtype=np.float64))
        self.height.append(float(pos[2]))
        self.tilt.append(float(tilt_deg(quat)))
        self.t.append(now)
        return True

    def save(self, path: str | Path, start_time: float) -> Path:
        """Write the samples to ``path`` (npz): ``t`` (s since ``start_time``, a monotonic time), ``pos`` (T, 3) m,
        ``quat`` (T, 4) w, x, y, z. Call after :meth:`stop`."""
        n = len(self.t)
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp.npz")
        np.savez(
            tmp,
            t=np.asarray(self.t[:n], dtype=np.float64) - float(start_time),
            pos=np.asarray(self.pos[:n], dtype=np.float64).reshape(n, 3),
            quat=np.asarray(self.quat[:n], dtype=np.float64).reshape(n, 4),
        )
        tmp.replace(out)
        return out


def _plant_of(daemon: Daemon) -> Any | None:
    plant = getattr(daemon.backend, "plant", None)
    return plant if plant is not None and hasattr(plant, "pelvis_pose") else None


def run_sim2sim(
    config: DeployConfig,
    *,
    duration_s: float,
    report_dir: str | Path,
    plots: bool = True,
    console_log: bool = False,
    daemon: Daemon | None = None,
) -> dict[str, Any]:
    """Run the daemon for ``duration_s`` against the configured (simulated) backend; write and return the report.

    The session outputs (config.yaml, session.log, blackbox.npz) go into ``report_dir`` too. Stops early on a
    signal or ``ctl stop``-then-quit; the report says why it stopped.
    """
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    if daemon is None:
        # The blackbox must hold the whole run, start-up included, for the report.
        blackbox_s = max(config.telemetry.blackbox_s, duration_s + 10.0)
        config = config.replace(telemetry=dataclasses.replace(config.telemetry, blackbox_s=blackbox_s))
        daemon = Daemon(config, session_dir=out, console_log=console_log)
    monitor: PelvisMonitor | None = None
    wall0 = time.monotonic()
    try:
        daemon.start()
        plant = _plant_of(daemon)
        if plant is not None:
            monitor = PelvisMonitor(plant).start()
        daemon.wait_until_stopped(duration_s)
    finally:
        # The pelvis samples end before the shutdown: the robot is damped then, and may sit down.
        if monitor is not None:
            monitor.stop()
        daemon.shutdown(reason=daemon.stop_reason or "sim2sim end")
    report = build_report(daemon, monitor, wall_s=time.monotonic() - wall0, duration_s=duration_s)
    if monitor is not None and monitor.t:
        # The blackbox's clock origin (meta start_time), so a replay joins the two by time.
        start = float(getattr(daemon, "started_at", math.nan))
        report["pelvis_samples"] = str(monitor.save(out / PELVIS_FILE, start if math.isfinite(start) else monitor.t[0]))
    if plots:
        try:
            from g1stack.deploy.log_plots import plot_log

            report["plots"] = [str(p) for p in plot_log(out, out / "plots")]
        except Exception as exc:  # missing matplotlib must not lose the report
            report["plots"] = []
            report["plots_error"] = str(exc)
    (out / "report.json").write_text(json.dumps(json_safe(report), indent=2, default=str))
    return report


def build_report(daemon: Daemon, monitor: PelvisMonitor | None, *, wall_s: float, duration_s: float) -> dict[str, Any]:
    """The sim2sim report from a finished daemon (its final blackbox) and the pelvis samples."""
    if daemon.final_dump is None:
        return {"ok": False, "error": f"the daemon left no blackbox ({daemon.stop_reason})"}
    arrays, meta = load_log(daemon.final_dump)
    mode = arrays["mode"]
    active = (mode == Mode.STAND) | (mode == Mode.RUN)
    tilt = tilt_deg(arrays["imu_quat"])
    error = arrays["q"] - arrays["cmd_q"]
    default = np.asarray(meta["default_pos"])
    default_error = arrays["q"] - default
    run = mode == Mode.RUN
    tracking: dict[str, Any] = {
        "ticks": int(np.count_nonzero(active)),
        "rms_target_error_rad": _rms(error[active]),
        "max_target_error_rad": _max_abs(error[active]),
        "rms_default_pose_error_rad": _rms(default_error[run]),
        "max_default_pose_error_rad": _max_abs(default_error[run]),
        "motion": None,
    }
    runtime = daemon.runtime
    if runtime is not None and runtime.motion is not None and np.any(run):
        frames = np.clip(arrays["ref_frame"][run], 0, runtime.motion.num_ticks - 1)
        names = list(meta["joint_names"])
        policy_names = list(runtime.spec.robot.joint_names)
        cols = [policy_names.index(n) for n in names if n in policy_names]
        joints = [i for i, n in enumerate(names) if n in policy_names]
        ref = runtime.motion.joint_pos[frames][:, cols]
        motion_error = arrays["q"][run][:, joints] - ref
        tracking["motion"] = {
            "id": runtime.motion.ref.id,
            "rms_rad": _rms(motion_error),
            "max_rad": _max_abs(motion_error),
        }

    from g1stack.deploy.target_smoothness import smoothness

    tracking["smoothness"] = smoothness(arrays["cmd_q"][run], float(meta["control_dt"]))
    tick = daemon.tick
    start = float(meta.get("start_time", 0.0))
    events = [{**e.as_dict(), "t_s": e.time - start} for e in tick.safety_events] if tick else []
    heights = np.asarray(monitor.height) if monitor is not None and monitor.height else np.zeros(0)
    plant_tilt = np.asarray(monitor.tilt) if monitor is not None and monitor.tilt else np.zeros(0)
    max_tilt = float(np.nanmax(tilt[active])) if np.any(active) else float("nan")
    min_height = float(heights.min()) if heights.size else float("nan")
    fell = bool(
        (heights.size and min_height < FELL_HEIGHT)
        or (plant_tilt.size and plant_tilt.max() > FELL_TILT_DEG)
        or (math.isfinite(max_tilt) and max_tilt > FELL_TILT_DEG)
    )
    t = arrays["t"]
    period = float(meta["control_dt"])
    policy_loop, writer_loop = daemon.policy_loop, daemon.writer_loop
    wt = arrays["w_t"]
    w_sent = wt + arrays["w_late"]
    writer_period = 1.0 / float(meta["writer_rate_hz"])
    time_in = {m.name: float(np.count_nonzero(mode == m) * period) for m in Mode}
    report: dict[str, Any] = {
        "ok": (not fell) and not events,
        "fell": fell,
        "stop_reason": daemon.stop_reason,
        "duration_s": duration_s,
        "wall_s": wall_s,
        "backend": daemon.backend.backend_name if daemon.backend else None,
        "hardware": daemon.config.hardware.profile if isinstance(daemon.config.hardware.profile, dict) else None,
        "policy": meta.get("policy"),
        "time_in_state_s": time_in,
        "max_tilt_deg": json_float(max_tilt),
        "max_tilt_deg_run": json_float(float(np.nanmax(tilt[run]))) if np.any(run) else None,
        "max_tilt_deg_simulator": json_float(float(plant_tilt.max())) if plant_tilt.size else None,
        "min_pelvis_height_m": json_float(min_height),
        "final_pelvis_height_m": float(heights[-1]) if heights.size else None,
        "tracking": tracking,
        "loop": {
            "period_s": period,
            "ticks": policy_loop.ticks if policy_loop else 0,
            "overruns": policy_loop.overruns if policy_loop else 0,
            "missed_deadlines": policy_loop.missed_deadlines if policy_loop else 0,
            "rebases": policy_loop.rebases if policy_loop else 0,
            "tick_compute": stats_us(arrays["t_tick"].astype(np.float64)),
            "wake_lateness": stats_us(arrays["lateness"].astype(np.float64)),
            "period_error": stats_us(np.abs(np.diff(t) - period)) if t.size > 1 else stats_us(np.zeros(0)),
            "realtime": policy_loop.realtime_note if policy_loop else "",
        },
        "writer": {
            "rate_hz": float(meta["writer_rate_hz"]),
            "cycles": writer_loop.ticks if writer_loop else 0,
            "overruns": writer_loop.overruns if writer_loop else 0,
            "send_lateness": stats_us(arrays["w_late"].astype(np.float64)),
            "period_error": stats_us(np.abs(np.diff(w_sent) - writer_period)) if w_sent.size > 1 else None,
            "read": stats_us(arrays["w_read"].astype(np.float64)),
            "write": stats_us(arrays["w_write"].astype(np.float64)),
            "watchdog_trips": daemon.writer.watchdog_trips if daemon.writer else 0,
        },
        "safety_event_count": len(events),
        "safety_events": events,
        "transitions": [
            {**e, "t_s": float(e["time"]) - start} for e in meta.get("events", []) if e.get("kind") == "transition"
        ],
        "session_dir": str(daemon.session_dir),
    }
    return report


def _rms(values: np.ndarray) -> float | None:
    v = values[np.isfinite(values)] if values.size else values
    return float(np.sqrt(np.mean(v * v))) if v.size else None


def _max_abs(values: np.ndarray) -> float | None:
    v = values[np.isfinite(values)] if values.size else values
    return float(np.max(np.abs(v))) if v.size else None
