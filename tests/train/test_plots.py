"""Learning-curve and tracking-error plots (train/plots.py): which PNGs a metrics file gives, and its refusals."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from g1stack.contract import g1_robot_spec
from g1stack.train.plots import plot_learning_curves, plot_tracking_errors, read_metrics

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def write_jsonl(path: Path, rows: list[dict[str, Any]], *, tail: str = "") -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + tail)
    return path


def full_rows(n: int = 12) -> list[dict[str, Any]]:
    """n iterations of 4096 envs × 24 steps (98304 env steps each) with every kind of key the plots know."""
    rows = []
    for i in range(n):
        rows.append(
            {
                "iteration": i + 1,
                "env_steps": (i + 1) * 98304,
                "wall_time_s": 3.0 * i,
                "mean_reward": 0.05 * i,
                "episode/length": 20.0 + 5 * i,
                "episode/return": 1.5 * i,
                "reward/joint_pos": 0.3 + 0.02 * i,
                "reward/anchor_ori": 0.1 + 0.01 * i,
                "error/joint_pos_rad": 0.4 / (i + 1),
                "error/body_pos_m": 0.2 / (i + 1),
                "ppo/kl": 0.008 + 0.001 * (i % 3),
                "ppo/learning_rate": 1e-3 * 1.5 ** (i % 4),
                "ppo/value_loss": 2.0 / (i + 1),
                "run": "abc",  # a string: skipped
            }
        )
    return rows


TAB_BLUE = np.array([31, 119, 180])  # matplotlib's first colour (#1f77b4): the first line of a panel, the bars


def assert_png(path: Path, *, min_width: int = 400) -> int:
    """A real PNG (magic bytes, PIL decodes it) of plot size with data drawn on it; returns its blue pixel count."""
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.width >= min_width and im.height >= 150
        rgb = np.asarray(im.convert("RGB")).astype(np.int16)
    # A blank 460×360 canvas is 1.5 kB, empty axes with ticks 8.3 kB (measured, matplotlib 3.11).
    assert path.stat().st_size > 5_000
    blue = int(np.count_nonzero(np.all(np.abs(rgb - TAB_BLUE) <= 10, axis=-1)))
    assert blue > 100  # a curve or bars were drawn, not only axes
    return blue


def test_a_full_metrics_file_gives_every_figure(tmp_path: Path) -> None:
    metrics = write_jsonl(tmp_path / "metrics.jsonl", full_rows())
    paths = plot_learning_curves(metrics, tmp_path / "plots")
    names = ["mean_reward.png", "episode.png", "reward_terms.png", "tracking_errors.png", "ppo.png"]
    assert [p.name for p in paths] == names
    assert all(p.parent == tmp_path / "plots" for p in paths)
    for p in paths:
        assert_png(p)
    with Image.open(tmp_path / "plots" / "ppo.png") as im:
        ppo_width = im.width
    with Image.open(tmp_path / "plots" / "mean_reward.png") as im:
        single_width = im.width
    assert ppo_width == 3 * single_width  # kl, learning rate, value loss: three panels side by side
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(names)  # no temp files left


def test_missing_keys_are_skipped(tmp_path: Path) -> None:
    # Only the mean reward and the KL: no episode, reward-term, error figure; the PPO figure has one panel.
    rows = [{"env_steps": 1000 * (i + 1), "mean_reward": float(i), "kl": 0.01} for i in range(5)]
    rows[2]["mean_reward"] = float("nan")  # dropped point (json writes NaN)
    paths = plot_learning_curves(write_jsonl(tmp_path / "m.jsonl", rows), tmp_path / "out")
    assert [p.name for p in paths] == ["mean_reward.png", "ppo.png"]
    for p in paths:
        assert_png(p)


def test_a_key_logged_from_a_later_iteration_on_is_plotted_where_present(tmp_path: Path) -> None:
    rows = full_rows(6)
    for row in rows[:4]:
        del row["error/body_pos_m"]  # e.g. an evaluation metric the runner adds after a few iterations
    paths = plot_learning_curves(write_jsonl(tmp_path / "m.jsonl", rows), tmp_path / "out")
    assert "tracking_errors.png" in [p.name for p in paths]


def test_without_env_steps_the_iteration_is_the_x_axis(tmp_path: Path) -> None:
    rows = [{"iteration": i, "mean_reward": 0.1 * i} for i in range(4)]
    (path,) = plot_learning_curves(write_jsonl(tmp_path / "m.jsonl", rows), tmp_path / "out")
    assert path.name == "mean_reward.png"


def test_an_empty_file_gives_a_clear_error(tmp_path: Path) -> None:
    empty = tmp_path / "metrics.jsonl"
    empty.write_text("")
    with pytest.raises(ValueError, match="holds no rows: the run has not logged an iteration yet"):
        plot_learning_curves(empty, tmp_path / "out")
    empty.write_text("\n\n")
    with pytest.raises(ValueError, match="holds no rows"):
        plot_learning_curves(empty, tmp_path / "out")
    with pytest.raises(ValueError, match="does not exist"):
        plot_learning_curves(tmp_path / "nope.jsonl", tmp_path / "out")


def test_nothing_plottable_and_no_x_axis_are_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"none of its keys is plotted \(keys: \['env_steps', 'foo'\]\)"):
        plot_learning_curves(write_jsonl(tmp_path / "a.jsonl", [{"env_steps": 1, "foo": 2.0}]), tmp_path / "out")
    with pytest.raises(ValueError, match="no row has a numeric x key"):
        plot_learning_curves(write_jsonl(tmp_path / "b.jsonl", [{"mean_reward": 1.0}]), tmp_path / "out")


def test_a_cut_short_last_line_is_ignored_but_a_bad_middle_line_is_an_error(tmp_path: Path) -> None:
    rows = full_rows(3)
    path = write_jsonl(tmp_path / "m.jsonl", rows, tail='{"iteration": 4, "env_st')  # killed mid-append
    assert [r["iteration"] for r in read_metrics(path)] == [1, 2, 3]
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(rows[0]) + "\n{oops\n" + json.dumps(rows[1]) + "\n")
    with pytest.raises(ValueError, match="line 2 is not valid JSON"):
        read_metrics(bad)
    bad.write_text("[1, 2]\n")
    with pytest.raises(ValueError, match="line 1 must be a JSON object, got list"):
        read_metrics(bad)


# -- evaluation report ---------------------------------------------------------------------------------------------


def test_tracking_error_bars_per_joint_and_per_body(tmp_path: Path) -> None:
    names = g1_robot_spec("g1_29dof").joint_names
    report = {
        "per_joint_error_rad": {n: 0.01 * (i + 1) for i, n in enumerate(names)},
        "per_body_error_m": {"pelvis": 0.02, "torso_link": 0.035, "left_wrist_yaw_link": 0.08},
        "title": "walk_01",
        "num_episodes": 10,  # other keys are ignored
    }
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(report))
    joints, bodies = plot_tracking_errors(path, tmp_path / "out")
    assert (joints.name, bodies.name) == ("per_joint_error.png", "per_body_error.png")
    assert_png(joints)
    assert_png(bodies)
    with Image.open(joints) as a, Image.open(bodies) as b:
        # 0.24 in per bar at 100 dpi: 29 bars are (29 − 3) · 24 = 624 px taller than 3 bars.
        assert a.height - b.height == 624


def test_a_report_with_one_section_gives_one_chart_and_bad_reports_are_refused(tmp_path: Path) -> None:
    (path,) = plot_tracking_errors({"per_body_error_m": {"pelvis": 0.02}}, tmp_path / "out")
    assert path.name == "per_body_error.png"
    with pytest.raises(ValueError, match="has neither 'per_joint_error_rad' nor 'per_body_error_m'"):
        plot_tracking_errors({"errors": {}}, tmp_path / "out")
    with pytest.raises(ValueError, match=r"per_joint_error_rad\['knee'\] must be a finite number >= 0, got -0.1"):
        plot_tracking_errors({"per_joint_error_rad": {"knee": -0.1}}, tmp_path / "out")
    with pytest.raises(ValueError, match="must be a non-empty object"):
        plot_tracking_errors({"per_body_error_m": {}}, tmp_path / "out")
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(ValueError, match="is not valid JSON"):
        plot_tracking_errors(broken, tmp_path / "out")


def test_the_runners_env_prefixed_keys_give_the_same_figures(tmp_path: Path) -> None:
    # OnPolicyRunner logs the env's info as env/<group>/<name>: env/reward/pose, env/error/body_pos, env/episode/…
    rows = [
        {("env/" + k if k.split("/")[0] in ("reward", "error", "episode") else k): v for k, v in r.items()}
        for r in full_rows()
    ]
    paths = plot_learning_curves(write_jsonl(tmp_path / "m.jsonl", rows), tmp_path / "plots")
    assert [p.name for p in paths] == [
        "mean_reward.png",
        "episode.png",
        "reward_terms.png",
        "tracking_errors.png",
        "ppo.png",
    ]
    for p in paths:
        assert_png(p)
