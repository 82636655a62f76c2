"""Evaluation of tracking policies (train/eval/, train/eval_cli.py) and the sim2sim model perturbation.

The batched evaluation is checked against the env's own terminations (zero-action policy on the bundled 3-s
"stand" clip) and against hand-worked error values (the env's robot state replaced by the reference plus known
offsets); the ONNX path refuses a policy whose contract differs from the env; ``g1stack eval`` writes the report;
the perturbation reaches the plant's MuJoCo model.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from g1stack.cli import main as g1stack_main
from g1stack.contract.errors import ContractMismatch
from g1stack.contract.policy_spec import ObsSpec
from g1stack.contract.rotations import quat_mul
from g1stack.hw_drivers.backends.sim import SimBackendConfig, simulated_pair
from g1stack.hw_drivers.mujoco_plant import ModelPerturbation, make_g1_plant
from g1stack.hw_drivers.profile import parse_options
from g1stack.train import eval_cli
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.observations import OBS_ANCHOR_BODY
from g1stack.train.env.randomization import DomainRandomizationConfig, PushConfig
from g1stack.train.env.rewards import TrackingState
from g1stack.train.env.tracking_env import TrackingEnv
from g1stack.train.eval import (
    EVAL_FILE,
    EVAL_MAX_EPISODE_S,
    RANDOMIZATIONS,
    EvalCallback,
    EvalError,
    eval_env_config,
    evaluate,
    evaluate_onnx,
    parse_perturbation,
    perturbation_options,
    sim2sim_config,
    sim2sim_eval,
)
from g1stack.train.export import export_actor_critic, write_motion_for_policy
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.training import TrainConfig, export_policy, save_config

N = 4
# "stand": 3 s at 50 Hz → K = 151 rows; hold 1 s → the env truncates at tick 150 + 50 = 200.
ROWS, END_TICK = 151, 200

TRAIN_ENV = TrackingEnvConfig(motions=("stand",), physics_backend="serial", num_threads=1)


@pytest.fixture(scope="module")
def env():
    e = TrackingEnv(eval_env_config(TRAIN_ENV, num_envs=N, seed=0))
    yield e
    e.close()


def _zeros(env: TrackingEnv):
    return lambda obs: np.zeros((obs.shape[0], env.num_actions), dtype=np.float32)


def _fresh_policy(env: TrackingEnv) -> ActorCritic:
    torch.manual_seed(0)
    return ActorCritic(env.obs_dim, env.critic_obs_dim, env.num_actions, PolicyConfig((32,), (32,)))


# -- the eval config ---------------------------------------------------------------------------------------------


def test_eval_env_config_starts_at_frame_zero_without_noise_and_without_pushes() -> None:
    train = TrackingEnvConfig(motions=("stand",), num_envs=4096, seed=1)
    cfg = eval_env_config(train, num_envs=8, seed=7)
    assert (cfg.num_envs, cfg.seed, cfg.start_mode, cfg.reset_noise) == (8, 7, "start", None)
    assert cfg.randomization == dataclasses.replace(train.randomization, push=None)  # as trained, pushes off
    assert cfg.max_episode_s == EVAL_MAX_EPISODE_S  # the clip's end ends an episode, not the 10-s time-out
    assert cfg.reward == train.reward and cfg.motions == train.motions
    assert eval_env_config(train, num_envs=1, seed=0, randomization="none").randomization == (
        DomainRandomizationConfig.none()
    )
    no_push = dataclasses.replace(train, randomization=dataclasses.replace(train.randomization, push=None))
    assert eval_env_config(no_push, num_envs=1, seed=0, pushes=True).randomization.push == PushConfig()
    with pytest.raises(EvalError, match="unknown domain randomisation preset 'gentle'"):
        eval_env_config(train, num_envs=1, seed=0, randomization="gentle")


def test_evaluate_refuses_an_env_with_random_starts() -> None:
    fake = SimpleNamespace(cfg=TrackingEnvConfig(motions=("stand",), start_mode="uniform", reset_noise=None))
    with pytest.raises(EvalError, match=r"start_mode 'uniform'.*eval_env_config"):
        evaluate(lambda obs: obs, fake)  # type: ignore[arg-type]


# -- evaluate() --------------------------------------------------------------------------------------------------


def test_zero_action_policy_falls_and_the_figures_match_the_envs_terminations(env: TrackingEnv) -> None:
    report = evaluate(_zeros(env), env, seed=0)

    # The same episodes by hand: step zeros until each env's first done, read its tick and termination flag, and
    # average the env's body error over the ticks 1 … T (all inside the clip here, see below).
    env.reset(seed=0)
    length = np.zeros(N, dtype=np.int64)
    fell = np.zeros(N, dtype=bool)
    body_sum = np.zeros(N)
    running = np.ones(N, dtype=bool)
    while running.any():
        result = env.step(np.zeros((N, env.num_actions), dtype=np.float32))
        length += running
        body_sum += np.where(running, env.last_errors["body_pos"], 0.0)
        done = result.terminated | result.truncated
        fell |= running & result.terminated
        running &= ~done

    assert fell.all() and (length < ROWS - 1).all(), "zero actions: the G1 falls within the 3-s clip"
    episodes = report["episodes"]
    assert [e["length_steps"] for e in episodes] == length.tolist()
    assert [e["fell"] for e in episodes] == fell.tolist()
    assert [e["success"] for e in episodes] == [False] * N  # terminated before row 150
    assert report["num_episodes"] == N
    assert report["fall_rate"] == 1.0 and report["success_rate"] == 0.0 and report["timeout_rate"] == 0.0
    assert report["mean_episode_length_steps"] == pytest.approx(length.mean())
    assert report["mean_episode_length_s"] == pytest.approx(length.mean() * 0.02)
    np.testing.assert_allclose([e["body_pos_error_m"] for e in episodes], body_sum / length, rtol=1e-12)
    assert report["per_clip"]["stand"]["episodes"] == N and report["per_clip"]["stand"]["fall_rate"] == 1.0
    assert len(report["per_joint_error_rad"]) == 29 and all(v > 0.0 for v in report["per_joint_error_rad"].values())
    assert "torso_link" in report["per_body_error_m"]
    json.dumps(report, allow_nan=False)  # JSON-ready


def test_error_maths_on_hand_made_states(env: TrackingEnv, monkeypatch: pytest.MonkeyPatch) -> None:
    """The robot state is replaced by the reference plus known offsets (the physics runs but is not looked at):

    every env: bodies +2 cm up, root +(3, 4, 0) cm (‖·‖ = 5 cm), root turned 0.1 rad about z, joint 0 +0.29 rad;
    env 1 from tick 50 on: bodies another +28 cm up → anchor z error 0.30 m > 0.25 m: it terminates at tick 50.
    """
    read_state = env._read_state
    half = 0.05  # half of the 0.1-rad yaw
    yaw = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])

    def fake_read_state() -> None:
        read_state()
        ref = env.reference_now
        body_pos = ref.body_pos + np.array([0.0, 0.0, 0.02])
        late = (np.arange(env.num_envs) == 1) & (env.ticks >= 50)
        body_pos[late, :, 2] += 0.28
        joint_pos = ref.joint_pos.copy()
        joint_pos[:, 0] += 0.29
        env.robot_state_now = TrackingState(
            joint_pos=joint_pos,
            joint_vel=ref.joint_vel,
            root_pos=ref.root_pos + np.array([0.03, 0.04, 0.0]),
            root_quat=quat_mul(np.tile(yaw, (env.num_envs, 1)), ref.root_quat),
            root_ang_vel=ref.root_ang_vel,
            body_pos=body_pos,
            body_quat=ref.body_quat,
            body_lin_vel=ref.body_lin_vel,
            body_ang_vel=ref.body_ang_vel,
            com_pos=ref.com_pos,
        )

    monkeypatch.setattr(env, "_read_state", fake_read_state)
    monkeypatch.setattr(env, "_forbidden_contact", lambda: np.zeros(env.num_envs, dtype=bool))
    report = evaluate(_zeros(env), env, seed=0)

    ep = report["episodes"]
    for i in (0, 2, 3):  # tracked every row: success, truncated at the clip's end + hold
        assert (ep[i]["success"], ep[i]["fell"], ep[i]["length_steps"]) == (True, False, END_TICK)
        assert ep[i]["body_pos_error_m"] == pytest.approx(0.02, abs=1e-12)
        assert ep[i]["body_pos_rel_error_m"] == pytest.approx(0.02, abs=1e-12)  # same xy and heading: same targets
    assert (ep[1]["success"], ep[1]["fell"], ep[1]["length_steps"]) == (False, True, 50)
    # Rows 1 … 50 count, the terminal row 50 included: (49 · 0.02 + 0.30) / 50 = 1.28 / 50 = 0.0256 m.
    assert ep[1]["body_pos_error_m"] == pytest.approx(0.0256, abs=1e-12)
    for e in ep:
        assert e["root_pos_error_m"] == pytest.approx(0.05, abs=1e-12)
        assert e["root_rot_error_rad"] == pytest.approx(0.1, abs=1e-9)
        assert e["joint_error_rad"] == pytest.approx(0.29 / 29, abs=1e-12)  # 0.01 rad
    assert report["success_rate"] == 0.75 and report["fall_rate"] == 0.25
    assert report["mean_episode_length_steps"] == pytest.approx((3 * 200 + 50) / 4)  # 162.5
    body = report["body_pos_error_m"]
    assert body["mean"] == pytest.approx((3 * 0.02 + 0.0256) / 4)  # 0.0214
    assert body["median"] == pytest.approx(0.02)
    assert body["p90"] == pytest.approx(0.02 + 0.7 * 0.0056)  # linear percentile: index 0.9 · 3 = 2.7 → 0.02392
    joints = report["per_joint_error_rad"]
    first = next(iter(joints))
    assert joints[first] == pytest.approx(0.29)
    assert all(v == pytest.approx(0.0, abs=1e-12) for v in list(joints.values())[1:])
    # The breakdown leaves out the terminal row (the env has reset that env's state): 0.02 m for every body.
    assert all(v == pytest.approx(0.02, abs=1e-12) for v in report["per_body_error_m"].values())


# -- exported policies ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_dir(env: TrackingEnv, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A training run folder: config.yaml and export/ (a fresh, untrained policy and the stand clip)."""
    run = tmp_path_factory.mktemp("run")
    save_config(TrainConfig(env=TRAIN_ENV), run)
    export_policy(_fresh_policy(env), env, run / "export")
    return run


