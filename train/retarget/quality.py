"""Quality report of a retargeted clip: foot skating, ground contact, joint-limit margins, tracking error,
self-collisions and speed, as JSON-ready numbers and as a PNG of their time series.

Every figure is measured on the OUTPUT (forward kinematics of the final clip), against the targets the IK was
given. Definitions (units in the key names):

- ``foot_skating``: horizontal speed of each foot body's frame origin while in stance (source stance): its
  displacement from frame k to k + 1 (both in stance) × fps, m/s.
- ``ground``: ``penetration_max_m`` = how far the lowest robot collision point goes below z = 0 (0 if never);
  ``stance_float_max_m`` = how high the lowest sole of a stance foot is above z = 0 at worst.
- ``joint_limits``: smallest distance of any joint to its hard and soft limits over the clip (negative = beyond), rad.
- ``tracking``: distance between each mapped body (or site) and its target per frame, m (mean and max).
- ``self_collision``: frames on which two robot geoms (not the floor) penetrate by more than the tolerance, the
  deepest penetration and the pair (``mj_collision``; parent/child pairs are excluded by MuJoCo).

:func:`write_plots` uses matplotlib's Agg canvas, imported lazily (no pyplot, headless).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from g1stack.contract.robot_spec import RobotSpec
from g1stack.sim.g1_model import lowest_collision_z, robot_collision_geoms
from g1stack.train.retarget.ik import foot_geoms
from g1stack.train.retarget.pipeline import RetargetResult

PLOT_FILE = "quality.png"
REPORT_FILE_SUFFIX = ".quality.json"
DPI = 100


@dataclass(frozen=True, eq=False)
class QualitySeries:
    """Per-frame series behind the report (for plots). T frames, F feet, B mapped bodies."""

    times: np.ndarray
    """s. Shape: (T,)."""
    sole_z: np.ndarray
    """Lowest sole point of each foot, m. Shape: (T, F)."""
    foot_speed: np.ndarray
    """Horizontal speed of each foot body, m/s. Shape: (T, F)."""
    stance: np.ndarray
    """Shape: (T, F) bool."""
    tracking_err: np.ndarray
    """Body-to-target distance, m. Shape: (T, B)."""
    hard_margin: np.ndarray
    """Smallest joint distance to the hard limits per frame, rad. Shape: (T,)."""
    lowest_z: np.ndarray
    """Lowest robot collision point, m. Shape: (T,)."""
    self_penetration: np.ndarray
    """Deepest robot–robot penetration per frame, m (0 = none). Shape: (T,)."""


def _stats(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"mean": 0.0, "p95": 0.0, "max": 0.0}
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def measure(
    result: RetargetResult, model: mujoco.MjModel, robot: RobotSpec, *, tolerance_m: float
) -> tuple[dict[str, Any], QualitySeries]:
    """The report (JSON-ready) and the series of one retarget on ``model`` / ``robot`` (the G1 it was solved for)."""
    clip, targets = result.clip, result.targets
    t = clip.num_frames
    robot_body = {model.body(i).name for i in range(model.nbody)}
    feet = targets.foot_bodies
    stance = targets.stance

    # foot speed: horizontal displacement of the foot body's frame origin from frame k to k + 1 × fps, m/s; a stance
    # sample needs both frames in stance (central differences would mix in the swing frame next to a stance run)
    foot_speed = np.zeros((t, len(feet)))
    both = np.zeros((t, len(feet)), dtype=bool)
    for f, name in enumerate(feet):
        xy = clip.body(name)[0][:, :2]
        foot_speed[:-1, f] = np.linalg.norm(np.diff(xy, axis=0), axis=-1) * clip.fps
        foot_speed[-1, f] = foot_speed[-2, f]
        both[:-1, f] = stance[:-1, f] & stance[1:, f]

    # per-frame kinematics: soles, lowest point, self-collisions
    data = mujoco.MjData(model)
    sole_sets = [foot_geoms(model, f) for f in feet]
    robot_geoms = robot_collision_geoms(model)

    sole_z = np.empty((t, len(feet)))
    lowest = np.empty(t)
    self_pen = np.zeros(t)
    worst_pair = ("", "")
    worst_depth = 0.0
    for k in range(t):
        data.qpos[:] = result.qpos[k]
        mujoco.mj_kinematics(model, data)
        lowest[k] = lowest_collision_z(model, data, robot_geoms)
        for f, geoms in enumerate(sole_sets):
            sole_z[k, f] = lowest_collision_z(model, data, geoms)
        mujoco.mj_collision(model, data)
        for c in data.contact[: data.ncon]:
            b1, b2 = int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2])
            if b1 == 0 or b2 == 0:
                continue  # the floor: reported as ground penetration
            depth = -float(c.dist)
            if depth > self_pen[k]:
                self_pen[k] = depth
                if depth > worst_depth:
                    worst_depth, worst_pair = depth, (model.body(b1).name, model.body(b2).name)

    # tracking: FK of the mapped bodies (bodies from the clip; sites from data)
    err = np.empty((t, len(targets.body_names)))
    site_ids = {
        n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in targets.body_names if n not in robot_body
    }
    site_pos = {}
    if site_ids:
        pos = {n: np.empty((t, 3)) for n in site_ids}
        for k in range(t):
            data.qpos[:] = result.qpos[k]
            mujoco.mj_kinematics(model, data)
            for n, sid in site_ids.items():
                pos[n][k] = data.site_xpos[sid]
        site_pos = pos
    for i, name in enumerate(targets.body_names):
        achieved = clip.body(name)[0] if name in robot_body else site_pos[name]
        err[:, i] = np.linalg.norm(achieved - targets.pos[:, i], axis=-1)

    # joint limits, in the robot's order
    q = clip.with_joint_order(robot.joint_names).joint_pos
    hm = np.minimum(q - robot.lower, robot.upper - q)  # (T, J), rad, negative beyond
    sm = np.minimum(q - robot.soft_lower, robot.soft_upper - q)
    hard_margin = hm.min(axis=1)
    jh, js = np.unravel_index(np.argmin(hm), hm.shape), np.unravel_index(np.argmin(sm), sm.shape)
    hard = {
        "min_rad": float(hm[jh]),
        "joint": robot.joint_names[jh[1]],
        "frame": int(jh[0]),
        "frames_beyond": int((hm < 0.0).any(axis=1).sum()),
    }
    soft = {
        "min_rad": float(sm[js]),
        "joint": robot.joint_names[js[1]],
        "frame": int(js[0]),
        "frames_beyond": int((sm < 0.0).any(axis=1).sum()),
    }
    speed = np.abs(clip.joint_vel)
    js_ = np.unravel_index(np.argmax(speed), speed.shape)

    in_stance = [foot_speed[both[:, f], f] for f in range(len(feet))]
    stance_sole = np.where(stance, sole_z, -np.inf)
    report: dict[str, Any] = {
        "frames": t,
        "fps": clip.fps,
        "duration_s": clip.duration_s,
        "source_frames": result.source.num_frames,
        "source_fps": result.source.fps,
        "scale": targets.scale,
        "seconds": result.seconds,
        "ik_seconds": result.ik.seconds,
        "source_frames_per_s": result.source.num_frames / result.seconds,
        "ik_iterations_mean": float(result.ik.iterations.mean()),
        "stance_fraction": {f: float(stance[:, i].mean()) for i, f in enumerate(feet)},
        "foot_skating_m_s": {
            **{f: _stats(in_stance[i]) for i, f in enumerate(feet)},
            "all": _stats(np.concatenate(in_stance) if in_stance else np.zeros(0)),
        },
        "ground": {
            "penetration_max_m": float(max(0.0, -lowest.min())),
            "frames_penetrating": int((lowest < -tolerance_m).sum()),
            "stance_float_max_m": float(max(0.0, stance_sole.max())) if stance.any() else 0.0,
            "stance_float_mean_m": float(sole_z[stance].mean()) if stance.any() else 0.0,
            "tolerance_m": tolerance_m,
        },
        "joint_limits": {"hard": hard, "soft": soft},
        "max_joint_speed": {"rad_s": float(speed[js_]), "joint": clip.joint_names[js_[1]], "frame": int(js_[0])},
        "tracking_m": {
            "mean": float(err.mean()),
            "per_body": {
                n: {"mean": float(err[:, i].mean()), "max": float(err[:, i].max())}
                for i, n in enumerate(targets.body_names)
            },
        },
        "self_collision": {
            "frames": int((self_pen > tolerance_m).sum()),
            "max_depth_m": float(self_pen.max()),
            "worst_pair": list(worst_pair) if worst_depth > 0.0 else None,
        },
    }
    series = QualitySeries(
        times=clip.times,
        sole_z=sole_z,
        foot_speed=foot_speed,
        stance=both,
        tracking_err=err,
        hard_margin=hard_margin,
        lowest_z=lowest,
        self_penetration=self_pen,
    )
    return report, series


def write_report(report: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write the report as indented JSON. Returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(report, indent=2) + "\n")
    return p


def write_plots(
    series: QualitySeries,
    path: str | os.PathLike[str],
    *,
    feet: tuple[str, ...],
    bodies: tuple[str, ...],
    title: str = "",
) -> Path:
    """A 4-panel PNG: sole heights with stance shaded, foot speeds, tracking errors, joint-limit margin."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 10.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    t = series.times
    for f, name in enumerate(feet):
        line = axes[0].plot(t, series.sole_z[:, f] * 100.0, label=name)[0]
        axes[0].fill_between(
            t,
            0,
            1,
            where=series.stance[:, f],
            transform=axes[0].get_xaxis_transform(),
            color=line.get_color(),
            alpha=0.12,
            linewidth=0,
        )
        axes[1].plot(t, np.where(series.stance[:, f], series.foot_speed[:, f], np.nan), label=f"{name} (stance)")
    axes[0].plot(t, series.lowest_z * 100.0, color="k", linewidth=0.8, label="lowest point")
    axes[0].set_ylabel("sole height [cm]\n(stance shaded)")
    axes[1].set_ylabel("stance foot speed [m/s]")
    for i, name in enumerate(bodies):
        axes[2].plot(t, series.tracking_err[:, i] * 100.0, linewidth=0.8, label=name)
    axes[2].set_ylabel("tracking error [cm]")
    axes[3].plot(t, series.hard_margin, label="closest joint to a hard limit")
    axes[3].plot(t, series.self_penetration * 100.0, label="self-penetration [cm]")
    axes[3].set_ylabel("margin [rad]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=4, loc="upper right")
    if title:
        fig.suptitle(title)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, format="png", dpi=DPI)
    return p
