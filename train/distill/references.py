"""The student's references: the teachers' simulated states, not the mocap (the notes: "define the references in
s^(S) to use the teacher policy s^(T)").

Before training, each teacher tracks each of its clips once from frame 0 in a single, nominal env (no domain
randomisation, no observation or reset noise) for the clip's length at the control rate; the states it reaches
become a clip of their own (root and joints from qpos/qvel, every body of the mocap clip by forward kinematics)
with the mocap clip's name and tick count. The student's env tracks these clips; the teachers keep observing the
mocap (``TeacherSet(mocap=…)``), as they were trained to. A teacher that falls (an early termination) on its clip is
refused: it has no states to give. The clips are written to ``<run>/teacher_references/<clip>.npz`` and read back
from there on resume and export, so the student's references never change under it; the exported student tracks
(and ships) its teacher's clip.

How far this goes: one deterministic teacher rollout per clip stands for "the teachers' simulated states". InterMimic
re-simulates the teachers alongside the student, so its references follow the teacher's state on every episode
(randomised physics included); here they are that one nominal rollout.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from g1stack.contract.motion import MotionClip, load_motion, save_motion
from g1stack.contract.rotations import quat_apply
from g1stack.train.distill.teachers import Teacher, TeacherError, TeacherSet

REFERENCES_DIR = "teacher_references"
"""Sub-folder of a run folder holding the student's reference clips (the teachers' rollouts)."""


def teacher_rollout(teacher: Teacher, clip: MotionClip, name: str, env_cfg) -> MotionClip:
    """The states ``teacher`` reaches tracking ``clip`` from its first frame, as a clip at the control rate.

    ``env_cfg``: the student's TrackingEnvConfig (its rates and reward settings; one env, no randomisation, no
    noise, starting at frame 0 here). TeacherError when the teacher terminates before the clip's last row.
    """
    from g1stack.train.env.randomization import dr_preset
    from g1stack.train.env.tracking_env import TrackingEnv
    from g1stack.train.motion.fk import MotionKinematics

    cfg = dataclasses.replace(
        env_cfg,
        num_envs=1,
        num_threads=1,
        start_mode="start",
        reset_noise=None,
        randomization=dr_preset("none"),
        max_episode_s=clip.duration_s + env_cfg.hold_after_end_s + 1.0,
    )
    env = TrackingEnv(cfg, clips=[clip], clip_names=[name])
    try:
        teachers = TeacherSet([teacher], env)
        env.reset(seed=env_cfg.seed)
        teachers.reset(env)
        ticks = int(env.reference.num_ticks[0])
        qpos = np.empty((ticks, env.base_model.nq))
        qvel = np.empty((ticks, env.base_model.nv))
        qpos[0], qvel[0] = env.physics.get_qpos()[0], env.physics.get_qvel()[0]
        for k in range(1, ticks):
            result = env.step(teachers.actions())
            if result.terminated[0] or result.truncated[0]:
                raise TeacherError(
                    f"teacher {teacher.name} falls on its clip {name} at {k * cfg.control_dt:.2f} s (an early "
                    "termination): its simulated states cannot be the student's reference"
                )
            qpos[k], qvel[k] = env.physics.get_qpos()[0], env.physics.get_qvel()[0]
            teachers.observe(env, result.terminated | result.truncated)
        idx = env.idx
    finally:
        env.close()
    r, v = idx.root_qpos_adr, idx.root_qvel_adr
    root_quat = qpos[:, r + 3 : r + 7] / np.linalg.norm(qpos[:, r + 3 : r + 7], axis=1, keepdims=True)
    rollout = MotionClip(
        fps=1.0 / cfg.control_dt,
        joint_names=tuple(env.robot.joint_names),
        joint_pos=qpos[:, idx.qpos_adr],
        joint_vel=qvel[:, idx.qvel_adr],
        root_pos=qpos[:, r : r + 3],
        root_quat=root_quat,
        root_lin_vel=qvel[:, v : v + 3],
        root_ang_vel=quat_apply(root_quat, qvel[:, v + 3 : v + 6]),  # qvel: pelvis frame → world
        source=f"g1stack teacher rollout: {teacher.name} tracking {name} (sha256 {clip.sha256}) from frame 0, "
        "nominal model, no noise",
    )
    return MotionKinematics().fill_bodies(rollout, clip.body_names)


def student_references(
    teachers: Sequence[Teacher],
    clips: Sequence[MotionClip],
    names: Sequence[str],
    env_cfg,
    folder: str | os.PathLike[str] | None = None,
) -> list[MotionClip]:
    """One teacher rollout per clip (its teacher found by the clip's content hash), read from ``folder`` when it
    holds them already, else computed and written there (``folder`` None: computed, not written)."""
    by_hash = {digest: t for t in teachers for _, digest in t.motions}
    out = []
    for clip, name in zip(clips, names, strict=True):
        path = None if folder is None else Path(folder) / f"{name}.npz"
        if path is not None and path.is_file():
            out.append(load_motion(path))
            continue
        teacher = by_hash.get(clip.sha256)
        if teacher is None:
            raise TeacherError(f"clip {name} of env.motions has no teacher (teachers: {[t.name for t in teachers]})")
        rollout = teacher_rollout(teacher, clip, name, env_cfg)
        if path is not None:
            save_motion(rollout, path, anchor_body=None)
        out.append(rollout)
    return out
