"""The retarget from end to end: source motion → targets → IK → smoothing → feet on the floor → MotionClip.

:func:`retarget` runs the steps of :mod:`.targets`, :mod:`.ik` and :mod:`.ground` and returns the clip in the
project's format (joints in canonical order, every model body filled by forward kinematics, velocities by finite
differences at ``cfg.fps``) with what the quality report needs. pure numpy + mujoco + mink.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from g1stack.contract.errors import SpecError
from g1stack.contract.motion import MotionClip, clip_from_positions, quat_normalize
from g1stack.sim.g1_model import lowest_collision_z, robot_collision_geoms
from g1stack.train.motion.fk import MotionKinematics
from g1stack.train.retarget.ground import gaussian_smooth, lowpass_sigma_frames, root_height_correction
from g1stack.train.retarget.ik import IkResult, Progress, RetargetIK, foot_geoms
from g1stack.train.retarget.mapping import RetargetMap
from g1stack.train.retarget.source import MIN_DURATION_S, SourceMotion
from g1stack.train.retarget.targets import RetargetTargets, build_targets

GROUND_SMOOTH_S = 0.04
"""σ of the Gaussian that smooths the per-frame root height correction, s (2 frames at 50 fps)."""


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """A retargeted clip and what produced it."""

    clip: MotionClip
    """The G1 motion (bodies by FK), at ``targets.fps``."""
    qpos: np.ndarray
    """Final MuJoCo configurations (after smoothing and the height correction). Shape: (T, nq)."""
    targets: RetargetTargets
    ik: IkResult
    source: SourceMotion
    """The source motion as given (its own rate)."""
    height_shift_m: np.ndarray
    """Vertical shift applied after IK per frame, m. Shape: (T,)."""
    seconds: float
    """Wall time of the whole retarget (targets, IK, corrections, FK), s."""


def retarget(
    source: SourceMotion,
    cfg: RetargetMap,
    *,
    kin: MotionKinematics | None = None,
    ik: RetargetIK | None = None,
    progress: Progress | None = None,
) -> RetargetResult:
    """Retarget ``source`` onto the G1 with map ``cfg`` (see the module docstring).

    ``kin``: forward kinematics of the output (default: a new 29-DoF G1); ``ik``: a prepared solver for ``cfg`` on the
    same model (reused across clips). Raises SpecError naming the map entry or source joint for a bad map.
    """
    if source.duration_s < MIN_DURATION_S:
        raise SpecError(
            "positions",
            f"{source.source or 'the source'}: the clip lasts {source.duration_s:.3f} s ({source.num_frames} frames at "
            f"{source.fps:g} fps); retargeting needs at least {MIN_DURATION_S} s",
        )
    start = time.perf_counter()
    kin = kin if kin is not None else MotionKinematics()
    ik = ik if ik is not None else RetargetIK(cfg, kin.model, kin.robot)
    cfg.check_source(source.joint_names)
    targets = build_targets(source, cfg, ik.geometry())
    solved = ik.solve(targets, progress=progress)
    qpos = solved.qpos.copy()
    a = ik.idx.root_qpos_adr
    if cfg.lowpass_hz is not None:
        sigma = lowpass_sigma_frames(cfg.lowpass_hz, cfg.fps)
        qpos[:, ik.idx.qpos_adr] = gaussian_smooth(qpos[:, ik.idx.qpos_adr], sigma)  # stays inside the limits
        qpos[:, a : a + 3] = gaussian_smooth(qpos[:, a : a + 3], sigma)
        quat = qpos[:, a + 3 : a + 7].copy()
        quat *= np.where(np.sum(quat * quat[:1], axis=1, keepdims=True) < 0.0, -1.0, 1.0)  # one hemisphere
        qpos[:, a + 3 : a + 7] = quat_normalize(gaussian_smooth(quat, sigma))
    lowest, feet_low = _lowest_points(kin.model, qpos, targets.foot_bodies)
    shift = root_height_correction(
        lowest, feet_low, targets.stance, tolerance_m=cfg.ground_tolerance_m, smooth_frames=GROUND_SMOOTH_S * cfg.fps
    )
    qpos[:, a + 2] += shift
    robot = kin.robot
    clip = clip_from_positions(
        cfg.fps,
        robot.joint_names,
        qpos[:, ik.idx.qpos_adr],
        qpos[:, a : a + 3],
        quat_normalize(qpos[:, a + 3 : a + 7]),
        source=f"{source.source}; retargeted by g1stack (map {cfg.name!r}, scale {targets.scale:.4f})",
    )
    clip = kin.fill_bodies(clip)
    return RetargetResult(clip, qpos, targets, solved, source, shift, time.perf_counter() - start)


def _lowest_points(model: mujoco.MjModel, qpos: np.ndarray, feet: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Lowest z of the robot's collision geoms (T,) and of each foot's soles (T, F) per frame, m."""
    data = mujoco.MjData(model)
    all_geoms = robot_collision_geoms(model)
    foot_sets = [foot_geoms(model, f) for f in feet]
    lowest = np.empty(qpos.shape[0])
    feet_low = np.empty((qpos.shape[0], len(feet)))
    for t in range(qpos.shape[0]):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        lowest[t] = lowest_collision_z(model, data, all_geoms)
        for f, geoms in enumerate(foot_sets):
            feet_low[t, f] = lowest_collision_z(model, data, geoms)
    return lowest, feet_low
