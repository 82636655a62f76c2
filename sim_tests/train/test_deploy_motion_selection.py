"""``ctl set-command --motion NAME`` on a daemon running a tracking policy: the policy's own motion restarts from
its first frame (now in RUN), any other name is refused naming the one it tracks.

The policy is a freshly initialised tracker exported by the training pipeline (its actions are ~0: the robot,
held on the test stand, just follows the default pose); what is tested is the reference bookkeeping, not tracking.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from g1stack.deploy.config import ControlConfig, PolicyConfig, StandConfig, default_sim_config
from g1stack.deploy.control_api import request
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.state_machine import Mode
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.tracking_env import TrackingEnv
from g1stack.train.ppo.networks import ActorCritic
from g1stack.train.ppo.networks import PolicyConfig as NetConfig
from g1stack.train.training import export_policy


@pytest.fixture(scope="module")
def daemon() -> Iterator[Daemon]:
    folder = Path(tempfile.mkdtemp(prefix="g1s-motion-"))  # short: the socket path must stay < 108 bytes
    env = TrackingEnv(TrackingEnvConfig(motions=("squat",), num_envs=1, physics_backend="serial"))
    torch.manual_seed(0)
    policy = ActorCritic(env.obs_dim, env.critic_obs_dim, env.num_actions, NetConfig((32,), (32,)))
    onnx_path = export_policy(policy, env, folder / "policy")
    env.close()
    config = default_sim_config(hold="fixed", name="motion-selection")
    config = config.replace(
        control=ControlConfig(socket=str(folder / "d.sock")),
        stand=StandConfig(duration_s=0.2, gain_scale=dict(config.stand.gain_scale)),
        policy=PolicyConfig(path=str(onnx_path)),
    )
    d = Daemon(config, session_dir=folder / "session")
    d.start()
    try:
        deadline = time.monotonic() + 10.0
        while d.mode is not Mode.RUN:
            assert time.monotonic() < deadline, f"the daemon did not reach RUN (it is in {d.mode.name})"
            time.sleep(0.02)
        yield d
    finally:
        d.shutdown(reason="test end")
        shutil.rmtree(folder, ignore_errors=True)


def test_the_policys_motion_restarts_from_its_first_frame(daemon: Daemon) -> None:
    runtime = daemon.runtime
    assert runtime is not None and runtime.motion is not None and runtime.motion.ref.id == "squat"
    time.sleep(0.5)  # ~25 ticks at 50 Hz
    before = runtime.tick
    assert before >= 10
    reply = request("set-command", socket_path=daemon.socket_path, motion="squat")
    assert reply["ok"] is True and reply["restarted"] is True
    after = runtime.tick
    assert after < before and after <= 3  # rewound to frame 0, at most a few ticks ran since
    assert daemon.mode is Mode.RUN


def test_another_motion_is_refused_naming_the_one_tracked(daemon: Daemon) -> None:
    reply = request("set-command", socket_path=daemon.socket_path, motion="dance")
    assert reply["ok"] is False
    assert "'squat'" in reply["error"] and "'dance'" in reply["error"]
    assert daemon.mode is Mode.RUN
