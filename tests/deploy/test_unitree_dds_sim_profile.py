"""configs/deploy/unitree_dds_sim.yaml is the robot's profile with only the interface and the DDS domain changed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from g1stack.deploy.config import load_deploy_config

DEPLOY = Path(__file__).resolve().parents[2] / "configs" / "deploy"


def test_the_dds_sim_profile_is_the_robot_profile_on_loopback() -> None:
    real = load_deploy_config(DEPLOY / "g1_real.yaml")
    sim = load_deploy_config(DEPLOY / "unitree_dds_sim.yaml")
    assert real.hardware.options["interface"] != "lo" and real.hardware.options["domain_id"] == 0
    assert sim.hardware.options == {**real.hardware.options, "interface": "lo", "domain_id": 1}
    assert sim.hardware.profile == real.hardware.profile  # the robot's hw profile: timing, limits, options
    same = dataclasses.replace(sim, name=real.name, hardware=real.hardware)
    assert same == real  # nothing else differs: loop, realtime, stand, run, safety, remote, startup, telemetry
