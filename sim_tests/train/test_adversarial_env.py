"""AMP and ADD on the G1 TrackingEnv: the features at a reference state initialisation, and ``train`` end to end
(method amp / add on the smoke preset: disc/ figures, the discriminator in the checkpoint, the same export contract).

Slow (each builds the G1 tracking model, ~2 s, and trains two tiny iterations).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from g1stack.train.adversarial.build import attach
from g1stack.train.adversarial.config import ADDConfig, AMPConfig, DiscriminatorConfig
from g1stack.train.adversarial.features import amp_features
from g1stack.train.adversarial.protocol import EnvObserver
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import DomainRandomizationConfig
from g1stack.train.training import load_config

SMOKE = Path(__file__).resolve().parents[2] / "configs" / "train" / "smoke.yaml"
TINY_DISC = {"hidden": [32, 32], "batch_size": 64}

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny networks gain nothing from more threads; on a shared 2-core machine contention makes them slower."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _env_config(**changes: object) -> TrackingEnvConfig:
    """Two arm-wave envs started at frame 0 with no noise and no randomisation, on one serial physics thread."""
    fixed = {"motions": ("arm_wave",), "num_envs": 2, "physics_backend": "serial", "num_threads": 1,
             "start_mode": "start", "reset_noise": None, "randomization": DomainRandomizationConfig.none()}  # fmt: skip
    return TrackingEnvConfig(**{**fixed, **changes})


@pytest.fixture(scope="module")
def env() -> Iterator[object]:
    from g1stack.train.env.tracking_env import TrackingEnv

    e = TrackingEnv(_env_config(imitation_weight=0.0, task_weight=1.0))
    yield e
    e.close()


def test_amp_and_add_see_the_reference_at_a_reference_state_initialisation(env) -> None:
    disc = DiscriminatorConfig(hidden=(16,), batch_size=16)
    amp = attach("amp", env, AMPConfig(discriminator=disc, task="heading_velocity"), ADDConfig())
    try:
        assert isinstance(env.task_reward, EnvObserver)
        env.reset(seed=0)
        # Started at frame 0 with no noise: the robot IS the reference's first row, so Φ(robot) is the data's Φ.
        phi = amp.features(env)
        np.testing.assert_allclose(phi, amp.data.table[[0, 0]].numpy(), atol=1e-6)
        amp.reset(env)
        result = env.step(np.zeros((2, env.num_actions), dtype=np.float32))
        r = amp.reward(env, result)
        assert r.shape == (2,) and np.all(np.isfinite(r)) and np.all((r >= 0.0) & (r <= 0.5))  # w_S · r_S ≤ 0.5
        assert len(amp.replay) == 2
        assert "reward/task" in result.info  # the env's task slot carried w_G · r_G
    finally:
        env.task_reward = None
    add = attach("add", env, AMPConfig(), ADDConfig(discriminator=disc))
    try:
        env.reset(seed=0)
        delta = add.delta(env)
        assert delta.shape == (2, 12 + 6 * (len(env.bodies.names) - 1) + 29)  # 119 on the G1's 14 bodies
        # Perfect tracking at the initialisation (the sensors are refreshed on reset): Δ is the zero vector.
        np.testing.assert_allclose(delta, 0.0, atol=1e-6)
        result = env.step(np.zeros((2, env.num_actions), dtype=np.float32))
        assert np.all(np.isfinite(add.reward(env, result)))
    finally:
        env.task_reward = None
    # Root-body features read the same row as amp_features on the reference state itself.
    ref = env.reference.state(np.array([0]), np.array([0]))
    np.testing.assert_allclose(amp.data.table[0].numpy(), amp_features(ref, 0, env.bodies.end_effector_index)[0], 1e-5)


@pytest.mark.parametrize("method", ["amp", "add"])
def test_train_end_to_end(method: str, tmp_path: Path) -> None:
    from g1stack.deploy.policy_runtime import read_policy_spec
    from g1stack.train.env.observations import actor_obs_spec
    from g1stack.train.ppo.checkpoint import latest_checkpoint, load_checkpoint
    from g1stack.train.training import train

    cfg = load_config(
        SMOKE, [{"method": method, "amp": {"discriminator": TINY_DISC}, "add": {"discriminator": TINY_DISC}}]
    )
    run = train(cfg, tmp_path / method, progress=False, tensorboard=False)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    assert {"disc/d_data", "disc/d_policy", "disc/grad_penalty", "disc/reward"} <= rows[-1].keys()
    state = load_checkpoint(latest_checkpoint(run))["reward_hook"]  # type: ignore[arg-type]
    assert state["name"] == method and state["updates"] >= 2
    spec = read_policy_spec(run / "export" / "policy.onnx")
    assert spec.extra["method"] == method
    assert spec.obs == actor_obs_spec(29, 29, noise=True)  # the DeepMimic policy's observation: same deploy contract


def test_an_amp_steering_policy_observes_its_command_and_deploys_without_a_reference(
    tmp_path: Path, load_on_g1
) -> None:
    """method amp, a heading task, env.command_input on, env.reference_input off: the env observes the task's
    velocity command, the export carries a velocity_command term and no reference term, and deploy's runtime
    puts an operator's command in the same columns."""
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.hw_drivers.types import RobotState
    from g1stack.train.env.observations import REFERENCE_TERMS
    from g1stack.train.training import train

    steer = {"task": "heading_velocity", "discriminator": TINY_DISC}
    cfg = load_config(
        SMOKE, [{"method": "amp", "amp": steer, "env": {"command_input": True, "reference_input": False}}]
    )
    run = train(cfg, tmp_path / "steer", progress=False, tensorboard=False)
    robot = g1_robot_spec("g1_29dof")
    runtime = load_on_g1(run / "export" / "policy.onnx")
    spec = runtime.spec
    assert "velocity_command" in spec.obs.term_names and not REFERENCE_TERMS & set(spec.obs.term_names)
    assert spec.motion is None and not list((run / "export").glob("*.npz"))  # deploy needs no motion file
    assert spec.extra["motions"] == ["arm_wave"]
    (slot,) = [s for s in spec.obs.layout() if s.term == "velocity_command"]
    state = RobotState.allocate(robot.joint_names, has_imu=True)
    state.q[:] = robot.default_pos
    state.imu_quat[:] = (1.0, 0.0, 0.0, 0.0)
    runtime.step(state, np.array([0.6, -0.2, 0.3]))
    np.testing.assert_allclose(runtime.obs[0, slot.start : slot.start + 3], [0.6, -0.2, 0.3], rtol=1e-6)


def test_the_env_observes_the_task_command_of_each_env() -> None:

    from g1stack.train.adversarial.tasks import HeadingVelocityTask
    from g1stack.train.env.tracking_env import TrackingEnv

    env = TrackingEnv(_env_config(command_input=True))
    try:
        with pytest.raises(RuntimeError, match="command_source"):
            env.reset(seed=0)  # a command input with nothing to fill it is refused, not observed as zeros
        task = HeadingVelocityTask(AMPConfig().heading_velocity, 0, np.random.default_rng(0))
        env.command_source = task.velocity_command
        task.direction, task.speed = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0.5, 1.0])
        obs, _ = env.reset(seed=0)
        (slot,) = [s for s in env.obs_spec.layout() if s.term == "velocity_command"]
        # The arm-wave clip starts facing world +x: env 0 is asked 0.5 m/s straight ahead, env 1 1 m/s to its left.
        np.testing.assert_allclose(obs[:, slot.start : slot.start + 3], [[0.5, 0.0, 0.0], [0.0, 1.0, 0.0]], atol=0.05)
        np.testing.assert_allclose(obs[:, slot.start : slot.start + 3], task.velocity_command(env), atol=1e-6)
    finally:
        env.close()
