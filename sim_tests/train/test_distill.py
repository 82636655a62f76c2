"""Teacher → student distillation on the real env, with the shipped squat policy as the teacher: the teachers'
actions stored are the teacher's on the same observations, the stepped action follows the seeded draws, a smoke run
writes checkpoints and resumes, a checkpoint can teach, and bad teachers are refused with a clear message."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from g1stack.cli import main
from g1stack.contract.metadata import policy_spec_to_metadata
from g1stack.train.distill.config import DistillConfig
from g1stack.train.distill.distiller import RNG_OFFSET, Distiller
from g1stack.train.distill.teachers import TeacherError, TeacherSet, check_teacher, load_teacher
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.randomization import dr_preset
from g1stack.train.env.tracking_env import TrackingEnv
from g1stack.train.ppo.checkpoint import latest_checkpoint, load_checkpoint
from g1stack.train.ppo.networks import PolicyConfig
from g1stack.train.ppo.ppo import PPOConfig
from g1stack.train.ppo.runner import OnPolicyRunner, RunnerConfig

ROOT = Path(__file__).resolve().parents[2]
SQUAT_POLICY = ROOT / "policies" / "g1_squat_deepmimic"
SQUAT_ONNX = SQUAT_POLICY / "policy.onnx"
SQUAT_CLIP = SQUAT_POLICY / "squat.npz"
SMOKE = str(ROOT / "configs" / "train" / "smoke.yaml")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def env() -> TrackingEnv:
    # No randomisation: no observation noise, so the teacher's (noise-free) observation is the student's.
    cfg = TrackingEnvConfig(motions=(str(SQUAT_CLIP),), num_envs=3, num_threads=1, randomization=dr_preset("none"))
    env = TrackingEnv(cfg)
    yield env
    env.close()


def _onnx_actions(obs: np.ndarray) -> np.ndarray:
    session = ort.InferenceSession(str(SQUAT_ONNX), providers=["CPUExecutionProvider"])
    return session.run(["actions"], {"obs": obs.astype(np.float32)})[0]


def test_stored_teacher_actions_are_the_teachers_on_the_same_observations_and_the_draws_pick_the_action(
    env: TrackingEnv, tmp_path: Path
) -> None:
    seed, beta, t = 0, 10.0, 5  # p(t) = t/β = 0.5
    distiller = Distiller(DistillConfig(teachers=(str(SQUAT_POLICY),), beta=beta), env, [load_teacher(SQUAT_POLICY)],
                          seed=seed)  # fmt: skip
    ppo = PPOConfig(num_steps_per_env=6, num_learning_epochs=1, num_mini_batches=1)
    runner = OnPolicyRunner(env, PolicyConfig(actor_hidden=(32,), critic_hidden=(32,)), ppo,
                            RunnerConfig(seed=seed, num_iterations=t + 1), tmp_path, tensorboard=False,
                            distiller=distiller)  # fmt: skip
    runner.iteration = t  # the rollout of iteration t
    rows = runner.learn(progress=False)
    storage = runner.storage
    assert storage.teacher_actions is not None and storage.student_mask is not None
    # The teachers' actions stored are the shipped ONNX run on the stored (student = teacher) observations.
    obs = storage.obs.flatten(0, 1).numpy()
    expected = _onnx_actions(obs)
    np.testing.assert_allclose(storage.teacher_actions.flatten(0, 1).numpy(), expected, rtol=1e-5, atol=1e-5)
    # Which action was stepped: u ~ default_rng(seed + 3), one draw per env per step, student where u <= 0.5.
    u = np.random.default_rng(seed + RNG_OFFSET).random((ppo.num_steps_per_env, env.num_envs))
    assert np.array_equal(storage.student_mask.numpy(), u <= 0.5)
    mask = storage.student_mask
    assert torch.equal(storage.actions[~mask], storage.teacher_actions[~mask])
    assert not torch.equal(storage.actions[mask], storage.teacher_actions[mask])  # the student's own, sampled
    assert rows[0]["distill/w_ppo"] == pytest.approx(0.5) and rows[0]["distill/w_imitation"] == pytest.approx(0.5)


def test_smoke_run_with_the_shipped_teacher_checkpoints_resumes_and_a_checkpoint_teaches(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], env: TrackingEnv
) -> None:
    run = tmp_path / "student"
    common = ["--run", str(run), "--no-tensorboard", "--no-progress", "--no-export"]
    args = ["train", "--config", SMOKE, "--method", "intermimic", "--teachers", str(SQUAT_POLICY), *common]
    assert main([*args, "--set", "intermimic.beta=2"]) == 0
    out = capsys.readouterr().out
    assert "method: intermimic" in out and f"teachers: {SQUAT_POLICY}   schedule: notes   references: teacher" in out
    payload = load_checkpoint(latest_checkpoint(run))
    assert payload["iteration"] == 2 and payload["distiller"]["name"] == "intermimic"
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["distill/w_ppo"] for r in rows] == [0.0, 0.5]  # t = 0, 1 with β = 2
    assert rows[0]["distill/student_frac"] == 0.0  # t = 0: the teacher steps everywhere

    # Resume: the run's own config (teachers included), one more iteration, the mixing RNG restored.
    assert main(["train", "--run", str(run), "--resume", "--iterations", "3", "--no-tensorboard", "--no-progress",
                 "--no-export"]) == 0  # fmt: skip
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert rows[2]["distill/w_ppo"] == 1.0  # t = 2 = β
    assert load_checkpoint(latest_checkpoint(run))["distiller"]["rng"] != payload["distiller"]["rng"]

    # The student's run folder (a checkpoint, no export) is itself a teacher: of the clip it tracked, its teacher's
    # rollout of the squat (not the mocap squat, so it is no teacher for an env on the mocap).
    from g1stack.contract.motion import load_motion

    teacher = load_teacher(run)
    assert teacher.source.suffix == ".pt"
    assert teacher.motions == (("squat", load_motion(run / "teacher_references" / "squat.npz").sha256),)
    with pytest.raises(TeacherError, match=r"clip squat of env\.motions has no teacher"):
        TeacherSet([teacher], env)
    check_teacher(teacher, env)  # but it fits the env: same robot, action layout, rates, observable terms


def _doctored_teacher(tmp_path: Path, **changes) -> Path:
    """A copy of the shipped policy whose PolicySpec has ``changes`` applied (its motion copied beside it)."""
    from g1stack.train.distill.teachers import _onnx_spec

    spec = dataclasses.replace(_onnx_spec(SQUAT_ONNX), **changes)
    model = onnx.load(str(SQUAT_ONNX))
    del model.metadata_props[:]
    for key, value in policy_spec_to_metadata(spec).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    folder = tmp_path / "doctored"
    folder.mkdir(parents=True)
    onnx.save(model, str(folder / "policy.onnx"))
    shutil.copy(SQUAT_CLIP, folder / "squat.npz")
    return folder


def test_bad_teachers_are_refused_with_a_clear_message(
    env: TrackingEnv, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A missing file, through the CLI: one line, exit status 2.
    missing = tmp_path / "nowhere" / "policy.onnx"
    assert main(["train", "--config", SMOKE, "--method", "intermimic", "--teachers", str(missing), "--run",
                 str(tmp_path / "r"), "--no-progress", "--no-export"]) == 2  # fmt: skip
    assert f"teacher {missing}: no such file or folder" in capsys.readouterr().err
    # --teachers with another method.
    assert main(["train", "--config", SMOKE, "--method", "amp", "--teachers", str(SQUAT_POLICY), "--print-config"]) == 2
    assert "--teachers: teachers are distilled by --method intermimic, not amp" in capsys.readouterr().err

    spec = load_teacher(SQUAT_POLICY).spec
    # A teacher for another robot.
    other_robot = _doctored_teacher(tmp_path / "a", robot=dataclasses.replace(spec.robot, variant="h1"))
    with pytest.raises(TeacherError, match=r"was trained for another robot: .*variant"):
        TeacherSet([load_teacher(other_robot)], env)
    # Another action layout: the same joints at twice the action scale.
    action = dataclasses.replace(spec.action, scale=tuple(2.0 * s for s in spec.action.scale))
    other_action = _doctored_teacher(tmp_path / "b", action=action)
    with pytest.raises(TeacherError, match=r"another action layout than the student \(action.scale differs\)"):
        TeacherSet([load_teacher(other_action)], env)
    # Another control rate.
    with pytest.raises(TeacherError, match=r"control_dt 0\.04 s"):
        TeacherSet([load_teacher(_doctored_teacher(tmp_path / "c", control_dt=0.04))], env)
    # Two teachers of one clip; a folder that is not a policy.
    with pytest.raises(TeacherError, match="has two teachers"):
        TeacherSet([load_teacher(SQUAT_POLICY), load_teacher(SQUAT_POLICY)], env)
    (tmp_path / "empty").mkdir()
    with pytest.raises(TeacherError, match=r"holds no policy\.onnx"):
        load_teacher(tmp_path / "empty")


def test_the_students_references_are_the_teachers_simulated_states(tmp_path: Path, monkeypatch) -> None:
    from g1stack.contract.motion import load_motion
    from g1stack.train import training
    from g1stack.train.distill import references

    overrides = {
        "method": "intermimic",
        "intermimic": {"teachers": [str(SQUAT_POLICY)]},  # student_reference: teacher (the default, the notes)
        "env": {"motions": [str(SQUAT_CLIP)], "num_envs": 2},
    }
    cfg = training.load_config(SMOKE, [overrides])
    env = training.build_env(cfg, tmp_path)
    try:
        mocap = load_motion(SQUAT_CLIP)
        rollout = env.source_clips[0]
        assert (tmp_path / "teacher_references" / "squat.npz").is_file()
        assert "teacher rollout" in rollout.source and rollout.sha256 != mocap.sha256
        assert rollout.num_frames == mocap.num_frames and rollout.fps == mocap.fps  # 50 Hz, tick for tick
        joints = mocap.with_joint_order(rollout.joint_names).joint_pos
        np.testing.assert_allclose(rollout.joint_pos[0], joints[0], atol=1e-9)  # frame 0: the reference start
        assert 0.0 < np.abs(rollout.joint_pos - joints).max() < 0.5  # the teacher's own states, close to the mocap

        # The student observes the rollout; the teacher still observes the mocap, at the same ticks.
        distiller = training.build_distiller(cfg, env)
        env.reset(seed=0)
        distiller.reset(env)
        ref = distiller.teachers.mocap.state(env.clip_ids, env.ticks)
        teacher_obs = distiller.teachers.obs[0]
        np.testing.assert_allclose(teacher_obs[:, :29], ref.joint_pos.astype(np.float32))  # motion_joint_pos
        np.testing.assert_allclose(env.inputs.motion_joint_pos, env.reference.state(env.clip_ids, env.ticks).joint_pos)
    finally:
        env.close()

    # Resume and export read the run's clip back instead of rolling the teacher out again.
    def no_rollout(*args, **kwargs):
        raise AssertionError("the cached teacher reference should have been read")

    monkeypatch.setattr(references, "teacher_rollout", no_rollout)
    again = training.build_env(cfg, tmp_path)
    try:
        assert again.source_clips[0].sha256 == rollout.sha256
    finally:
        again.close()
