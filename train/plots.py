"""PNG plots of a training run's learning curves and of an evaluation's tracking errors.

matplotlib is imported lazily and used through its object API with the Agg canvas (no ``pyplot``): no global
backend switch, no figure registry to leak, works headless.

**metrics.jsonl** (``plot_learning_curves``): one JSON object per line, one line per training iteration, as the
PPO runner appends them. Numbers are plotted against the first x key any row has: ``env_steps`` (then
``total_env_steps``, ``total_steps``, ``global_step``, ``timesteps``, and ``iteration`` as a last resort). Which
keys become which figure (a figure whose keys are all absent is not written; a key missing from some rows is
plotted over the rows that have it; NaN, infinities, strings, booleans and nested values are skipped):

======================  ==================================================================================
file                    keys
======================  ==================================================================================
``mean_reward.png``     ``mean_reward``, ``reward_mean``, ``reward/mean``, ``reward/total``, ``train/mean_reward``
``episode.png``         every ``episode/…`` key (length, return, …), ``mean_episode_length``, ``episode_length``
``reward_terms.png``    every other ``reward/…`` key: one panel per reward term
``tracking_errors.png`` every ``error/…`` key: one panel per tracking error
``ppo.png``             keys whose last ``/``-part is a PPO statistic: ``kl`` / ``approx_kl`` / ``mean_kl``
                        (log y), ``lr`` / ``learning_rate`` (log y), ``value_loss``, ``surrogate_loss``,
                        ``entropy``, ``clip_fraction``; e.g. ``ppo/kl`` or ``value_loss``
======================  ==================================================================================

A last line cut short (a run killed while appending) is ignored; any other line that is not a JSON object is an
error naming its line number.

**Evaluation report** (``plot_tracking_errors``): a JSON object ::

    {
      "per_joint_error_rad": {"left_hip_pitch_joint": 0.041, ...},   # mean |q − q_ref| per joint, rad
      "per_body_error_m":    {"pelvis": 0.023, "torso_link": 0.031, ...},  # mean body position error, m
      "title": "walk_01, 10 episodes"                                  # optional
    }

Either section may be absent (not both); names are plotted in the order given (joint order), values must be
finite numbers ≥ 0. Other keys are ignored, so a full evaluation report can be passed as it is.
"""

from __future__ import annotations

import json
import math
import os
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.contract.dataclass_io import json_float
from g1stack.train.run_log import read_rows

if TYPE_CHECKING:
    from matplotlib.figure import Figure

X_KEYS: tuple[str, ...] = ("env_steps", "total_env_steps", "total_steps", "global_step", "timesteps", "iteration")
"""Candidate x-axis keys, in order of preference (env steps first; iteration only when no step count is logged)."""

MEAN_REWARD_KEYS: tuple[str, ...] = ("mean_reward", "reward_mean", "reward/mean", "reward/total", "train/mean_reward")
"""Keys of the mean reward per step or per episode (``mean_reward.png``)."""

EPISODE_KEYS: tuple[str, ...] = ("mean_episode_length", "episode_length")
"""Top-level keys that join the ``episode/…`` keys in ``episode.png``."""

PPO_STATS: dict[str, tuple[str, ...]] = {
    "kl": ("kl", "approx_kl", "mean_kl"),
    "learning rate": ("lr", "learning_rate"),
    "value loss": ("value_loss", "value_function_loss", "loss_value"),
    "surrogate loss": ("surrogate_loss", "surrogate", "policy_loss"),
    "entropy": ("entropy",),
    "clip fraction": ("clip_fraction", "clipfrac"),
}
"""PPO statistic → the last ``/``-parts of the keys that hold it (``ppo.png``, one panel each, in this order)."""

LOG_Y = frozenset({"kl", "learning rate"})
"""PPO statistics drawn on a log y axis when all their values are > 0 (they move by decades)."""

DPI = 100
"""Resolution of the PNGs, dots per inch."""

PANEL_SIZE_IN = (4.6, 3.2)
"""Width and height of one learning-curve panel, inches (460 × 320 px at DPI)."""


# -- reading -------------------------------------------------------------------------------------------------------


def read_metrics(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a metrics.jsonl file, in order (:func:`g1stack.train.run_log.read_rows`).

    Blank lines are skipped; a last line without its newline that does not parse (a run killed mid-append) is
    dropped. ValueError for a missing file, a malformed line elsewhere (with its number) or a non-object line.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"metrics file {path} does not exist; pass the run's metrics.jsonl")
    return read_rows(path)


