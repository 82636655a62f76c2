"""``g1stack log plot``: the four PNGs of a deploy session (joint tracking, commands vs limits, loop timing, safety
events) from its blackbox, read through ``telemetry.load_log``. Needs the plot extra (matplotlib, imported lazily with
the Agg backend), which the robot never installs: the daemon itself never imports this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from g1stack.deploy.telemetry import load_log

if TYPE_CHECKING:
    from matplotlib.axes import Axes  # the plot extra; read for its types only
    from matplotlib.figure import Figure

PLOTS: tuple[str, ...] = ("joint_tracking", "commands_vs_limits", "loop_timing", "safety_events")
"""The PNGs ``plot_log`` writes (``<name>.png``)."""

_MODE_COLOURS = {0: "#dddddd", 1: "#f6d8a8", 2: "#cfe3f7", 3: "#d3f0d0", 4: "#f4b6b6"}


def _pyplot() -> ModuleType:
    """matplotlib with the Agg backend, imported only here (it is not a core dependency of g1stack)."""
    try:
        import matplotlib
    except ImportError as exc:
        from g1stack.contract.errors import G1StackError

        raise G1StackError("`g1stack log plot` needs matplotlib: pip install 'matplotlib>=3.7'") from exc
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _shade_modes(ax: Axes, t: np.ndarray, mode: np.ndarray) -> None:
    if t.size == 0:
        return
    change = np.flatnonzero(np.diff(mode.astype(np.int64))) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [t.size - 1]])
    for s, e in zip(starts, ends, strict=True):
        ax.axvspan(t[s], t[e], color=_MODE_COLOURS.get(int(mode[s]), "#ffffff"), alpha=0.5, lw=0)


def plot_log(source: str | Path, out_dir: str | Path, *, joints: Sequence[str] | None = None) -> list[Path]:
    """Write the PLOTS of a blackbox (file or session folder) into ``out_dir``; returns the PNG paths.

    joints: the joints to draw in the per-joint figures (default: all). Needs matplotlib (imported lazily).
    """
    arrays, meta = load_log(source)
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(meta.get("joint_names", []))
    t_abs = arrays["t"]
    t0 = float(meta.get("start_time", t_abs[0] if t_abs.size else 0.0))
    t = t_abs - t0
    mode = arrays["mode"]
    pick = [names.index(j) for j in joints] if joints else list(range(len(names)))
    cols = 4
    rows = max(1, -(-len(pick) // cols))
    mode_names = meta.get("mode_names", {})
    written: list[Path] = []

    # 1. joint tracking: measured q vs commanded target q*.
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 2.2 * rows), sharex=True, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(pick):
            ax.axis("off")
            continue
        j = pick[k]
        _shade_modes(ax, t, mode)
        # Targets of commands without position gain (DAMP, PASSIVE) are not drawn: they command nothing.
        ax.plot(t, np.where(arrays["cmd_kp"][:, j] > 0.0, arrays["cmd_q"][:, j], np.nan), lw=0.8, label="target q*")
        ax.plot(t, arrays["q"][:, j], lw=0.8, label="measured q")
        ax.set_title(names[j].replace("_joint", ""), fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle("joint tracking [rad] (background: mode)", fontsize=10)
    fig.supxlabel("time [s]", fontsize=8)
    fig.tight_layout()
    written.append(_save(fig, out / "joint_tracking.png", plt))

    # 2. commands vs limits: targets normalised to the hard range, torque estimate vs effort.
    limits = meta.get("limits", {})
    lower = np.asarray(limits.get("lower", []), dtype=float)
    upper = np.asarray(limits.get("upper", []), dtype=float)
    soft_lo = np.asarray(limits.get("soft_lower", lower), dtype=float)
    soft_hi = np.asarray(limits.get("soft_upper", upper), dtype=float)
    effort = np.asarray(limits.get("effort", []), dtype=float)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    if lower.size == len(names) and len(names):
        span = upper - lower
        # A target without position gain (DAMP, PASSIVE) commands nothing: leave it out.
        targets = np.where(arrays["cmd_kp"] > 0.0, arrays["cmd_q"], np.nan)
        rel = (targets - lower) / span
        for j in pick:
            ax1.plot(t, rel[:, j], lw=0.6)
        ax1.axhline(0.0, color="k", lw=1)
        ax1.axhline(1.0, color="k", lw=1, label="hard limits")
        ax1.axhline(float(np.min((soft_lo - lower) / span)), color="r", ls="--", lw=0.8, label="soft limits")
        ax1.axhline(float(np.max((soft_hi - lower) / span)), color="r", ls="--", lw=0.8)
        ax1.set_ylabel("target (kp > 0) within range\n(0 = lower, 1 = upper)")
        ax1.legend(fontsize=8, loc="upper right")
    if effort.size == len(names) and len(names):
        with np.errstate(invalid="ignore"):
            tau = (
                arrays["cmd_kp"] * (arrays["cmd_q"] - arrays["q"])
                + arrays["cmd_kd"] * (arrays["cmd_dq"] - arrays["dq"])
                + arrays["cmd_tau"]
            )
        for j in pick:
            ax2.plot(t, tau[:, j] / effort[j], lw=0.6)
        ax2.axhline(1.0, color="k", lw=1, label="effort limit")
        ax2.axhline(-1.0, color="k", lw=1)
        ax2.set_ylabel("estimated torque / effort\nkp(q*−q)+kd(dq*−dq)+τ")
        ax2.legend(fontsize=8, loc="upper right")
    ax2.set_xlabel("time [s]")
    fig.suptitle("commands vs limits (every joint)", fontsize=10)
    fig.tight_layout()
    written.append(_save(fig, out / "commands_vs_limits.png", plt))

    # 3. loop timing: tick compute, wake-up lateness, policy period, writer lateness.
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    period = float(meta.get("control_dt", 0.02))
    panels = [
        (axes[0, 0], arrays["t_tick"] * 1e6, "policy tick compute [µs]"),
        (axes[0, 1], arrays["lateness"] * 1e6, "policy wake-up lateness [µs]"),
        (axes[1, 0], (np.diff(t_abs) - period) * 1e6 if t_abs.size > 1 else np.zeros(0), "policy period error [µs]"),
        (axes[1, 1], arrays.get("w_late", np.zeros(0)) * 1e6, "writer send lateness [µs] (500 Hz)"),
    ]
    for ax, values, title in panels:
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=60, color="#4477aa")
            med, p99 = np.median(v), np.percentile(v, 99)
            ax.axvline(med, color="k", lw=1, label=f"median {med:.0f}")
            ax.axvline(p99, color="r", lw=1, label=f"p99 {p99:.0f}")
            ax.legend(fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.set_yscale("log")
    fig.suptitle(f"loop timing (overruns: {int(np.count_nonzero(arrays['overrun']))} in the ring)", fontsize=10)
    fig.tight_layout()
    written.append(_save(fig, out / "loop_timing.png", plt))

    # 4. safety events: mode timeline, verdicts, events.
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 6), sharex=True, height_ratios=[1, 2])
    ax1.step(t, mode, where="post", color="k")
    ax1.set_yticks(range(5))
    ax1.set_yticklabels([mode_names.get(str(i), str(i)) for i in range(5)], fontsize=8)
    ax1.set_title("mode", fontsize=9)
    triggers = meta.get("trigger_names", [])
    ax2.step(t, arrays["verdict"], where="post", color="#aa3377", lw=0.8)
    ax2.set_yticks(range(len(triggers) + 1))
    ax2.set_yticklabels(["none", *triggers], fontsize=8)
    for event in meta.get("events", []):
        if event.get("kind") in ("safety", "watchdog", "error"):
            x = float(event.get("time", t0)) - t0
            ax2.axvline(x, color="r", lw=0.8, ls="--")
            ax2.text(x, 0.5, str(event.get("reason", ""))[:60], rotation=90, fontsize=7, va="bottom")
    ax2.set_title(f"safety verdicts and events ({len(meta.get('safety_events', []))} safety events)", fontsize=9)
    ax2.set_xlabel("time [s]")
    fig.tight_layout()
    written.append(_save(fig, out / "safety_events.png", plt))
    return written


def _save(fig: Figure, path: Path, plt: ModuleType) -> Path:
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
