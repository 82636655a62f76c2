"""``g1stack bench train``: the throughput JSON, time to the learning criterion, the sim2sim table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from g1stack.cli import main
from g1stack.contract.errors import G1StackError
from g1stack.train.bench import flatten_figures, read_eval_log, time_to_criterion
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import dr_preset
from g1stack.train.training import TrainConfig, save_config


@pytest.mark.slow
def test_throughput_json_has_the_documented_keys_and_a_sane_ratio(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    argv = ["bench", "train", "--num-envs", "4", "--threads", "1", "--seconds", "0.4", "--json"]
    monkeypatch.chdir(Path(__file__).resolve().parents[2])  # the repo root: where the shipped policy is found
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    # the shipped policy is in the repo, so the trained-policy regime is measured too (--policy none skips it)
    assert set(report) == {"machine", "env_throughput", "env_throughput_trained_policy", "learning", "sim2sim"}
    assert report["learning"] is None and report["sim2sim"] is None
    assert report["env_throughput"]["actions"] == "noise"
    assert report["env_throughput_trained_policy"]["actions"].startswith("policy policy.onnx (motion ")
    t = report["env_throughput"]
    assert (t["num_envs"], t["threads"], t["decimation"]) == (4, 1, 4)  # 20 ms / 5 ms
    for side in ("env", "bare_physics"):
        s = t[side]
        assert s["steps"] >= 20 and s["steps"] % 20 == 0  # whole interleaved blocks
        assert 0.0 < s["median_ms"] <= s["p99_ms"]
        assert s["policy_steps_per_s"] == pytest.approx(4 / (s["median_ms"] / 1e3))
    assert t["env"]["steps"] == t["bare_physics"]["steps"]
    assert 0.0 < t["env"]["physics_share"] <= 1.0
    assert 0.0 < t["ratio_of_medians"] < 2.0
    assert t["ratio_of_medians"] == pytest.approx(t["bare_physics"]["median_ms"] / t["env"]["median_ms"])
    assert t["goal_ratio"] == 0.85
    assert t["meets_goal"] == (t["ratio_of_medians"] >= 0.85)
    # The honest denominators (issue 13): the physics-only G1 standing, and replaying the env's own states.
    assert t["physics_backend"] == "batch"
    for side in ("bare_physics_only", "bare_physics_only_same_states"):
        s = t[side]
        assert s["steps"] == t["env"]["steps"] and 0.0 < s["median_ms"] <= s["p99_ms"]
        assert s["policy_steps_per_s"] == pytest.approx(4 / (s["median_ms"] / 1e3))
    assert t["ratio_to_physics_only"] == pytest.approx(
        t["env"]["policy_steps_per_s"] / t["bare_physics_only"]["policy_steps_per_s"]
    )
    assert 0.0 < t["ratio_to_physics_only"] < 1.5
    shares = t["time_shares"]
    assert set(shares) == {"physics", "state", "observation", "reward", "reset", "glue"}
    assert all(v >= 0.0 for v in shares.values()) and sum(shares.values()) == pytest.approx(1.0)
    assert shares["physics"] == pytest.approx(t["env"]["physics_share"])
    assert shares["observation"] > 0.0 and shares["reward"] > 0.0
    assert t["goal"]["meets"] == (t["env"]["policy_steps_per_s"] >= 9000 and t["ratio_to_physics_only"] >= 0.6)


# -- learning: time to the criterion ---------------------------------------------------------------------------------

ROWS = [
    {"iteration": 10, "env_steps": 15360, "elapsed_s": 20.0, "success_rate": 0.5, "body_pos_error_m": 0.08},
    # success high enough, error not yet: 0.06 > 0.05
    {"iteration": 20, "env_steps": 30720, "elapsed_s": 41.0, "success_rate": 0.95, "body_pos_error_m": 0.06},
    # both exactly on the bounds: >= 0.9 and <= 0.05 count
    {"iteration": 30, "env_steps": 46080, "elapsed_s": 62.5, "success_rate": 0.9, "body_pos_error_m": 0.05},
    {"iteration": 40, "env_steps": 61440, "elapsed_s": 83.0, "success_rate": 1.0, "body_pos_error_m": 0.02},
]


def test_the_first_row_meeting_both_criteria_is_reported() -> None:
    result = time_to_criterion(ROWS)
    assert result["reached"] is True
    assert (result["iteration"], result["env_steps"], result["elapsed_s"]) == (30, 46080, 62.5)
    assert result["evaluations"] == 4
    assert result["best"] == {
        "success_rate": 1.0,
        "success_rate_iteration": 40,
        "body_pos_error_m": 0.02,
        "body_pos_error_m_iteration": 40,
    }


def test_never_reached_gives_nulls_and_the_best_so_far() -> None:
    rows = [*ROWS[:2], {"iteration": 25, "success_rate": None, "body_pos_error_m": 0.055}]
    result = time_to_criterion(rows)
    assert result["reached"] is False
    assert (result["iteration"], result["env_steps"], result["elapsed_s"]) == (None, None, None)
    # best success 0.95 (iteration 20); lowest error 0.055 (iteration 25, whose success rate is missing)
    assert result["best"]["success_rate"] == 0.95 and result["best"]["success_rate_iteration"] == 20
    assert result["best"]["body_pos_error_m"] == 0.055 and result["best"]["body_pos_error_m_iteration"] == 25


def test_the_eval_log_tolerates_a_torn_last_line_only(tmp_path: Path) -> None:
    path = tmp_path / "eval.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in ROWS[:2]) + '\n{"iteration": 3')
    assert [r["iteration"] for r in read_eval_log(path)] == [10, 20]
    path.write_text('{"iteration": 1}\nnot json\n{"iteration": 2}\n')
    with pytest.raises(G1StackError, match=r"eval\.jsonl: line 2 is not valid JSON"):
        read_eval_log(path)
    with pytest.raises(G1StackError, match="no evaluation log"):
        read_eval_log(tmp_path / "missing.jsonl")


# -- sim2sim: two runs side by side ----------------------------------------------------------------------------------


def _run(folder: Path, dr: str, report: dict) -> Path:
    save_config(TrainConfig(env=TrackingEnvConfig(randomization=dr_preset(dr))), folder)
    (folder / "sim2sim").mkdir()
    (folder / "sim2sim" / "report.json").write_text(json.dumps(report))
    return folder


def test_flatten_keeps_numbers_and_bools_under_dotted_keys() -> None:
    doc = {"ok": True, "fell": False, "max_tilt_deg": 3, "tracking": {"rms": 0.04, "name": "x"}, "events": [1, 2],
           "nan": float("nan")}  # fmt: skip
    assert flatten_figures(doc) == {"ok": True, "fell": False, "max_tilt_deg": 3.0, "tracking.rms": 0.04}


def test_compare_tabulates_the_figures_both_runs_have(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _run(tmp_path / "with", "default", {"ok": True, "max_tilt_deg": 2.5, "tracking": {"joint_rms_rad": 0.03}})
    b = _run(tmp_path / "without", "no_actuator_latency", {"ok": False, "max_tilt_deg": 41.0, "extra": 1})
    (a / "eval.jsonl").write_text(json.dumps(ROWS[3]) + "\n")
    argv = ["bench", "train", "--no-throughput", "--run", str(a), "--compare", str(a), str(b), "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["env_throughput"] is None
    assert report["learning"]["reached"] is True and report["learning"]["iteration"] == 40
    s = report["sim2sim"]
    assert s["table"] == {"sim2sim/report.json": {"ok": [True, False], "max_tilt_deg": [2.5, 41.0]}}
    assert s["note"] is None
    assert set(s["a"]["randomization_terms"]) - set(s["b"]["randomization_terms"]) == {
        "kp_scale",
        "kd_scale",
        "effort_scale",
        "action_latency_steps",
    }


def test_compare_without_evaluations_says_what_to_do(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    argv = ["bench", "train", "--no-throughput", "--compare", str(tmp_path / "a"), str(tmp_path / "b")]
    assert main(argv) == 0  # the default: a short table, not JSON
    table = capsys.readouterr().out
    assert "note: neither run has sim2sim or evaluation JSON yet" in table and "(--json: the whole report)" in table
    with pytest.raises(json.JSONDecodeError):
        json.loads(table)
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["sim2sim"]["table"] == {}
    assert "run the evaluations first" in report["sim2sim"]["note"]


def test_bench_train_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "train", "--no-throughput"]) == 2
    assert "nothing to do" in capsys.readouterr().err
    assert main(["bench", "train", "--seconds", "0"]) == 2
    assert "--seconds > 0" in capsys.readouterr().err
    assert main(["bench", "train", "--no-throughput", "--run", str(tmp_path)]) == 2
    assert "no evaluation log" in capsys.readouterr().err


@pytest.mark.slow
def test_rollout_env_and_scaling_rows(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "train", "--num-envs", "2", "--threads", "1", "--seconds", "0.2", "--policy", "none",
            "--physics", "rollout", "--scaling", "2", "4", "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    t = report["env_throughput"]
    assert t["physics_backend"] == "rollout"
    assert t["bare_physics_only_same_states"] is None  # rollout keeps no warm start to replay
    assert t["bare_physics_only"]["steps"] == t["env"]["steps"]
    rows = report["scaling"]["rows"]
    assert [r["num_envs"] for r in rows] == [2, 4]
    for r in rows:
        assert r["policy_steps_per_s"] == pytest.approx(r["num_envs"] / (r["median_ms"] / 1e3))
        # Resident memory moves with the allocator by tens of kB either way: at 2-4 envs the figure is that noise.
        assert 0.0 < r["physics_share"] <= 1.0 and r["mb_per_env"] > -0.1
    assert main(["bench", "train", "--physics", "nope"]) == 2
    assert "registered: batch, rollout, serial" in capsys.readouterr().err


@pytest.mark.slow
def test_policy_none_skips_the_trained_policy_regime(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "train", "--num-envs", "2", "--threads", "1", "--seconds", "0.2", "--policy", "none", "--json"]
    assert main(argv) == 0
    assert "env_throughput_trained_policy" not in json.loads(capsys.readouterr().out)
