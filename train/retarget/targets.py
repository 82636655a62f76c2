"""From a source motion to per-frame IK targets of the G1 bodies: scale, floor, orientations, stance pins.

1. **Scale** ``s`` = G1 leg length (the ``robot_leg`` chain in the zero pose) / source leg length (mean of the
   ``leg`` chains' lengths, median over frames). The motion is scaled about the floor point under the world origin,
   so travel, root height and foot speed all scale by ``s``; a body's ``scale`` multiplies its offset from the root,
   and its ``offset_m`` (root heading frame) is added.
2. **Floor** of the source: the height at which the scaled stance ankle sits at the G1's resting ankle height
   (``robot_foot_z``, ankle frame above the flat sole): ``floor = median(stance ankle z) − robot_foot_z / s``.
3. **Stance** (:func:`~g1stack.train.retarget.ground.detect_stance`) on the source keypoints, then the stance foot
   targets are pinned (one xy and one yaw per stance run, z = ``robot_foot_z``) and their weights multiplied by
   ``stance.weight_scale``; swing foot targets are kept at or above ``robot_foot_z`` (no penetration) and their
   orientation weights multiplied by ``stance.swing_orientation_scale``.
4. Orientation weights are scaled by each frame's :meth:`~g1stack.train.retarget.mapping.AxisFrame.rotations`
   confidence (sin² of the angle between the two source directions).

pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g1stack.contract.errors import SpecError
from g1stack.train.retarget.ground import detect_stance, pin_stance, yaw_matrix, yaw_of
from g1stack.train.retarget.mapping import RetargetMap
from g1stack.train.retarget.source import SourceMotion


@dataclass(frozen=True, eq=False)
class RobotGeometry:
    """The G1 numbers the targets need (measured on the model by :meth:`RetargetIK.geometry`)."""

    leg_length_m: float
    """Length of the ``robot_leg`` chain in the zero pose (sum of the segment lengths), m."""
    foot_z_m: float
    """Height of each foot body's frame above its lowest sole point with the foot flat, m. Shape: scalar (mean)."""


@dataclass(frozen=True, eq=False)
class RetargetTargets:
    """Per-frame targets of the mapped G1 bodies, in the map's body order. T frames at ``fps``, B bodies, F feet."""

    fps: float
    body_names: tuple[str, ...]
    pos: np.ndarray
    """Target positions, m, world. Shape: (T, B, 3)."""
    rot: np.ndarray
    """Target rotations (columns: body axes in world), identity where the body has no orientation target.
    Shape: (T, B, 3, 3)."""
    position_weight: np.ndarray
    """Position cost per frame (stance feet raised). Shape: (T, B)."""
    orientation_weight: np.ndarray
    """Orientation cost per frame about the body's x, y, z axes. Shape: (T, B, 3)."""
    stance: np.ndarray
    """Stance mask of each foot. Shape: (T, F) bool."""
    foot_bodies: tuple[str, ...]
    """G1 body of each foot column of ``stance``."""
    scale: float
    """Leg-length ratio s (G1 / source), dimensionless."""
    floor_m: float
    """Source floor height (source metres) that maps to z = 0."""
    source_positions: np.ndarray
    """The source joints at the output rate, scaled into the robot's world (for plots and renders), m.
    Shape: (T, J, 3)."""
    source_joint_names: tuple[str, ...]

    @property
    def num_frames(self) -> int:
        return int(self.pos.shape[0])


def leg_length(source: SourceMotion, chains: tuple[tuple[str, ...], ...]) -> float:
    """Mean over ``chains`` of the median (over frames) chain length, m."""
    lengths = []
    for chain in chains:
        p = source.joints(chain)  # (T, n, 3)
        lengths.append(float(np.median(np.linalg.norm(np.diff(p, axis=1), axis=-1).sum(axis=1))))
    return float(np.mean(lengths))


