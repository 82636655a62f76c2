"""Teachers: ordinary tracking policies (exported ONNX files or runner checkpoints), checked against the student's
env, observing it through their own contract and acting on the envs of the clips they were trained on.

A teacher observes what ITS PolicySpec lists, computed by the contract's term functions from the env's ObsInputs
(the same functions deploy uses), without noise: the student may observe less (or otherwise) than its teachers, and
its own observation is the env's ObsSpec, which is what its export records. Every env's teacher is the one whose
clip the env is tracking (matched by the clip's content hash, ``MotionClip.sha256``).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.contract.compat import obs_term_mismatches, robot_mismatches
from g1stack.contract.errors import G1StackError
from g1stack.contract.motion import load_motion
from g1stack.contract.obs_builder import ObsBuilder
from g1stack.contract.obs_terms import TermContext
from g1stack.contract.policy_spec import PolicySpec

ONNX_FILE = "policy.onnx"


class TeacherError(G1StackError, ValueError):
    """A teacher cannot be loaded, or does not fit the student's robot, action layout, rate or clips."""


@dataclass
class Teacher:
    """One loaded teacher policy."""

    source: Path
    """The file it was loaded from (an ONNX file or a runner checkpoint)."""
    spec: PolicySpec
    """Its contract: what it observes and how its actions become joint targets."""
    motions: tuple[tuple[str, str], ...]
    """(clip id, content sha256) of each clip it was trained on."""
    act: Callable[[np.ndarray], np.ndarray]
    """Raw observations (B, obs.dim) float32 → deterministic actions (B, A) float32 (the policy's mean)."""

    @property
    def name(self) -> str:
        return str(self.source)


# -- loading ------------------------------------------------------------------------------------------------------


def resolve_teacher_path(spec: str | os.PathLike[str]) -> Path:
    """The file a ``--teachers`` entry names: an ONNX file or ``.pt`` checkpoint as is; a folder holding
    ``policy.onnx``, ``export/policy.onnx`` or ``checkpoints/`` (its latest checkpoint); the name of a shipped policy
    (``g1_squat_deepmimic``: policies/g1_squat_deepmimic/). TeacherError otherwise."""
    from g1stack.train.ppo.checkpoint import latest_checkpoint

    path = Path(spec)
    if not path.exists() and path.parent == Path("."):  # a shipped policy by name, e.g. g1_squat_deepmimic
        from g1stack.presets import policies_root

        shipped = policies_root() / path.name
        if shipped.is_dir():
            path = shipped
    if path.is_file():
        if path.suffix not in (".onnx", ".pt"):
            raise TeacherError(f"teacher {path}: not a policy (expected an exported .onnx or a runner checkpoint .pt)")
        return path
    if path.is_dir():
        for candidate in (path / ONNX_FILE, path / "export" / ONNX_FILE):
            if candidate.is_file():
                return candidate
        latest = latest_checkpoint(path)
        if latest is not None:
            return latest
        raise TeacherError(
            f"teacher {path}: the folder holds no {ONNX_FILE}, export/{ONNX_FILE} or checkpoints/ckpt_*.pt"
        )
    raise TeacherError(f"teacher {path}: no such file or folder (give an exported policy or a training run)")


def load_teacher(spec: str | os.PathLike[str]) -> Teacher:
    """Load one teacher (see :func:`resolve_teacher_path`); TeacherError when it is not a usable policy."""
    path = resolve_teacher_path(spec)
    return _load_onnx(path) if path.suffix == ".onnx" else _load_checkpoint(path)


def teacher_motion_files(specs: Sequence[str]) -> list[str]:
    """The motion files the teachers were trained on, in order (what ``env.motions`` defaults to with
    ``--teachers``): the ``<id>.npz`` beside an ONNX teacher, a checkpoint's ``env.motions``."""
    out: list[str] = []
    for spec in specs:
        path = resolve_teacher_path(spec)
        if path.suffix == ".onnx":
            out.append(str(_onnx_motion_file(path, _onnx_spec(path))))
        else:
            out.extend(_checkpoint_config(path).env.motions)
    return out


def _onnx_spec(path: Path) -> PolicySpec:
    import onnx

    from g1stack.contract.metadata import MetadataError, policy_spec_from_metadata

    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:
        raise TeacherError(f"teacher {path}: not a readable ONNX file ({exc})") from None
    try:
        return policy_spec_from_metadata({p.key: p.value for p in model.metadata_props})
    except MetadataError as exc:
        raise TeacherError(f"teacher {path}: no usable g1stack PolicySpec in its metadata ({exc})") from None


def _onnx_motion_file(path: Path, spec: PolicySpec) -> Path:
    if spec.motion is None:
        raise TeacherError(
            f"teacher {path}: its contract names no reference motion; a teacher must be a tracking policy of a clip"
        )
    motion = path.parent / f"{spec.motion.id}.npz"
    if not motion.is_file():
        raise TeacherError(f"teacher {path}: its reference motion {motion.name} is not beside it")
    return motion


