"""``bench methods`` end to end on the smoke preset: one row per method, reuse of a finished run, config guard."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from g1stack.contract.errors import G1StackError
from g1stack.deploy.policy_runtime import read_policy_spec
from g1stack.train.bench_methods import run

SMOKE = Path(__file__).resolve().parents[2] / "configs" / "train" / "smoke.yaml"
TINY = {"discriminator": {"hidden": [32, 32], "batch_size": 64}}
OVERRIDES = [{"eval": {"every": 1, "episodes": 2}, "add": TINY}]

pytestmark = pytest.mark.slow


def test_two_methods_are_trained_alike_and_a_finished_run_is_reused(tmp_path: Path) -> None:
    kwargs = {"config": SMOKE, "methods": ("deepmimic", "add"), "iterations": 2, "out_dir": tmp_path,
              "overrides": OVERRIDES, "episodes": 2, "progress": False}  # fmt: skip
    report = run(**kwargs)
    assert list(report["methods"]) == ["deepmimic", "add"]
    for method, row in report["methods"].items():
        assert row["env_steps"] == 2 * 4 * 8  # 2 iterations × 4 envs × 8 steps (smoke preset)
        assert [c["iteration"] for c in row["curve"]] == [1, 2]  # eval.every = 1
        assert 0.0 <= row["final"]["success_rate"] <= 1.0 and row["final"]["body_pos_error_m"] > 0.0
        assert row["criterion"]["evaluations"] == 2
        assert read_policy_spec(tmp_path / method / "export" / "policy.onnx").extra["method"] == method
    assert report["methods"]["deepmimic"]["discriminator"] is None
    disc = report["methods"]["add"]["discriminator"]
    assert disc["disc/d_data"]["last"] is not None and disc["disc/reward"]["first"] is not None
    assert json.loads((tmp_path / "methods.json").read_text())["iterations"] == 2
    assert (tmp_path / "methods.png").stat().st_size > 1000

    before = (tmp_path / "add" / "metrics.jsonl").stat().st_mtime_ns
    again = run(**{**kwargs, "methods": ("add",)})
    assert (tmp_path / "add" / "metrics.jsonl").stat().st_mtime_ns == before  # reused, not retrained
    assert again["methods"]["add"]["final"] == report["methods"]["add"]["final"]  # same episodes, same seed

    with pytest.raises(G1StackError, match="another config"):
        run(**{**kwargs, "overrides": [*OVERRIDES, {"ppo": {"num_learning_epochs": 1}}]})
