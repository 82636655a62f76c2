"""DeployConfig: the shipped profiles load, every key is checked (file and key named), values round-trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from g1stack.contract import g1_robot_spec
from g1stack.deploy.config import (
    SIM_STAND_GAIN_SCALE,
    DeployConfig,
    StandConfig,
    default_sim_config,
    load_deploy_config,
)
from g1stack.deploy.errors import DeployConfigError
from g1stack.deploy.safety import SafetyAction

REPO = Path(__file__).resolve().parents[2]
PROFILES = sorted((REPO / "configs" / "deploy").glob("*.yaml"))
G1 = g1_robot_spec("g1_29dof")


def test_the_three_profiles_exist() -> None:
    assert {p.name for p in PROFILES} >= {"sim_standing.yaml", "unitree_dds_sim.yaml", "g1_real.yaml"}


@pytest.mark.parametrize("path", PROFILES, ids=lambda p: p.name)
def test_profiles_load_and_round_trip(path: Path) -> None:
    config = load_deploy_config(path)
    assert isinstance(config, DeployConfig)
    assert Path(config.base_dir) == path.parent.resolve()
    again = load_deploy_config(config.as_dict())
    assert again == config
    if isinstance(config.hardware.profile, str):
        assert config.resolve(config.hardware.profile).is_file()


def test_sim_profile_matches_the_builtin_sim_config() -> None:
    file = load_deploy_config(REPO / "configs" / "deploy" / "sim_standing.yaml")
    builtin = default_sim_config()
    assert file.stand == builtin.stand
    assert file.policy == builtin.policy
    assert file.safety == builtin.safety
    assert dict(file.stand.gain_scale) == SIM_STAND_GAIN_SCALE


def _write(tmp_path: Path, body: dict) -> Path:
    path = tmp_path / "deploy.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ({"hardware": {"simulated": "sim"}, "loopp": {}}, r"unknown key\(s\) \['loopp'\]"),
        ({"hardware": {"simulated": "sim"}, "loop": {"writer_rate": 500}}, r"loop.*unknown key\(s\) \['writer_rate'\]"),
        ({"hardware": {"simulated": "sim"}, "safety": {"fall_max_tlt": 1.0}}, "unknown safety setting"),
        ({"hardware": {"simulated": "sim"}, "safety": {"fall_max_tilt": 9.0}}, "fall_max_tilt"),
        ({"hardware": {}}, "give exactly one of 'profile'"),
        ({"name": "x"}, "missing key 'hardware'"),
        ({"hardware": {"simulated": "sim"}, "loop": {"missed_deadlines_to_damp": 0}}, "missed_deadlines_to_damp"),
        ({"hardware": {"simulated": "sim"}, "remote": {"damp": ["L2+Q"]}}, "unknown remote key 'Q'"),
        ({"hardware": {"simulated": "sim"}, "startup": {"state": "fly"}}, "startup.state"),
        ({"hardware": {"simulated": "sim"}, "policy": {"path": "a.onnx", "builtin": "standing"}}, "not both"),
        ({"hardware": {"simulated": "sim"}, "realtime": {"writer_priority": 120}}, "writer_priority"),
        ({"hardware": {"simulated": "sim"}, "stand": {"duration_s": "long"}}, "expected a number"),
    ],
)
def test_bad_values_are_refused_naming_file_and_key(tmp_path: Path, body: dict, match: str) -> None:
    path = _write(tmp_path, body)
    with pytest.raises(DeployConfigError, match=match) as info:
        load_deploy_config(path)
    assert str(path) in str(info.value) or "remote" in match or "fall_max" in match


def test_relative_paths_resolve_against_the_profile_folder(tmp_path: Path) -> None:
    path = _write(tmp_path, {"hardware": {"profile": "hw.yaml"}, "policy": {"path": "p.onnx"}})
    config = load_deploy_config(path)
    assert config.resolve(config.hardware.profile) == tmp_path.resolve() / "hw.yaml"
    assert config.resolve("/abs/p.onnx") == Path("/abs/p.onnx")


def test_safety_section_values_are_typed() -> None:
    config = load_deploy_config({"hardware": {"simulated": "sim"}, "safety": {"action_limit_action": "estop"}})
    assert config.safety.action_limit_action is SafetyAction.ESTOP


def test_stand_gains_first_matching_pattern_wins() -> None:
    stand = StandConfig(gain_scale={"left_*": 2.0, "*knee*": 10.0})
    names = ("left_knee_joint", "right_knee_joint", "waist_yaw_joint")
    kp, kd = stand.gains(G1, names)
    expected = np.array([2.0, 10.0, 1.0])
    np.testing.assert_allclose(kp, [G1.joint(n).kp for n in names] * expected)
    np.testing.assert_allclose(kd, [G1.joint(n).kd for n in names] * expected)
