"""Presets and the shipped policy by name (g1stack.presets) and the CLI options that take them."""

from __future__ import annotations

from pathlib import Path

import pytest

from g1stack import presets
from g1stack.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_every_kind_lists_the_files_of_its_folder() -> None:
    for kind in presets.PRESET_KINDS:
        on_disk = sorted(p.stem for p in (REPO / "configs" / kind).glob("*.yaml"))
        assert presets.list_presets(kind) == on_disk and on_disk, kind
    assert "deepmimic_squat" in presets.list_presets("train")
    assert presets.list_policies() == ["g1_squat_deepmimic"]
    with pytest.raises(ValueError, match="unknown preset kind 'bus'"):
        presets.list_presets("bus")


def test_a_name_resolves_to_the_packaged_file_with_or_without_its_suffix() -> None:
    squat = presets.resolve_preset("train", "deepmimic_squat")
    assert squat.resolve() == (REPO / "configs" / "train" / "deepmimic_squat.yaml").resolve()
    assert presets.resolve_preset("train", "deepmimic_squat.yaml") == squat
    assert presets.resolve_preset("deploy", "g1_real").name == "g1_real.yaml"
    policy = presets.resolve_policy("g1_squat_deepmimic")
    assert policy.resolve() == (REPO / "policies" / "g1_squat_deepmimic" / "policy.onnx").resolve()
    assert presets.shipped_policy_path() == policy


def test_an_existing_path_wins_over_a_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("smoke").write_text("method: deepmimic\n")  # a file of the user's that happens to be called like a preset
    assert presets.resolve_preset("train", "smoke") == Path("smoke")
    Path("g1_squat_deepmimic").mkdir()  # a run folder of the user's
    assert presets.resolve_policy("g1_squat_deepmimic") == Path("g1_squat_deepmimic")


def test_unknown_names_and_missing_paths_list_what_there_is(tmp_path: Path) -> None:
    with pytest.raises(presets.PresetNotFound, match=r"^deepmimic_sqaut: no such file, and no train preset .*smoke"):
        presets.resolve_preset("train", "deepmimic_sqaut")
    missing = tmp_path / "mine.yaml"
    with pytest.raises(presets.PresetNotFound, match=f"^{missing}: no such file"):
        presets.resolve_preset("deploy", missing)  # a path (has a folder) is never looked up as a name
    with pytest.raises(presets.PresetNotFound, match=r"no shipped policy of that name \(shipped: g1_squat_deepmimic\)"):
        presets.resolve_policy("g1_walk")
    # a packaged file's name from the wrong kind is not found either
    with pytest.raises(presets.PresetNotFound, match="no hw preset"):
        presets.resolve_preset("hw", "g1_real")


def test_preset_summary_is_the_first_comment_line(tmp_path: Path) -> None:
    text = tmp_path / "p.yaml"
    text.write_text("#\n# A walk, 1 m/s.\n# more\nmethod: deepmimic\n")
    assert presets.preset_summary(text) == "A walk, 1 m/s."
    text.write_text("method: deepmimic\n# later\n")
    assert presets.preset_summary(text) == ""


def test_train_list_presets_prints_every_recipe_with_its_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--list-presets"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = presets.list_presets("train")
    rows = {line.split()[0]: line for line in out[: len(names)]}
    assert sorted(rows) == names
    assert "DeepMimic imitation of the bundled squat clip" in rows["deepmimic_squat"]
    assert out[-1].startswith(f"{len(names)} presets in ") and out[-1].endswith("g1stack train --config NAME")


def test_train_takes_a_preset_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--config", "smoke", "--print-config"]) == 0
    by_name = capsys.readouterr().out
    assert main(["train", "--config", str(REPO / "configs" / "train" / "smoke.yaml"), "--print-config"]) == 0
    assert capsys.readouterr().out == by_name
    assert main(["train", "--config", "smoek", "--print-config"]) == 2
    assert "smoek: no such file, and no train preset of that name" in capsys.readouterr().err


def test_eval_names_the_policy_once(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval"]) == 2
    assert "name the policy once" in capsys.readouterr().err
    assert main(["eval", "g1_squat_deepmimic", "--policy", "g1_squat_deepmimic"]) == 2
    assert "name the policy once" in capsys.readouterr().err
    assert main(["eval", "--policy", "g1_no_such_policy"]) == 2
    assert "no shipped policy of that name (shipped: g1_squat_deepmimic)" in capsys.readouterr().err


def test_eval_of_a_shipped_policy_writes_to_the_working_folder() -> None:
    from g1stack.train.eval_cli import default_out_dir

    assert default_out_dir(presets.shipped_policy_path()) == Path("eval_g1_squat_deepmimic")
    assert default_out_dir(Path("runs/a/export/policy.onnx")) == Path("runs/a/eval")
    assert default_out_dir(Path("x/p.onnx")) == Path("x/eval_p")


def test_deploy_refuses_an_unknown_profile_name_listing_the_profiles(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["deploy", "--profile", "g1_rael", "--headless", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "g1_rael: no such file, and no deploy preset of that name" in err and "g1_real" in err


def test_names_never_contain_a_folder() -> None:
    assert presets._as_name("a/b", ".yaml") is None
    assert presets._as_name("", ".yaml") is None
    assert presets._as_name("smoke.yaml", ".yaml") == "smoke"