@dataclass(frozen=True)
class Series:
    """One logged quantity against the x axis. Shapes: ``x`` and ``y`` (num_points,), float64."""

    key: str
    x: np.ndarray
    y: np.ndarray


def _series(rows: Sequence[Mapping[str, Any]], x_key: str, key: str) -> Series | None:
    pairs = [(json_float(r.get(x_key)), json_float(r.get(key))) for r in rows]
    points = [(x, y) for x, y in pairs if x is not None and y is not None]
    if not points:
        return None
    xy = np.array(points, dtype=np.float64)
    return Series(key, xy[:, 0], xy[:, 1])


def _x_key(rows: Sequence[Mapping[str, Any]]) -> str | None:
    for key in X_KEYS:
        if any(json_float(r.get(key)) is not None for r in rows):
            return key
    return None


# -- drawing -------------------------------------------------------------------------------------------------------


def _new_figure(width_in: float, height_in: float, *, constrained: bool) -> Figure:
    """A figure on its own Agg canvas. ``constrained`` layout fits long tick labels but draws the figure twice."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained" if constrained else None)
    FigureCanvasAgg(fig)  # attaches itself as fig.canvas
    return fig


def _save(fig: Figure, path: Path) -> Path:
    """Write the PNG via a temp file in the same folder and ``os.replace`` (a viewer never reads half a file)."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.tmp.png")
    try:
        fig.savefig(tmp, format="png", dpi=DPI)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _panels(
    out: Path,
    title: str,
    x_label: str,
    panels: Sequence[tuple[str, Sequence[Series], bool]],
) -> Path:
    """One figure with a panel per ``(panel title, series, log y)``, up to 3 per row."""
    cols = min(3, len(panels))
    nrows = math.ceil(len(panels) / cols)
    width, height = PANEL_SIZE_IN[0] * cols, PANEL_SIZE_IN[1] * nrows + 0.4  # + 0.4 in for the figure title
    fig = _new_figure(width, height, constrained=False)
    fig.suptitle(title)
    # Fixed margins in inches (short numeric tick labels only), turned into figure fractions.
    margins = {"left": 0.75 / width, "right": 1.0 - 0.2 / width, "bottom": 0.55 / height, "top": 1.0 - 0.75 / height}
    axes = fig.subplots(nrows, cols, squeeze=False, gridspec_kw={**margins, "wspace": 0.25, "hspace": 0.45}).ravel()
    for ax, (name, series, log_y) in zip(axes, panels, strict=False):
        for s in series:
            marker = "o" if s.x.size <= 30 else None  # few points: show where they are
            ax.plot(s.x, s.y, marker=marker, markersize=3, linewidth=1.2, label=s.key)
        if log_y and all(np.all(s.y > 0.0) for s in series):
            ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(x_label)
        ax.grid(True, alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=8)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    return _save(fig, out)