def _load_onnx(path: Path) -> Teacher:
    import onnxruntime as ort

    spec = _onnx_spec(path)
    clip = load_motion(_onnx_motion_file(path, spec))
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    out_name, in_name = spec.onnx_output_name, spec.onnx_input_name

    def act(obs: np.ndarray) -> np.ndarray:
        (actions,) = session.run([out_name], {in_name: np.ascontiguousarray(obs, dtype=np.float32)})
        return actions

    return Teacher(path, spec, ((spec.motion.id, clip.sha256),), act)  # type: ignore[union-attr]


def _checkpoint_config(path: Path) -> Any:
    from g1stack.train.config_io import from_plain
    from g1stack.train.ppo.checkpoint import load_checkpoint
    from g1stack.train.training import TrainConfig

    payload = load_checkpoint(path)
    saved = (payload.get("extra") or {}).get("train_config")
    if not isinstance(saved, dict):
        raise TeacherError(f"teacher {path}: the checkpoint holds no train_config (not written by g1stack train)")
    return from_plain(TrainConfig, saved)


def _load_checkpoint(path: Path) -> Teacher:
    import torch

    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.contract.policy_spec import ActionSpec, RobotContract
    from g1stack.train.env.observations import COMMAND_TERM, actor_obs_spec
    from g1stack.train.env.tracking_env import load_clips
    from g1stack.train.ppo.checkpoint import load_checkpoint
    from g1stack.train.ppo.runner import policy_from_checkpoint
    from g1stack.version import __version__

    cfg = _checkpoint_config(path)
    if cfg.env.skill_input and len(cfg.env.motions) > 1:
        raise TeacherError(f"teacher {path}: a skill-input policy (its one-hot has no contract term) cannot teach")
    robot = g1_robot_spec()
    extra = (COMMAND_TERM,) if cfg.env.command_input else ()
    obs = actor_obs_spec(robot.num_joints, robot.num_joints, noise=False, extra_terms=extra,
                         reference=cfg.env.reference_input)  # fmt: skip
    spec = PolicySpec(
        robot=RobotContract.from_robot_spec(robot),
        obs=obs,
        action=ActionSpec.from_robot_spec(robot),
        control_dt=cfg.env.control_dt,
        physics_dt=cfg.env.physics_dt,
        g1stack_version=__version__,
    )
    policy = policy_from_checkpoint(load_checkpoint(path))
    if policy.obs_dim != obs.dim:
        raise TeacherError(f"teacher {path}: its network reads {policy.obs_dim} values, its contract {obs.dim}")
    clips, names = load_clips(cfg.env.motions)
    if cfg.method == "intermimic" and cfg.intermimic.student_reference == "teacher":
        # A distilled student tracked its teachers' rollouts, kept in its run folder: those are its clips.
        from g1stack.train.distill.references import REFERENCES_DIR

        folder = path.parent.parent / REFERENCES_DIR
        clips = [load_motion(folder / f"{name}.npz") if (folder / f"{name}.npz").is_file() else c
                 for c, name in zip(clips, names, strict=True)]  # fmt: skip

    def act(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return policy.act_inference(torch.from_numpy(np.asarray(x, dtype=np.float32))).numpy()

    motions = tuple((name, clip.sha256) for name, clip in zip(names, clips, strict=True))
    return Teacher(path, spec, motions, act)


# -- checks against the student's env -----------------------------------------------------------------------------


def check_teacher(teacher: Teacher, env: Any) -> None:
    """TeacherError unless ``teacher`` drives ``env``'s robot with ``env``'s action layout and rate, and ``env`` can
    compute every term it observes."""
    spec = teacher.spec
    problems = robot_mismatches(spec, env.robot)
    if problems:
        raise TeacherError(f"teacher {teacher.name} was trained for another robot: {problems[0]}")
    if spec.action != env.action_spec:
        field = next(
            f.name for f in dataclasses.fields(spec.action)
            if f.compare and getattr(spec.action, f.name) != getattr(env.action_spec, f.name)
        )  # fmt: skip
        raise TeacherError(
            f"teacher {teacher.name} has another action layout than the student (action.{field} differs): its "
            "actions would mean other joint targets"
        )
    for label in ("control_dt", "physics_dt"):
        if not np.isclose(getattr(spec, label), getattr(env.cfg, label), rtol=1e-9, atol=0.0):
            raise TeacherError(
                f"teacher {teacher.name}: {label} {getattr(spec, label)} s, the student's env runs at "
                f"{getattr(env.cfg, label)} s"
            )
    problems = obs_term_mismatches(
        spec.obs, spec.robot.num_joints, spec.action.num_actions, available_inputs=env.inputs.provided()
    )
    if problems:
        raise TeacherError(f"teacher {teacher.name} observes something the env cannot provide: {problems[0]}")


# -- the teachers acting on a batched env -------------------------------------------------------------------------


class TeacherSet:
    """The teachers of one student env: per env the teacher of its clip, observing through its own contract.

    Call :meth:`reset` after ``env.reset`` and :meth:`observe` after every ``env.step`` (with the step's done mask);
    :meth:`actions` then gives the teachers' actions for the env's current state. Shape: (N, A).

    ``mocap``: when the env tracks the teachers' rollouts instead of the mocap (``references.py``), the mocap clips
    in the env's clip order (a ``ReferenceMotions`` of the same tick counts): the teachers are matched to these and
    observe their reference from them, at the env's own ticks, as they were trained to.
    """

    def __init__(self, teachers: Sequence[Teacher], env: Any, *, mocap: Any = None) -> None:
        if not teachers:
            raise TeacherError("distillation needs at least one teacher (--teachers)")
        for teacher in teachers:
            check_teacher(teacher, env)
        by_hash: dict[str, int] = {}
        for k, teacher in enumerate(teachers):
            for clip_id, digest in teacher.motions:
                if digest in by_hash:
                    other = teachers[by_hash[digest]].name
                    raise TeacherError(f"clip {clip_id} has two teachers: {other} and {teacher.name}")
                by_hash[digest] = k
        reference = env.reference if mocap is None else mocap
        if mocap is not None and not np.array_equal(mocap.num_ticks, env.reference.num_ticks):
            raise TeacherError(
                f"the mocap clips have {mocap.num_ticks.tolist()} ticks, the env's references "
                f"{env.reference.num_ticks.tolist()}: the teachers' rollouts must be as long as their clips"
            )
        self.mocap = mocap
        """The teachers' own references when the env tracks other clips, else None."""
        clip_teacher = []
        for info in reference.clips:
            if info.sha256 not in by_hash:
                names = ", ".join(t.name for t in teachers)
                raise TeacherError(f"clip {info.name} of env.motions has no teacher (teachers: {names})")
            clip_teacher.append(by_hash[info.sha256])
        used = set(clip_teacher)
        for k, teacher in enumerate(teachers):
            if k not in used:
                clips = ", ".join(c for c, _ in teacher.motions)
                raise TeacherError(f"teacher {teacher.name} tracks {clips}, which is not among env.motions")
        self.teachers = tuple(teachers)
        self.clip_teacher = np.asarray(clip_teacher, dtype=np.int64)
        """Teacher index of each of the env's clips. Shape: (K,)."""
        n = env.num_envs
        self._builders = [ObsBuilder(t.spec.obs, TermContext.from_policy(t.spec), n) for t in teachers]
        self._actions = np.zeros((n, env.num_actions), dtype=np.float32)
        self.obs: list[np.ndarray] = [np.zeros((n, t.spec.obs.dim), dtype=np.float32) for t in teachers]
        """Each teacher's observation of every env's current state (noise-free). Shapes: (N, obs.dim)."""

    def reset(self, env: Any) -> None:
        """Every env was just reset: forget all histories and observe the first states."""
        for builder in self._builders:
            builder.reset()
        self._observe(env)

    def observe(self, env: Any, done: np.ndarray) -> None:
        """After a step: envs ``done`` (bool, (N,)) were auto-reset; observe everyone's current state."""
        if np.any(done):
            for builder in self._builders:
                builder.reset(np.flatnonzero(done))
        self._observe(env)

    def _inputs(self, env: Any) -> Any:
        """The env's ObsInputs, with the mocap's reference rows in place of the env's when ``mocap`` is set."""
        if self.mocap is None:
            return env.inputs
        from g1stack.train.env.observations import OBS_ANCHOR_BODY

        ref = self.mocap.state(env.clip_ids, env.ticks)
        anchor = self.mocap.body_names.index(OBS_ANCHOR_BODY)
        return dataclasses.replace(
            env.inputs,
            motion_joint_pos=ref.joint_pos,
            motion_joint_vel=ref.joint_vel,
            motion_anchor_quat_w=ref.body_quat[:, anchor],
        )

    def _observe(self, env: Any) -> None:
        owner = self.clip_teacher[env.clip_ids]
        inputs = self._inputs(env)
        for k, (teacher, builder) in enumerate(zip(self.teachers, self._builders, strict=True)):
            obs = builder.compute(inputs)  # every env, so each history stays continuous
            np.copyto(self.obs[k], obs)
            rows = np.flatnonzero(owner == k)
            if rows.size:
                self._actions[rows] = teacher.act(self.obs[k][rows])

    def actions(self) -> np.ndarray:
        """The teachers' (deterministic) actions for the current state, each env's from its clip's teacher.
        Shape: (N, A) float32 (the set's buffer; overwritten by the next observe)."""
        return self._actions
