"""Procedurally generated G1 motions, so every command and test has a clip without any download.

Each generator writes joint angles and the pelvis pose on a 50 fps grid; velocities then come from finite
differences and every body from forward kinematics (``clip_from_positions`` + ``MotionKinematics.fill_bodies``),
exactly the pipeline an imported CSV goes through. Motions start and end in the default pose, at rest, and every
profile is a quintic "smootherstep" or a sine under such an envelope, so positions, velocities and accelerations are
continuous. All joints stay within the soft limits (checked by the tests).

- ``stand``: the default pose held, the soles on the floor.
- ``squat``: the pelvis lowers by ``depth`` and rises again, feet flat and fixed on the floor (leg inverse
  kinematics on the sim model), the pelvis moved fore/aft so the centre of mass stays where it is when standing
  (above the feet), arms raised forward as counterweight.
- ``arm_wave``: the right arm rises sideways and waves (elbow), legs still.
- ``step_in_place``: the weight shifts over one foot while the other lifts (kept flat), then the other side.

The foot constraint: both ``*_ankle_roll_link`` bodies keep their default-pose orientation (flat) and their
default position, except the swing foot's height. The default pose has its lowest collision point at z = 0, so the
soles stay on the floor.

pure numpy + mujoco.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from g1stack.contract.motion import MotionClip, clip_from_positions, quat_log, save_motion
from g1stack.contract.rotations import quat_conjugate, quat_from_axis_angle, quat_mul
from g1stack.sim.g1_model import standing_pose
from g1stack.train.motion.fk import MotionKinematics

GENERATOR_VERSION = 1
"""Bumped whenever a generator changes its output; the library regenerates cached clips of another version."""

FPS = 50.0
"""Frame rate of every generated motion, Hz (the 50 Hz policy rate)."""

FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
"""The bodies whose pose the leg inverse kinematics holds."""

_LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")


def smootherstep(u: np.ndarray) -> np.ndarray:
    """0 → 1 with zero first and second derivatives at both ends: 6u⁵ − 15u⁴ + 10u³ on u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def _window(t: np.ndarray, start: float, stop: float, ramp: float) -> np.ndarray:
    """1 on [start + ramp, stop − ramp], 0 outside [start, stop], smootherstep ramps between."""
    return smootherstep((t - start) / ramp) * smootherstep((stop - t) / ramp)


def source_text(name: str) -> str:
    """The ``source`` string of a generated clip (the library compares it to decide whether to regenerate)."""
    return f"g1stack generated motion {name!r} (g1stack.train.motion.generate v{GENERATOR_VERSION})"