def plot_learning_curves(metrics_jsonl: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> list[Path]:
    """PNGs of a run's learning curves in ``out_dir`` (created): the figures of the module docstring whose keys
    the file holds, in that order. Returns the paths written.

    ValueError when the file is missing, holds no rows (an empty file: no iteration logged yet), has no x key
    (``X_KEYS``) or no key any figure plots.
    """
    rows = read_metrics(metrics_jsonl)
    if not rows:
        raise ValueError(
            f"metrics file {metrics_jsonl} holds no rows: the run has not logged an iteration yet (or the file is "
            "empty); nothing to plot"
        )
    x_key = _x_key(rows)
    if x_key is None:
        raise ValueError(f"{metrics_jsonl}: no row has a numeric x key; expected one of {list(X_KEYS)}")
    x_label = "env steps" if x_key != "iteration" else "iteration"
    keys = list(dict.fromkeys(k for r in rows for k in r))  # every key, in first-seen order

    def bare(key: str) -> str:
        """The runner logs the env's figures as ``env/<group>/<name>``; the groups below match either form."""
        return key.removeprefix("env/")

    def series(names: Sequence[str]) -> list[Series]:
        found = (_series(rows, x_key, k) for k in names if k != x_key)
        return [s for s in found if s is not None]

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    mean = series([k for k in MEAN_REWARD_KEYS if k in keys])
    if mean:
        written.append(_panels(out / "mean_reward.png", "mean reward", x_label, [("mean reward", mean, False)]))

    episode = series([k for k in keys if bare(k).startswith("episode/") or k in EPISODE_KEYS])
    if episode:
        written.append(_panels(out / "episode.png", "episodes", x_label, [(s.key, [s], False) for s in episode]))

    terms = series([k for k in keys if bare(k).startswith("reward/") and k not in MEAN_REWARD_KEYS])
    if terms:
        panels = [(bare(s.key).removeprefix("reward/"), [s], False) for s in terms]
        written.append(_panels(out / "reward_terms.png", "reward terms", x_label, panels))

    errors = series([k for k in keys if bare(k).startswith("error/")])
    if errors:
        panels = [(bare(s.key).removeprefix("error/"), [s], False) for s in errors]
        written.append(_panels(out / "tracking_errors.png", "tracking errors", x_label, panels))

    ppo_panels = []
    for stat, aliases in PPO_STATS.items():
        found = series([k for k in keys if k.rsplit("/", 1)[-1] in aliases])
        if found:
            ppo_panels.append((stat, found, stat in LOG_Y))
    if ppo_panels:
        written.append(_panels(out / "ppo.png", "PPO", x_label, ppo_panels))

    if not written:
        raise ValueError(
            f"{metrics_jsonl}: none of its keys is plotted (keys: {keys}); see g1stack.train.plots for the names"
        )
    return written


# -- evaluation report ---------------------------------------------------------------------------------------------


def _errors(report: Mapping[str, Any], key: str, source: str) -> dict[str, float] | None:
    section = report.get(key)
    if section is None:
        return None
    if not isinstance(section, Mapping) or not section:
        raise ValueError(f"{source}: {key!r} must be a non-empty object of name → error, got {section!r:.80}")
    out: dict[str, float] = {}
    for name, value in section.items():
        number = json_float(value)
        if number is None or number < 0.0:
            raise ValueError(f"{source}: {key}[{name!r}] must be a finite number >= 0, got {value!r}")
        out[str(name)] = number
    return out


def _bars(path: Path, title: str, values: Mapping[str, float], unit: str) -> Path:
    names = list(values)
    v = np.array([values[n] for n in names])
    fig = _new_figure(7.5, 1.6 + 0.24 * len(names), constrained=True)  # 0.24 in per bar: 8 pt labels do not overlap
    ax = fig.subplots()
    y = np.arange(len(names))
    ax.barh(y, v, color="tab:blue")
    ax.set_yticks(y, names, fontsize=8)
    ax.invert_yaxis()  # first name on top: the order given (joint order)
    mean = float(v.mean())
    ax.axvline(mean, color="tab:red", linestyle="--", linewidth=1.0, label=f"mean {mean:.3g} {unit}")
    worst = int(np.argmax(v))
    ax.set_title(f"{title}: worst {names[worst]} {v[worst]:.3g} {unit}", fontsize=10)
    ax.set_xlabel(f"error, {unit}")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_tracking_errors(
    eval_json: str | os.PathLike[str] | Mapping[str, Any], out_dir: str | os.PathLike[str]
) -> list[Path]:
    """Bar charts of an evaluation's per-joint (rad) and per-body (m) tracking errors in ``out_dir`` (created):
    ``per_joint_error.png`` and ``per_body_error.png``, those whose section the report has (see the module
    docstring for the JSON). ``eval_json``: the report's path, or the parsed object. Returns the paths written.
    """
    if isinstance(eval_json, Mapping):
        report: Any = eval_json
        source = "evaluation report"
    else:
        path = Path(eval_json)
        source = str(path)
        if not path.is_file():
            raise ValueError(f"evaluation report {path} does not exist")
        try:
            report = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    if not isinstance(report, Mapping):
        raise ValueError(f"{source} must be a JSON object, got {type(report).__name__}")
    joints = _errors(report, "per_joint_error_rad", source)
    bodies = _errors(report, "per_body_error_m", source)
    if joints is None and bodies is None:
        raise ValueError(
            f"{source} has neither 'per_joint_error_rad' nor 'per_body_error_m' (keys: {sorted(report)}); "
            "nothing to plot"
        )
    title = str(report.get("title", "") or "")
    prefix = f"{title}: " if title else ""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if joints is not None:
        written.append(_bars(out / "per_joint_error.png", f"{prefix}joint position error", joints, "rad"))
    if bodies is not None:
        written.append(_bars(out / "per_body_error.png", f"{prefix}body position error", bodies, "m"))
    return written