def test_evaluate_onnx_refuses_a_policy_whose_observation_differs(env: TrackingEnv, tmp_path: Path) -> None:
    _, ref = write_motion_for_policy(env.source_clips[0], tmp_path, "stand", OBS_ANCHOR_BODY)
    spec = env.policy_spec(ref)
    terms = list(spec.obs.terms)
    terms[1] = dataclasses.replace(terms[1], scale=0.5 if terms[1].scale != 0.5 else 0.25)
    other = dataclasses.replace(spec, obs=ObsSpec(tuple(terms), spec.obs.history_layout))
    export_actor_critic(_fresh_policy(env), other, tmp_path / "policy.onnx")
    with pytest.raises(ContractMismatch) as info:
        evaluate_onnx(tmp_path / "policy.onnx", episodes=1)
    assert info.value.field == "obs.terms[1].scale"
    assert repr(terms[1].name) in info.value.message


def test_evaluate_onnx_refuses_a_motion_file_with_other_bytes(run_dir: Path, tmp_path: Path) -> None:
    for name in ("policy.onnx", "stand.npz"):
        (tmp_path / name).write_bytes((run_dir / "export" / name).read_bytes())
    with open(tmp_path / "stand.npz", "ab") as f:
        f.write(b"\0")
    with pytest.raises(ContractMismatch) as info:
        evaluate_onnx(tmp_path / "policy.onnx", episodes=1)
    assert info.value.field == "motion.sha256"