class _Poser:
    """Builds qpos sequences on the sim G1: default pose, joint edits, and leg IK holding the feet."""

    def __init__(self, kin: MotionKinematics) -> None:
        self.kin = kin
        self.model, self.data = kin.model, mujoco.MjData(kin.model)
        self.robot = kin.robot
        self.idx = kin.idx
        self.qpos0, _ = standing_pose(self.model, self.robot)
        self.root = self.idx.root_qpos_adr
        self.feet = [self.model.body(n).id for n in FEET]
        self.leg_dofs: list[np.ndarray] = []
        self.leg_qpos: list[np.ndarray] = []
        for side in ("left", "right"):
            cols = [self.robot.joint_index(f"{side}_{j}_joint") for j in _LEG_JOINTS]
            self.leg_dofs.append(self.idx.qvel_adr[cols])
            self.leg_qpos.append(self.idx.qpos_adr[cols])
        self._forward(self.qpos0)
        self.foot_pos0 = self.data.xpos[self.feet].copy()
        self.foot_quat0 = self.data.xquat[self.feet].copy()
        self.com0 = self.data.subtree_com[self.idx_root_body].copy()

    @property
    def idx_root_body(self) -> int:
        return int(self.model.body_rootid[self.feet[0]])  # the pelvis: root of the robot's kinematic tree

    def _forward(self, qpos: np.ndarray) -> None:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # subtree COM and cdof, which mj_jacBody needs

    def joint(self, name: str) -> int:
        """qpos address of joint ``name``."""
        return int(self.idx.qpos_adr[self.robot.joint_index(name)])

    def solve_feet(self, qpos: np.ndarray, foot_pos: np.ndarray, foot_quat: np.ndarray) -> np.ndarray:
        """qpos with both legs' 6 joints solved so the feet reach ``foot_pos`` (2, 3) / ``foot_quat`` (2, 4).

        Damped Gauss-Newton on the exact 6×6 Jacobian of each leg; raises RuntimeError if it does not converge
        (a target out of reach).
        """
        q = qpos.copy()
        jacp, jacr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        for _ in range(50):
            self._forward(q)
            worst = 0.0
            for leg, body in enumerate(self.feet):
                e_pos = foot_pos[leg] - self.data.xpos[body]
                e_rot = quat_log(quat_mul(foot_quat[leg], quat_conjugate(self.data.xquat[body])))  # world frame
                worst = max(worst, float(np.abs(e_pos).max()), float(np.abs(e_rot).max()))
                mujoco.mj_jacBody(self.model, self.data, jacp, jacr, body)
                jac = np.vstack([jacp[:, self.leg_dofs[leg]], jacr[:, self.leg_dofs[leg]]])
                err = np.concatenate([e_pos, e_rot])
                step = np.linalg.solve(jac.T @ jac + 1e-9 * np.eye(6), jac.T @ err)
                q[self.leg_qpos[leg]] += step
            if worst < 1e-11:
                return q
        raise RuntimeError(f"leg inverse kinematics did not converge (error {worst:.2e}): feet target out of reach")

    def com(self, qpos: np.ndarray) -> np.ndarray:
        """Whole-robot centre of mass, m, world. Shape: (3,)."""
        self._forward(qpos)
        return self.data.subtree_com[self.idx_root_body].copy()

    def clip(self, name: str, qpos: np.ndarray) -> MotionClip:
        """A clip from qpos rows (T, nq): finite-difference velocities, every body from FK."""
        a = self.root
        clip = clip_from_positions(
            FPS,
            self.robot.joint_names,
            qpos[:, self.idx.qpos_adr],
            qpos[:, a : a + 3],
            qpos[:, a + 3 : a + 7],
            source=source_text(name),
        )
        return self.kin.fill_bodies(clip)


def _times(duration_s: float) -> np.ndarray:
    return np.arange(round(duration_s * FPS) + 1) / FPS


def stand(kin: MotionKinematics, duration_s: float = 3.0) -> MotionClip:
    """The default pose held still for ``duration_s`` (the soles on the floor)."""
    poser = _Poser(kin)
    qpos = np.tile(poser.qpos0, (len(_times(duration_s)), 1))
    return poser.clip("stand", qpos)


def squat(kin: MotionKinematics, depth: float = 0.18, duration_s: float = 4.0) -> MotionClip:
    """One squat: 0.5 s still, down by ``depth`` m and up again with a (1 − cos) profile, 0.5 s still.

    Feet flat and fixed (leg IK); the pelvis pitches forward up to 0.25 rad at the bottom and moves fore/aft so the
    centre of mass keeps its standing x (above the feet); the arms rise forward (shoulder pitch −0.7 rad).
    """
    poser = _Poser(kin)
    t = _times(duration_s)
    phase = np.clip((t - 0.5) / (duration_s - 1.0), 0.0, 1.0)
    down = 0.5 * (1.0 - np.cos(2.0 * np.pi * phase))  # 0 → 1 → 0, zero velocity at both ends
    a = poser.root
    pitch_axis = np.array([0.0, 1.0, 0.0])
    shoulders = [poser.joint(f"{s}_shoulder_pitch_joint") for s in ("left", "right")]
    elbows = [poser.joint(f"{s}_elbow_joint") for s in ("left", "right")]
    rows = []
    x = 0.0
    for s in down:
        q = poser.qpos0.copy()
        q[a + 2] -= depth * s
        q[a + 3 : a + 7] = quat_from_axis_angle(pitch_axis, np.array(0.25 * s))  # lean forward
        for j in shoulders:
            q[j] += -0.9 * s  # arms forward: counterweight for the hips moving back
        for j in elbows:
            q[j] += -0.3 * s

        def com_offset(x_pelvis: float, q: np.ndarray = q) -> tuple[float, np.ndarray]:
            q[a] = x_pelvis
            solved = poser.solve_feet(q, poser.foot_pos0, poser.foot_quat0)
            return float(poser.com(solved)[0] - poser.com0[0]), solved

        # secant on the pelvis x: the COM's x must stay at its standing value (a few iterations, warm-started)
        x0, x1 = x, x - 0.01
        f0, solved = com_offset(x0)
        for _ in range(20):
            if abs(f0) < 1e-7:
                break
            f1, solved = com_offset(x1)
            if abs(f1 - f0) < 1e-15:
                break
            x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        x = x0
        rows.append(solved)
    return poser.clip("squat", np.array(rows))


