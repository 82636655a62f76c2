"""Reference motions for the batched env: clips resampled to the control rate, looked up per env by integer tick.

Each clip is resampled once, at construction, to the policy period (``contract.motion.resample``: positions lerped,
orientations slerped, stored velocities interpolated), exactly the rows the deploy runtime reads: tick k of an
episode reads row k, and once k passes the last row the last row is held (deploy's ``motion_finished``). Bodies are
looked up BY NAME in each clip, never by index, so clips from stacks with other body orders mix safely.

All clips are packed into one table (rows of clip c start at ``offsets[c]``), so a lookup for N envs is one fancy
index per field, no loop over envs or clips. The whole-body centre of mass, which clips do not store, is computed
once per row by forward kinematics on the env's model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from g1stack.contract.motion import MotionClip, MotionError, resample
from g1stack.contract.rotations import quat_apply_inverse
from g1stack.train.env.rewards import TrackingState


@dataclass(frozen=True)
class ClipInfo:
    """One clip of the library, after resampling."""

    name: str
    """Clip id (file stem), e.g. ``"arm_wave"``."""
    sha256: str
    """Content hash of the source clip (``MotionClip.sha256``)."""
    num_ticks: int
    """Rows at the control rate: ⌊(T − 1)·fps_ctrl / fps⌋ + 1."""
    duration_s: float
    """Time of the last row, s."""
    weight: float
    """Sampling weight (relative)."""


class ReferenceMotions:
    """K clips at the control rate, packed for batched lookup.

    Args:
        clips: the motions (any joint and body order; matched by name).
        names: one id per clip.
        joint_names: the robot's joint order (canonical); every clip must have these joints.
        body_names: the tracked bodies, in the order the rewards index them; every clip must have them.
        control_dt: policy period, s.
        model, data: the G1 model (for the centre of mass per row) and a scratch MjData.
        root_qpos_adr, joint_qpos_adr: where the root and the joints sit in qpos.
        weights: sampling weight per clip (default: all 1).
    """

    def __init__(
        self,
        clips: Sequence[MotionClip],
        names: Sequence[str],
        joint_names: Sequence[str],
        body_names: Sequence[str],
        control_dt: float,
        model: mujoco.MjModel,
        root_qpos_adr: int,
        joint_qpos_adr: np.ndarray,
        weights: Sequence[float] | None = None,
    ) -> None:
        if not clips:
            raise MotionError("", "the env needs at least one reference motion")
        if len(names) != len(clips):
            raise ValueError(f"{len(clips)} clips but {len(names)} names")
        weights = [1.0] * len(clips) if weights is None else [float(w) for w in weights]
        if len(weights) != len(clips) or any(not np.isfinite(w) or w < 0.0 for w in weights) or sum(weights) <= 0:
            raise ValueError(
                f"clip weights must be {len(clips)} finite numbers >= 0 with a positive sum, got {weights}"
            )
        fps = 1.0 / control_dt
        fields: dict[str, list[np.ndarray]] = {k: [] for k in _FIELDS}
        infos: list[ClipInfo] = []
        for clip, name, weight in zip(clips, names, weights, strict=True):
            source = clip
            if not np.isclose(clip.fps, fps, rtol=0.0, atol=1e-9):
                clip = resample(clip, fps, velocities="interpolate")
            clip = clip.with_joint_order(joint_names).with_body_order(body_names)
            fields["joint_pos"].append(clip.joint_pos)
            fields["joint_vel"].append(clip.joint_vel)
            fields["root_pos"].append(clip.root_pos)
            fields["root_quat"].append(clip.root_quat)
            fields["root_lin_vel"].append(clip.root_lin_vel)
            fields["root_ang_vel"].append(clip.root_ang_vel)
            fields["body_pos"].append(clip.body_pos_w)
            fields["body_quat"].append(clip.body_quat_w)
            fields["body_lin_vel"].append(clip.body_lin_vel_w)
            fields["body_ang_vel"].append(clip.body_ang_vel_w)
            fields["com_pos"].append(_centre_of_mass(clip, model, root_qpos_adr, joint_qpos_adr))
            infos.append(ClipInfo(name, source.sha256, clip.num_frames, clip.duration_s, weight))
        self.clips: tuple[ClipInfo, ...] = tuple(infos)
        self.joint_names = tuple(joint_names)
        self.body_names = tuple(body_names)
        self.control_dt = float(control_dt)
        self._table = {k: np.ascontiguousarray(np.concatenate(v, axis=0)) for k, v in fields.items()}
        ticks = np.array([c.num_ticks for c in infos], dtype=np.int64)
        self.num_ticks = ticks
        """Rows per clip. Shape: (K,)."""
        self.offsets = np.concatenate([[0], np.cumsum(ticks)[:-1]]).astype(np.int64)
        """First row of each clip in the packed table. Shape: (K,)."""
        self.weights = np.array(weights) / sum(weights)
        """Normalised sampling weights. Shape: (K,)."""

    @property
    def num_clips(self) -> int:
        return len(self.clips)

    def rows(self, clip_ids: np.ndarray, ticks: np.ndarray) -> np.ndarray:
        """Packed-table rows for (clip, tick) pairs, the tick held at the clip's last row. Shape: (N,)."""
        last = self.num_ticks[clip_ids] - 1
        return self.offsets[clip_ids] + np.minimum(ticks, last)

    def state(self, clip_ids: np.ndarray, ticks: np.ndarray) -> TrackingState:
        """The reference at tick ``ticks`` of clips ``clip_ids`` (new arrays). Shapes: (N,) → TrackingState of N."""
        r = self.rows(clip_ids, ticks)
        t = self._table
        return TrackingState(
            joint_pos=t["joint_pos"][r],
            joint_vel=t["joint_vel"][r],
            root_pos=t["root_pos"][r],
            root_quat=t["root_quat"][r],
            root_ang_vel=t["root_ang_vel"][r],
            body_pos=t["body_pos"][r],
            body_quat=t["body_quat"][r],
            body_lin_vel=t["body_lin_vel"][r],
            body_ang_vel=t["body_ang_vel"][r],
            com_pos=t["com_pos"][r],
        )

    def root_lin_vel(self, clip_ids: np.ndarray, ticks: np.ndarray) -> np.ndarray:
        """Reference root linear velocity, m/s, world. Shape: (N, 3)."""
        return self._table["root_lin_vel"][self.rows(clip_ids, ticks)]

    def qpos_qvel(
        self,
        clip_ids: np.ndarray,
        ticks: np.ndarray,
        nq: int,
        nv: int,
        root_qpos_adr: int,
        root_qvel_adr: int,
        joint_qpos_adr: np.ndarray,
        joint_qvel_adr: np.ndarray,
        qpos0: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo (qpos, qvel) of the reference (reference state initialisation). Shapes: (N, nq), (N, nv).

        qvel's root angular velocity is in the PELVIS frame (MuJoCo's free joint), the clip's is world.
        """
        r = self.rows(clip_ids, ticks)
        t = self._table
        n = r.shape[0]
        qpos = np.tile(qpos0, (n, 1))
        qpos[:, root_qpos_adr : root_qpos_adr + 3] = t["root_pos"][r]
        qpos[:, root_qpos_adr + 3 : root_qpos_adr + 7] = t["root_quat"][r]
        qpos[:, joint_qpos_adr] = t["joint_pos"][r]
        qvel = np.zeros((n, nv))
        qvel[:, root_qvel_adr : root_qvel_adr + 3] = t["root_lin_vel"][r]
        qvel[:, root_qvel_adr + 3 : root_qvel_adr + 6] = quat_apply_inverse(t["root_quat"][r], t["root_ang_vel"][r])
        qvel[:, joint_qvel_adr] = t["joint_vel"][r]
        return qpos, qvel


_FIELDS = (
    "joint_pos",
    "joint_vel",
    "root_pos",
    "root_quat",
    "root_lin_vel",
    "root_ang_vel",
    "body_pos",
    "body_quat",
    "body_lin_vel",
    "body_ang_vel",
    "com_pos",
)


def _centre_of_mass(
    clip: MotionClip, model: mujoco.MjModel, root_qpos_adr: int, joint_qpos_adr: np.ndarray
) -> np.ndarray:
    """Whole-robot centre of mass per frame (the root body's subtree COM), m, world. Shape: (T, 3).

    ``clip`` must already be in the model's (canonical) joint order. Runs once per clip at env construction.
    """
    data = mujoco.MjData(model)
    root_body = int(model.jnt_bodyid[np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0]])
    out = np.empty((clip.num_frames, 3))
    for k in range(clip.num_frames):
        data.qpos[:] = model.qpos0
        data.qpos[root_qpos_adr : root_qpos_adr + 3] = clip.root_pos[k]
        data.qpos[root_qpos_adr + 3 : root_qpos_adr + 7] = clip.root_quat[k]
        data.qpos[joint_qpos_adr] = clip.joint_pos[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        out[k] = data.subtree_com[root_body]
    return out