def test_cli_evaluates_a_run_folder_and_writes_the_report(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = g1stack_main(["eval", str(run_dir), "--episodes", "2", "--seed", "3", "--randomization", "none", "--json"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((run_dir / "eval" / "eval.json").read_text())
    assert printed == written
    documented = {
        "num_episodes", "success_rate", "fall_rate", "timeout_rate", "mean_episode_length_s", "body_pos_error_m",
        "body_pos_rel_error_m", "root_pos_error_m", "root_rot_error_rad", "joint_error_rad", "per_joint_error_rad",
        "per_body_error_m", "per_clip", "episodes", "policy", "motion", "randomization", "seed", "env_config",
    }  # fmt: skip
    assert documented <= set(written)
    assert written["num_episodes"] == 2 and written["randomization"] == "none" and written["seed"] == 3
    assert set(written["body_pos_error_m"]) == {"mean", "median", "p90"}
    assert written["env_config"] == str((run_dir / "config.yaml").resolve())
    assert written["policy"] == str((run_dir / "export" / "policy.onnx").resolve()) and written["motion"] == "stand"
    assert len(written["episodes"]) == 2 and 0 < written["mean_episode_length_steps"] <= END_TICK
    for png in ("per_joint_error.png", "per_body_error.png"):
        assert (run_dir / "eval" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = eval_cli.format_report(written)
    assert f"falls {100.0 * written['fall_rate']:.1f} %" in table and "joint angle, rad" in table


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--perturb", "mass=1.1"], "add --sim2sim"),
        (["--sim2sim", "--perturb", "weight=2"], "'weight=2' is not KEY=VALUE"),
        (["--sim2sim", "--perturb", "kp=0"], "perturbation kp_scale: must be > 0"),
        (["--episodes", "0"], "--episodes must be >= 1"),
    ],
)
def test_cli_refuses_bad_options_before_evaluating(
    tmp_path: Path, argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert g1stack_main(["eval", str(tmp_path / "missing.onnx"), *argv]) == 2
    assert message in capsys.readouterr().err


def test_cli_randomization_choices_are_the_evaluations() -> None:
    assert eval_cli.RANDOMIZATION_CHOICES == RANDOMIZATIONS


# -- the learning benchmark callback -------------------------------------------------------------------------------


class _Writer:
    def __init__(self) -> None:
        self.scalars: list[tuple[str, float, int]] = []

    def add_scalar(self, key: str, value: float, step: int) -> None:
        self.scalars.append((key, value, step))


def test_eval_callback_appends_a_row_every_n_iterations(env: TrackingEnv, tmp_path: Path) -> None:
    # A resumed run at iteration 2: the row of iteration 4 (written after the checkpoint) is dropped.
    (tmp_path / EVAL_FILE).write_text('{"iteration": 2, "success_rate": 0.5}\n{"iteration": 4}\n')
    writer = _Writer()
    runner = SimpleNamespace(
        policy=_fresh_policy(env), run_dir=tmp_path, iteration=2, tensorboard=True, _tensorboard_writer=lambda: writer
    )
    callback = EvalCallback(TrainConfig(env=TRAIN_ENV), runner, every=3, episodes=2)
    try:
        assert [json.loads(line)["iteration"] for line in (tmp_path / EVAL_FILE).read_text().splitlines()] == [2]
        callback(4, {"env_steps": 4000, "elapsed_s": 12.5})  # 4 % 3 != 0: no evaluation
        assert callback.env is None
        callback(6, {"env_steps": 6000, "elapsed_s": 20.0})
        assert callback.env is not None and callback.env.num_envs == 2
    finally:
        callback.close()
    rows = [json.loads(line) for line in (tmp_path / EVAL_FILE).read_text().splitlines()]
    assert len(rows) == 2
    row = rows[1]
    assert (row["iteration"], row["env_steps"], row["elapsed_s"]) == (6, 6000, 20.0)
    assert set(row) == {"iteration", "env_steps", "elapsed_s", "eval_s", *EvalCallback.METRICS}
    assert 0.0 <= row["success_rate"] <= 1.0 and row["body_pos_error_m"] > 0.0 and row["eval_s"] > 0.0
    assert ("eval/success_rate", row["success_rate"], 6) in writer.scalars
    assert {key for key, _, _ in writer.scalars} == {f"eval/{k}" for k in EvalCallback.METRICS}


def test_eval_callback_on_a_data_parallel_worker_does_nothing(tmp_path: Path) -> None:
    (tmp_path / EVAL_FILE).write_text('{"iteration": 4}\n')
    worker = SimpleNamespace(policy=None, run_dir=tmp_path, iteration=2, dist=SimpleNamespace(is_main=False))
    callback = EvalCallback(TrainConfig(env=TRAIN_ENV), worker, every=1, episodes=2)
    callback(3, {"env_steps": 10, "elapsed_s": 1.0})
    assert callback.env is None  # no env built, no evaluation
    assert (tmp_path / EVAL_FILE).read_text() == '{"iteration": 4}\n'  # rank 0 owns the file


# -- sim2sim on a perturbed robot ----------------------------------------------------------------------------------

PERTURBED = ModelPerturbation(mass_scale=1.1, foot_friction=0.6, kp_scale=0.9, kd_scale=1.2, effort_scale=0.8)


def test_the_perturbation_changes_the_plants_model() -> None:
    elbow = "left_elbow_joint"
    nominal = make_g1_plant((elbow,), hold="none")
    plant = make_g1_plant((elbow,), hold="none", perturbation=PERTURBED)
    m0, m = nominal.model, plant.model
    np.testing.assert_allclose(m.body_mass[1:], 1.1 * m0.body_mass[1:], rtol=1e-12)
    np.testing.assert_allclose(m.body_inertia[1:], 1.1 * m0.body_inertia[1:], rtol=1e-12)
    assert m.body_mass[0] == m0.body_mass[0]  # the world
    np.testing.assert_allclose(m.body_subtreemass[1], 1.1 * m0.body_subtreemass[1], rtol=1e-12)  # mj_setConst ran
    np.testing.assert_allclose(m.actuator_forcerange, 0.8 * m0.actuator_forcerange, rtol=1e-12)
    np.testing.assert_allclose(plant.effort, 0.8 * nominal.effort, rtol=1e-12)
    changed = np.flatnonzero(m.geom_friction[:, 0] != m0.geom_friction[:, 0])
    assert changed.size > 0 and np.all(m.geom_friction[changed, 0] == 0.6)
    feet = {"left_ankle_roll_link", "right_ankle_roll_link"}
    assert {m.body(int(b)).name for b in m.geom_bodyid[changed]} == feet
    others = np.setdiff1d(np.arange(m.ngeom), changed)
    assert m.geom_priority[changed].min() > m.geom_priority[others].max()  # the foot's friction is the contact's

    # Undriven joints hold the default pose with the hardware gains × kp_scale, kd_scale (b1 = −kp, b2 = −kd).
    undriven = np.ones(m.nu, dtype=bool)
    undriven[plant._act] = False
    np.testing.assert_allclose(m.actuator_gainprm[undriven, 0], 0.9 * m0.actuator_gainprm[undriven, 0], rtol=1e-12)
    np.testing.assert_allclose(m.actuator_biasprm[undriven, 2], 1.2 * m0.actuator_biasprm[undriven, 2], rtol=1e-12)

    # A command kp = 40 N·m/rad, kd = 2 N·m·s/rad acts as 36 and 2.4; at rest 0.1 rad from the target,
    # τ = 36 · 0.1 = 3.6 N·m (nominal: 4.0 N·m).
    for p in (nominal, plant):
        q0 = p.read_joints(np.array([0]))[0]
        one = np.ones(1)
        p.set_motor_command(np.array([0]), q0 + 0.1, 0.0 * one, 40.0 * one, 2.0 * one, 0.0 * one)
    a = plant._act[0]
    assert (m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 1], m.actuator_biasprm[a, 2]) == pytest.approx(
        (36.0, -36.0, -2.4)
    )
    assert m0.actuator_gainprm[a, 0] == 40.0
    assert plant.read_joints(np.array([0]))[2][0] == pytest.approx(3.6)
    assert nominal.read_joints(np.array([0]))[2][0] == pytest.approx(4.0)


def test_the_perturbation_reaches_the_sim_backend_through_its_options(tmp_path: Path) -> None:
    perturbation = parse_perturbation("mass=1.1, friction=0.6,kp=0.9,kd=1.2,effort=0.8,latency=0.02")
    assert perturbation == {"mass": 1.1, "friction": 0.6, "kp": 0.9, "kd": 1.2, "effort": 0.8, "latency": 0.02}
    policy = tmp_path / "policy.onnx"
    policy.write_bytes(b"not read here")
    config = sim2sim_config(policy, perturbation)
    assert config.policy.path == str(policy.resolve()) and config.control.enabled is False
    options = {**config.hardware.profile["options"], **config.hardware.options}
    backend = parse_options(SimBackendConfig, options, "test")
    assert backend.perturbation() == PERTURBED and backend.latency_s == 0.02 and backend.hold == "none"
    pair = simulated_pair(hold="none", mass_scale=1.1, effort_scale=0.8)
    try:
        nominal = make_g1_plant(hold="none")
        np.testing.assert_allclose(pair.plant.model.body_mass[1:], 1.1 * nominal.model.body_mass[1:], rtol=1e-12)
        np.testing.assert_allclose(pair.plant.effort, 0.8 * nominal.effort, rtol=1e-12)
    finally:
        pair.device.stop()


@pytest.mark.parametrize(
    ("value", "message"),
    [({"mass": 0.0}, "perturbation mass_scale: must be > 0"), ({"friction": -0.1}, "foot_friction: must be >= 0"),
     ({"latency": 2.0}, "latency: must be >= 0 and <= 1 s"), ({"stiffness": 1.0}, "unknown perturbation 'stiffness'")],
)  # fmt: skip
def test_bad_perturbations_are_clear_errors(value: dict[str, float], message: str) -> None:
    with pytest.raises(EvalError, match=message):
        perturbation_options(value)
    with pytest.raises(EvalError, match="is given twice"):
        parse_perturbation("kp=0.9,kp=1.1")


@pytest.mark.slow
def test_sim2sim_eval_runs_the_daemon_on_the_perturbed_robot(run_dir: Path, tmp_path: Path) -> None:
    perturbation = {"mass": 1.1, "kp": 0.9, "latency": 0.01}
    report = sim2sim_eval(run_dir, duration_s=1.5, report_dir=tmp_path, perturbation=perturbation, plots=False)
    assert report["perturbation"] == perturbation
    assert isinstance(report["fell"], bool) and "max_tilt_deg" in report and "safety_events" in report
    assert report["time_in_state_s"]["RUN"] > 0.0  # STAND (0.5 s), then the policy ran
    assert report["tracking"]["motion"]["id"] == "stand"
    assert (tmp_path / "report.json").is_file()
