"""``g1stack bench deploy``'s tick figures: compute (the issue's quantity) and the whole tick, each against the bare
call, from per-tick stage samples that do not overlap."""

from __future__ import annotations

import pytest

from g1stack.contract import g1_robot_spec
from g1stack.deploy.bench import GOAL_RATIO, STAGES, measure_tick_cost
from g1stack.deploy.standing_policy import build_standing_policy


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    path = tmp_path_factory.mktemp("bench") / "standing.onnx"
    build_standing_policy(g1_robot_spec("g1_29dof"), path)
    return measure_tick_cost(path, iterations=200, warmup=20)


def test_compute_and_tick_are_reported_with_their_ratios(report: dict) -> None:
    compute, tick, bare = report["compute"], report["tick"], report["bare_session_run"]
    assert report["compute_ratio_median"] == pytest.approx(compute["median_us"] / bare["median_us"])
    assert report["compute_ratio_p99"] == pytest.approx(compute["p99_us"] / bare["p99_us"])
    assert report["tick_ratio_median"] == pytest.approx(tick["median_us"] / bare["median_us"])
    assert report["tick_ratio_p99"] == pytest.approx(tick["p99_us"] / bare["p99_us"])
    assert report["meets_goal"] == (report["compute_ratio_median"] <= GOAL_RATIO)
    assert report["tick_meets_goal"] == (report["tick_ratio_median"] <= GOAL_RATIO)
    assert "ratio_median" not in report  # renamed tick_ratio_median: the old name said nothing of what it divides
    # A 50 Hz period is 20 000 µs: the fractions are the medians over it.
    assert report["compute_fraction_of_period_median"] == pytest.approx(compute["median_us"] / 20_000, rel=1e-6)
    assert report["tick_fraction_of_period_median"] == pytest.approx(tick["median_us"] / 20_000, rel=1e-6)


def test_compute_is_the_sum_of_disjoint_stages_inside_the_tick(report: dict) -> None:
    stages = report["stages"]
    assert tuple(stages) == STAGES == ("obs", "inference", "decode", "safety", "encode")
    assert all(stages[name]["median_us"] > 0.0 for name in STAGES)  # each stage is timed
    # Per tick compute ≤ tick (the stages are disjoint intervals of it), so the medians keep that order too, and
    # bookkeeping = tick − compute is positive.
    assert report["compute"]["median_us"] <= report["tick"]["median_us"]
    assert report["bookkeeping"]["median_us"] > 0.0
    assert sum(stages[name]["median_us"] for name in STAGES) == pytest.approx(report["compute"]["median_us"], rel=0.5)


def test_the_isolation_benchmark_reports_all_four_runs_side_by_side(tmp_path) -> None:
    """The shape of `g1stack bench deploy --isolation` (a short run: the figures themselves are the program's)."""
    from g1stack.deploy.bench import measure_isolation

    out = measure_isolation(seconds=0.6, workdir=tmp_path, backend="null")
    for key in ("thread_idle", "thread_load", "process_idle", "process_load"):
        run = out[key]
        assert run["cycles"] > 100 and run["longest_gap_ms"] > 0.0
        assert set(run["period_error"]) == {"median_us", "p99_us", "max_us"}
        assert run["period_error"]["median_us"] <= run["period_error"]["p99_us"] <= run["period_error"]["max_us"]
    assert out["thread_load"]["gil_bursts"] >= 1 and out["process_load"]["status_polls"] > 0
    assert "own process" in out["process_idle"]["realtime"] and "own process" not in out["thread_idle"]["realtime"]
    assert out["meets_goal"] == (
        out["process_load"]["longest_gap_ms"] < 4.0 and out["process_load"]["watchdog_trips"] == 0
    )