def build_targets(source: SourceMotion, cfg: RetargetMap, robot: RobotGeometry) -> RetargetTargets:
    """IK targets for ``source`` at ``cfg.fps`` (see the module docstring). SpecError for a joint the source lacks
    or a degenerate skeleton (zero leg length)."""
    cfg.check_source(source.joint_names)
    src_leg = leg_length(source, cfg.leg)
    if not src_leg > 1e-6:
        raise SpecError("leg", f"the source legs {cfg.leg} have zero length: is this a skeleton in metres?")
    s = robot.leg_length_m / src_leg
    # stance on the source rate (speeds are better resolved there), then at the output rate by nearest frame
    feet_kp = np.stack([source.joints(f.keypoints) for f in cfg.feet], axis=1) if cfg.feet else None
    stance_src = detect_stance(feet_kp, source.fps, cfg.stance) if feet_kp is not None else None

    out = source.resample(cfg.fps)
    t = out.num_frames
    times = np.arange(t) / cfg.fps
    nearest = np.minimum(np.round(times * source.fps).astype(np.int64), source.num_frames - 1)
    num_feet = len(cfg.feet)
    stance = stance_src[nearest] if stance_src is not None else np.zeros((t, 0), dtype=bool)

    # floor: the scaled stance ankle sits at the robot's resting foot height
    if num_feet:
        ankle_z = np.stack([source.joint(f.keypoints[0])[:, 2] for f in cfg.feet], axis=1)  # (T_src, F)
        on = ankle_z[stance_src] if stance_src is not None and stance_src.any() else ankle_z.reshape(-1)
        stance_ankle = (
            float(np.median(on)) if stance_src is not None and stance_src.any() else float(np.percentile(on, 5.0))
        )
        floor = stance_ankle - robot.foot_z_m / s
    else:
        floor = float(source.positions[..., 2].min())

    def world(p: np.ndarray) -> np.ndarray:
        q = p * s
        q[..., 2] -= floor * s
        return q

    root_src = out.joint(cfg.root)
    root_w = world(root_src.copy())
    names = tuple(b.body for b in cfg.bodies)
    b_count = len(names)
    pos = np.empty((t, b_count, 3))
    rot = np.tile(np.eye(3), (t, b_count, 1, 1))
    pw = np.empty((t, b_count))
    ow = np.empty((t, b_count, 3))
    cache = {n: out.joint(n) for n in cfg.source_joints()}
    for i, b in enumerate(cfg.bodies):
        p = np.mean([cache[j] for j in b.source], axis=0)  # (T, 3) source m
        pos[:, i] = root_w + b.scale * s * (p - root_src)
        confidence = np.ones(t)
        if b.orientation is not None:
            rot[:, i], confidence = b.orientation.rotations(cache)
        pw[:, i] = b.position_weight
        ow[:, i] = b.orientation_weight
        if b.orientation is not None:
            ow[:, i] *= confidence[:, None]

    # constant offsets in the root's heading frame (yaw of the root body's orientation target)
    root_i = next((i for i, b in enumerate(cfg.bodies) if b.source == (cfg.root,) and b.orientation is not None), None)
    heading = yaw_matrix(yaw_of(rot[:, root_i])) if root_i is not None else np.tile(np.eye(3), (t, 1, 1))
    for i, b in enumerate(cfg.bodies):
        if any(b.offset_m):
            pos[:, i] += heading @ np.asarray(b.offset_m)

    # feet: pins in stance, never below the resting height in swing
    if num_feet:
        fi = [names.index(f.body) for f in cfg.feet]
        foot_pos = pos[:, fi]
        foot_pos[..., 2] = np.maximum(foot_pos[..., 2], robot.foot_z_m)
        foot_yaw = yaw_of(rot[:, fi])
        pinned, yaw = pin_stance(foot_pos, foot_yaw, stance, robot.foot_z_m)
        pos[:, fi] = pinned
        has_orient = np.array([cfg.bodies[i].orientation is not None for i in fi])
        # stance feet flat with the pinned yaw (even without an orientation entry: weight then stays 0)
        flat = yaw_matrix(yaw)
        rot_f = rot[:, fi]
        rot_f[stance] = flat[stance]
        rot[:, fi] = rot_f
        boost = np.where(stance, cfg.stance.weight_scale, 1.0)
        pw[:, fi] *= boost
        ow_boost = np.where(stance, cfg.stance.weight_scale, cfg.stance.swing_orientation_scale)
        ow[:, fi] *= np.where(has_orient[None, :], ow_boost, 1.0)[..., None]

    return RetargetTargets(
        fps=cfg.fps,
        body_names=names,
        pos=pos,
        rot=rot,
        position_weight=pw,
        orientation_weight=ow,
        stance=stance,
        foot_bodies=tuple(f.body for f in cfg.feet),
        scale=s,
        floor_m=floor,
        source_positions=world(out.positions.copy()),
        source_joint_names=out.joint_names,
    )
