"""``method: amp | add`` in TrainConfig and ``g1stack train --method``: parsing, validation, the resolved config."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from g1stack.train.cli import METHOD_CHOICES, flag_overrides, register
from g1stack.train.config_io import ConfigError
from g1stack.train.training import METHODS, load_config

SMOKE = Path(__file__).resolve().parents[3] / "configs" / "train" / "smoke.yaml"


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["train", *argv])


def test_cli_method_choices_mirror_the_training_methods() -> None:
    assert METHOD_CHOICES == METHODS == ("deepmimic", "amp", "add", "intermimic")


def test_teachers_flag_sets_intermimic_and_its_teachers() -> None:
    overrides = flag_overrides(_parse("--teachers", "a.onnx", "b.onnx", "--motion", "squat"))
    assert overrides["method"] == "intermimic"
    assert overrides["intermimic"] == {"teachers": ["a.onnx", "b.onnx"]}
    cfg = load_config(SMOKE, [overrides])
    assert (cfg.method, cfg.intermimic.teachers, cfg.env.motions) == ("intermimic", ("a.onnx", "b.onnx"), ("squat",))
    with pytest.raises(ConfigError, match=r"intermimic\.teachers: method intermimic distils teacher policies"):
        load_config(SMOKE, [{"method": "intermimic"}])


def test_method_flag_sets_the_method_and_sections_take_overrides() -> None:
    args = _parse("--method", "add")
    assert flag_overrides(args)["method"] == "add"
    cfg = load_config(SMOKE, [flag_overrides(args), {"add": {"grad_penalty_on": "policy", "reward_scale": 2}}])
    assert (cfg.method, cfg.add.grad_penalty_on, cfg.add.reward_scale) == ("add", "policy", 2.0)
    assert "method" not in flag_overrides(_parse())  # no flag: the preset's method stays
    with pytest.raises(SystemExit):
        _parse("--method", "gail")


def test_amp_ablations_are_config_switches() -> None:
    cfg = load_config(SMOKE, [{"method": "amp", "amp": {"grad_penalty_weight": 0, "velocity_features": False}}])
    assert (cfg.amp.grad_penalty_weight, cfg.amp.velocity_features) == (0.0, False)
    with pytest.raises(ConfigError, match="amp: task: must be one of heading_velocity"):
        load_config(SMOKE, [{"method": "amp", "amp": {"task": "backflip"}}])


def test_the_method_sets_the_env_weights_and_refuses_hand_set_ones() -> None:
    with pytest.raises(ConfigError, match=r"env\.imitation_weight.*amp\.style_weight"):
        load_config(SMOKE, [{"method": "amp", "env": {"imitation_weight": 0.5}}])
    with pytest.raises(ConfigError, match=r"env\.task_weight"):
        load_config(SMOKE, [{"method": "add", "env": {"task_weight": 0.5}}])
    assert load_config(SMOKE, [{"env": {"task_weight": 0.5}}]).env.task_weight == 0.5  # deepmimic: the env's own