def arm_wave(kin: MotionKinematics, duration_s: float = 4.0, waves: int = 3) -> MotionClip:
    """The right arm rises sideways (0.8 s), waves ``waves`` times with the elbow (±0.4 rad), and comes down;
    0.25 s still at both ends."""
    poser = _Poser(kin)
    t = _times(duration_s)
    hold, raise_s = 0.25, 0.8
    up = _window(t, hold, duration_s - hold, raise_s)
    wave_start, wave_stop = hold + raise_s, duration_s - hold - raise_s
    freq = waves / (wave_stop - wave_start)
    wave = 0.4 * np.sin(2.0 * np.pi * freq * (t - wave_start)) * _window(t, wave_start, wave_stop, 0.3)
    target = {  # right arm out sideways, upper arm level, forearm up (joint values, rad)
        "right_shoulder_pitch_joint": 0.0,
        "right_shoulder_roll_joint": -1.4,
        "right_shoulder_yaw_joint": -1.6,
        "right_elbow_joint": 0.0,
    }
    qpos = np.tile(poser.qpos0, (len(t), 1))
    for name, value in target.items():
        j = poser.joint(name)
        qpos[:, j] = poser.qpos0[j] + (value - poser.qpos0[j]) * up
    qpos[:, poser.joint("right_elbow_joint")] += wave
    return poser.clip("arm_wave", qpos)


def step_in_place(
    kin: MotionKinematics, duration_s: float = 4.0, cycles: int = 2, lift: float = 0.06, sway: float = 0.07
) -> MotionClip:
    """Stepping in place: ``cycles`` × (shift over the left foot, lift the right ``lift`` m; then mirrored).

    The pelvis sways ``sway`` m towards the stance foot and lowers 3 cm while stepping; the swing foot rises
    vertically, kept flat, and lands where it started. 0.5 s still at both ends.
    """
    poser = _Poser(kin)
    t = _times(duration_s)
    start, stop = 0.5, duration_s - 0.5
    phase = 2.0 * np.pi * cycles * np.clip((t - start) / (stop - start), 0.0, 1.0)
    envelope = _window(t, start, stop, 0.5)
    lateral = np.sin(phase) * envelope  # > 0: weight over the left foot (+y)
    a = poser.root
    rows = []
    for k in range(len(t)):
        q = poser.qpos0.copy()
        q[a + 1] = sway * lateral[k]
        q[a + 2] -= 0.03 * envelope[k]
        feet = poser.foot_pos0.copy()
        feet[1, 2] += lift * max(0.0, lateral[k]) ** 3  # right foot up while the weight is on the left
        feet[0, 2] += lift * max(0.0, -lateral[k]) ** 3
        rows.append(poser.solve_feet(q, feet, poser.foot_quat0))
    return poser.clip("step_in_place", np.array(rows))


@dataclass(frozen=True)
class Generator:
    """One bundled motion: its name, a one-line description and the function that makes it."""

    name: str
    description: str
    make: Callable[[MotionKinematics], MotionClip]


GENERATORS: dict[str, Generator] = {
    g.name: g
    for g in (
        Generator("stand", "default pose held still, 3 s", stand),
        Generator("squat", "one 18 cm squat, feet flat, centre of mass kept over the feet, 4 s", squat),
        Generator("arm_wave", "right arm rises sideways and waves three times, 4 s", arm_wave),
        Generator("step_in_place", "weight shifts and alternating 6 cm foot lifts, two cycles, 4 s", step_in_place),
    )
}
"""The bundled motions by name."""


def generate(name: str, kin: MotionKinematics | None = None) -> MotionClip:
    """The generated motion ``name`` (KeyError listing the names for an unknown one)."""
    if name not in GENERATORS:
        raise KeyError(f"no generated motion {name!r}; known: {', '.join(GENERATORS)}")
    return GENERATORS[name].make(kin if kin is not None else MotionKinematics())


def generate_all(folder: str | os.PathLike[str], kin: MotionKinematics | None = None) -> list[Path]:
    """(Re)generate every bundled motion into ``folder`` as ``<name>.npz``; returns the paths."""
    kin = kin if kin is not None else MotionKinematics()
    return [save_motion(generate(name, kin), Path(folder) / f"{name}.npz") for name in GENERATORS]
