"""``g1stack train`` / ``g1stack export`` in-process: the smoke preset end to end, refusals, resume, Ctrl-C."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from g1stack.cli import main
from g1stack.train.training import load_config, save_config

SMOKE = str(Path(__file__).resolve().parents[2] / "configs" / "train" / "smoke.yaml")


def _metrics_iterations(run: Path) -> list[int]:
    return [json.loads(line)["iteration"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def _fake_run(run: Path, iteration: int = 1) -> None:
    """A run folder with the smoke config and a checkpoint file (never loaded by the tests that use it)."""
    save_config(load_config(SMOKE), run)
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / f"ckpt_{iteration:06d}.pt").write_bytes(b"not loaded")


@pytest.mark.slow
def test_smoke_trains_exports_refuses_a_rerun_resumes_and_exports_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], load_on_g1
) -> None:
    run = tmp_path / "run"
    assert main(["train", "--config", SMOKE, "--run", str(run), "--no-tensorboard", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"run: {run}" in out
    assert f"g1stack eval {run}" in out
    assert f"g1stack deploy --sim --policy {run / 'export' / 'policy.onnx'}" in out
    assert load_config(run / "config.yaml") == load_config(SMOKE)  # the resolved config, every default written
    assert _metrics_iterations(run) == [1, 2]
    assert sorted(p.name for p in (run / "checkpoints").glob("*.pt")) == ["ckpt_000001.pt", "ckpt_000002.pt"]
    assert not (run / "tb").exists()
    assert (run / "plots" / "mean_reward.png").is_file()
    # Deploy accepts the export: contract checks pass and it finds the motion beside the ONNX by its hash.
    runtime = load_on_g1(run / "export" / "policy.onnx", warmup=1)
    assert runtime.spec.action.num_actions == 29
    assert (run / "export" / "arm_wave.npz").is_file()

    # A second start into the same folder is refused: it would mix two runs.
    assert main(["train", "--config", SMOKE, "--run", str(run), "--no-tensorboard", "--no-progress"]) == 2
    assert "already holds a training run; pass --resume" in capsys.readouterr().err
    assert _metrics_iterations(run) == [1, 2]

    # Resume from the run's own config.yaml, one more iteration; the curve continues without doubles.
    # (--no-export: `g1stack export` below exports this checkpoint, and it saves the test an export and plots.)
    argv = ["train", "--run", str(run), "--resume", "--iterations", "3", "--no-tensorboard", "--no-progress"]
    assert main([*argv, "--no-export"]) == 0
    out = capsys.readouterr().out
    assert "(resuming)" in out
    assert f"g1stack export {run}" in out
    assert _metrics_iterations(run) == [1, 2, 3]
    assert (run / "checkpoints" / "ckpt_000003.pt").is_file()
    assert load_config(run / "config.yaml").runner.num_iterations == 3

    # Export the latest checkpoint elsewhere.
    assert main(["export", str(run), "-o", str(tmp_path / "exp")]) == 0
    out = capsys.readouterr().out
    assert f"policy: {tmp_path / 'exp' / 'policy.onnx'}" in out
    assert f"motion: {tmp_path / 'exp' / 'arm_wave.npz'}" in out
    assert (tmp_path / "exp" / "policy.onnx").stat().st_size > 1000


def test_print_config_prints_the_resolved_yaml_and_trains_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    argv = ["train", "--config", SMOKE, "--num-envs", "6", "--set", "ppo.gamma=0.98", "--print-config", "--run"]
    assert main([*argv, str(run)]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["env"]["num_envs"] == 6
    assert printed["ppo"]["gamma"] == 0.98
    assert printed["policy"]["actor_hidden"] == [64, 64]
    assert "max_episode_s" in printed["env"]  # every default written out
    assert not run.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--set", "env.nmu_envs=3"], "env: unknown key(s) ['nmu_envs']"),
        (["--set", "ppo.gamma"], "expected KEY=VALUE"),
        (["--motion", "no_such_motion"], "no_such_motion: no such motion file, and no bundled motion"),
        (["--motion", "squat", "arm_wave"], "pass --no-export to train a multi-clip policy"),
        (["--resume"], "--resume needs --run DIR"),
    ],
)
def test_config_errors_exit_2_with_one_line(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if "--resume" not in argv:
        argv = [*argv, "--run", str(tmp_path / "run")]
    assert main(["train", "--config", SMOKE, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("g1stack: error: ")
    assert message in err
    assert err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_resume_needs_a_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    save_config(load_config(SMOKE), tmp_path)  # a config but no checkpoint yet
    assert main(["train", "--run", str(tmp_path), "--resume"]) == 2
    assert "no checkpoint to resume from" in capsys.readouterr().err


def test_resume_refuses_to_change_what_the_run_keeps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _fake_run(tmp_path)
    assert main(["train", "--run", str(tmp_path), "--resume", "--num-envs", "8"]) == 2
    err = capsys.readouterr().err
    assert "env.num_envs: differs from" in err
    assert "only runner.* such as --iterations, and eval.*, may change" in err


def test_a_config_alone_already_counts_as_a_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    save_config(load_config(SMOKE), tmp_path)  # a start killed before its first checkpoint
    assert main(["train", "--config", SMOKE, "--run", str(tmp_path)]) == 2
    assert "already holds a training run" in capsys.readouterr().err


def test_ctrl_c_keeps_the_last_checkpoint_and_says_how_to_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import g1stack.train.training as training

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "train", interrupted)
    _fake_run(tmp_path, iteration=1)
    assert main(["train", "--run", str(tmp_path), "--resume", "--iterations", "5", "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert f"the last checkpoint stays ({tmp_path / 'checkpoints' / 'ckpt_000001.pt'})" in err
    assert f"resume with: g1stack train --run {tmp_path} --resume" in err

    fresh = tmp_path / "fresh"
    assert main(["train", "--config", SMOKE, "--run", str(fresh), "--no-progress"]) == 130
    assert "interrupted before the first checkpoint (every 1 iterations)" in capsys.readouterr().err


def test_export_of_a_folder_that_is_not_a_run_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(tmp_path)]) == 2
    assert "not a training run (no config.yaml)" in capsys.readouterr().err
    save_config(load_config(SMOKE), tmp_path)
    assert main(["export", str(tmp_path)]) == 2
    assert "no checkpoint to export" in capsys.readouterr().err
