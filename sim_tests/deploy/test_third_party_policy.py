"""A real third-party G1 policy through the daemon: holosoma's published PPO walk (holosoma-inference 0.1.3 on the
package index, fetched by sha256 into the cache), imported with the shipped declared contract, acts bit for bit as
an independent holosoma-style builder says on the real file, stands 20 s and walks on a 0.5 m/s command on the sim
backend. Needs the package index once (like ``g1stack assets install``); the file is cached afterwards."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from g1stack.contract import g1_robot_spec
from g1stack.deploy.config import ControlConfig, PolicyConfig, StartupConfig, default_sim_config
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.importers.pipeline import import_policy
from g1stack.deploy.importers.third_party import fetch_pinned
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.deploy.sim2sim import PelvisMonitor, _plant_of
from g1stack.hw_drivers.types import RobotState
from g1stack.presets import resolve_preset
from tests.deploy.test_importers import assert_steps_as_reference

pytestmark = pytest.mark.slow
ROBOT = g1_robot_spec("g1_29dof")


@pytest.fixture(scope="module")
def imported() -> Path:
    source = fetch_pinned("holosoma_g1_29dof_loco_ppo")
    contract = yaml.safe_load(resolve_preset("contracts", "holosoma_g1_29dof_loco").read_text())
    out = Path(tempfile.mkdtemp(prefix="g1s-holosoma-")) / "holosoma_walk.onnx"
    result = import_policy(source, stack="holosoma", contract=contract, out=out)
    assert result.spec.extra["imported_from"]["sha256"] == result.source.sha256
    return out


def test_the_real_file_acts_as_holosoma_would(imported: Path, holosoma_reference) -> None:
    provides = {"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"}
    runtime = PolicyRuntime.load(imported, backend_joint_names=ROBOT.joint_names, backend_provides=provides,
                                 robot=ROBOT, control_dt=0.02)  # fmt: skip
    reference = holosoma_reference(fetch_pinned("holosoma_g1_29dof_loco_ppo"), ROBOT.default_pos)
    state = RobotState.allocate(ROBOT.joint_names, has_imu=True)
    rng = np.random.default_rng(11)
    for k in range(40):
        cmd = np.array([0.5, 0.0, 0.1]) if 10 <= k < 30 else np.zeros(3)
        state.q[:] = ROBOT.default_pos + rng.normal(0.0, 0.1, 29)
        state.dq[:] = rng.normal(0.0, 1.0, 29)
        quat = np.array([1.0, 0.0, 0.0, 0.0]) + rng.normal(0.0, 0.05, 4)
        state.imu_quat[:] = quat / np.linalg.norm(quat)
        state.imu_gyro[:] = rng.normal(0.0, 0.5, 3)
        assert_steps_as_reference(runtime, reference, state, cmd)


def test_it_stands_20_s_and_walks_at_half_a_metre_per_second_through_the_daemon(imported: Path) -> None:
    config = default_sim_config(hold="none").replace(
        control=ControlConfig(enabled=False), policy=PolicyConfig(path=str(imported)), startup=StartupConfig("run")
    )
    with tempfile.TemporaryDirectory(prefix="g1s-") as folder:
        daemon = Daemon(config, session_dir=Path(folder), console_log=False)
        daemon.start()
        monitor = PelvisMonitor(_plant_of(daemon)).start()
        try:
            time.sleep(20.0)
            stood_at = len(monitor.t)
            assert daemon.set_velocity([0.5, 0.0, 0.0])["ok"]
            time.sleep(10.0)
        finally:
            monitor.stop()
            daemon.shutdown(reason="test end")
        events = [e.as_dict() for e in daemon.tick.safety_events]
    pos, tilt, height = np.array(monitor.pos), np.array(monitor.tilt), np.array(monitor.height)
    assert daemon.stop_reason == "test end", daemon.stop_reason
    assert not events, events
    standing = slice(25, stood_at)  # after the first half second (STAND blend)
    assert tilt[standing].max() < 8.0 and height[standing].min() > 0.7  # deg, m
    assert np.hypot(*(pos[stood_at - 1, :2] - pos[25, :2])) < 0.1  # m: it stood still
    travel = pos[-1, :2] - pos[stood_at, :2]
    # m in 10 s at 0.5 m/s: 3.4–3.8 m measured here (an independent harness: 3.66 m). Its heading drifts a little
    # with no yaw command (0.5–1.0 m sideways over the 10 s through the real-time daemon, ~0.05 m lock-step).
    assert 3.0 < float(np.hypot(*travel)) < 5.5 and travel[0] > 2.8, travel
    assert abs(travel[1]) < 1.5 and tilt[stood_at:].max() < 15.0 and height[stood_at:].min() > 0.65


def test_g1stack_eval_evaluates_the_walk_under_a_command_schedule(imported: Path, tmp_path: Path, capsys) -> None:
    import json

    from g1stack.cli import main

    code = main(["eval", str(imported), "--schedule", "0:0,0,0;3:0.5,0,0", "--duration", "9", "--out", str(tmp_path)])
    assert code == 0, capsys.readouterr()
    assert "segment  command" in capsys.readouterr().out
    report = json.loads((tmp_path / "eval.json").read_text())
    standing, walking = report["command_following"]["segments"]
    assert report["fell"] is False and report["safety_event_count"] == 0
    assert abs(standing["measured"][0]) < 0.05 and 0.25 < walking["measured"][0] < 0.6  # m/s forward
    smooth = report["command_following"]["smoothness"]
    assert smooth["mean_rad_per_tick"] < 0.02 and smooth["max_rad"] < 0.5  # 0.008 and 0.15 measured


def test_holosomas_own_g1_motion_imports_validates_and_trains(tmp_path: Path, capsys) -> None:
    """holosoma's box-carrying clip, recorded on holosoma's G1 description (51 bodies, a world body, contour, sphere
    and intermediate links): imported from its joints, it validates against our G1 and trains."""
    from g1stack.cli import main

    source = fetch_pinned("holosoma_g1_largebox")
    out = tmp_path / "box.npz"
    assert main(["motion", "import", str(source), "--other-model", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dropped 20 bodies our G1 model lacks: pelvis_contour_link," in text
    assert "30 shared bodies against our FK of the file's joints, worst: torso_link 1.0 cm" in text
    assert main(["motion", "validate", str(out)]) == 0
    assert f"{out}: valid" in capsys.readouterr().out
    run = tmp_path / "run"
    args = ["train", "--config", "smoke", "--motion", str(out), "--run", str(run), "--no-tensorboard", "--no-progress"]
    assert main(args) == 0
    assert (run / "export" / "policy.onnx").is_file()
