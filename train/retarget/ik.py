"""Inverse kinematics of the G1 on per-frame body targets with mink (as GMR does: FrameTasks + ``solve_ik``).

Per frame: every mapped body (or site) has a ``mink.FrameTask`` whose target pose and costs come from
:class:`~g1stack.train.retarget.targets.RetargetTargets`; a ``PostureTask`` towards the G1 default pose resolves
redundancy (wrists, shoulder yaw); a second ``PostureTask`` towards the previous frame's solution (``smooth_weight``),
the Levenberg–Marquardt ``damping`` and the warm start keep consecutive frames close (temporal smoothness, no jumps
between IK branches). Joint limits are hard constraints of the QP
(``mink.ConfigurationLimit``) on a copy of the model whose joint ranges are the robot's SOFT limits (``ik.joint_limits
= soft``, default) or hard limits, less ``limit_margin_rad``. The collision geoms of ``floor_bodies`` are kept above the
floor (soles; knees for kneeling clips) and the ``collision_pairs`` apart, also as QP constraints
(``mink.CollisionAvoidanceLimit``). Each Gauss–Newton step integrates ``Δq`` with dt = 1 (so velocities are
displacements); a frame stops after ``iterations`` steps or when ``|Δq| < tolerance``.

The first frame starts from the default pose placed at the first pelvis target (position and yaw) and gets
``first_iterations`` steps. pure numpy + mujoco + mink.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from g1stack.contract.errors import SpecError
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.sim.g1_model import (
    DEFAULT_POSE_KEY,
    ROOT_BODY,
    G1Indices,
    build_g1_model,
    lowest_collision_z,
)
from g1stack.train.retarget.ground import yaw_of
from g1stack.train.retarget.mapping import RetargetMap
from g1stack.train.retarget.targets import RetargetTargets, RobotGeometry

Progress = Callable[[int, int], None]
"""``progress(frames_done, frames_total)`` after every frame."""


@dataclass(frozen=True, eq=False)
class IkResult:
    """The solved configurations and how the solve went."""

    qpos: np.ndarray
    """MuJoCo qpos per frame (pelvis xyz, quat wxyz, joints in canonical order). Shape: (T, nq)."""
    iterations: np.ndarray
    """Gauss–Newton steps taken per frame. Shape: (T,), int."""
    seconds: float
    """Wall time of the solve, s."""


def body_geoms(model: mujoco.MjModel, body: str) -> np.ndarray:
    """Collision geoms of body ``body``. Shape: (n,), int."""
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    return np.flatnonzero(collides & (model.geom_bodyid == bid))


foot_geoms = body_geoms
"""A foot's soles: the collision geoms of its body."""


def _collides(model: mujoco.MjModel, geom: int) -> bool:
    return bool(model.geom_contype[geom] != 0 or model.geom_conaffinity[geom] != 0)


class RetargetIK:
    """mink IK of the G1 for one retarget map (one model copy and one Configuration, reused; not thread-safe)."""

    def __init__(self, cfg: RetargetMap, model: mujoco.MjModel | None = None, robot: RobotSpec | None = None) -> None:
        """``model``: a compiled G1 model (default ``build_g1_model(robot)``); it is copied, not modified."""
        import mink

        self.cfg = cfg
        self.robot = robot if robot is not None else g1_robot_spec()
        base = model if model is not None else build_g1_model(self.robot)
        self.model = base
        body_names = [base.body(i).name for i in range(base.nbody)]
        site_names = [base.site(i).name for i in range(base.nsite)]
        cfg.check_robot(body_names, site_names)
        self.idx = G1Indices.from_model(base, self.robot)

        # the IK model: same kinematics, joint ranges = the limits the solution must respect
        ik_model = _copy_model(base)
        lower, upper = (
            (self.robot.soft_lower, self.robot.soft_upper)
            if cfg.ik.joint_limits == "soft"
            else (self.robot.lower, self.robot.upper)
        )
        ik_model.jnt_range[self.idx.joint_ids] = np.stack([lower, upper], axis=1)
        self.ik_model = ik_model
        self.configuration = mink.Configuration(ik_model)
        self.tasks = []
        for b in cfg.bodies:
            frame = "body" if b.body in body_names else "site"
            self.tasks.append(
                mink.FrameTask(
                    b.body,
                    frame,
                    position_cost=b.position_weight,
                    orientation_cost=b.orientation_weight,
                    lm_damping=0.0,
                )
            )
        self.posture = mink.PostureTask(ik_model, cost=cfg.ik.posture_weight)
        self.default_qpos = ik_model.key(DEFAULT_POSE_KEY).qpos.copy()
        self.posture.set_target(self.default_qpos)
        self.previous = mink.PostureTask(ik_model, cost=cfg.ik.smooth_weight)
        self.limits: list = [mink.ConfigurationLimit(ik_model, min_distance_from_limits=cfg.ik.limit_margin_rad)]
        pairs = []
        if cfg.ik.floor_bodies:
            soles = [int(g) for n in cfg.ik.floor_bodies for g in body_geoms(ik_model, n)]
            floor = [int(g) for g in np.flatnonzero(ik_model.geom_bodyid == 0) if _collides(ik_model, int(g))]
            if floor:
                pairs.append((soles, floor))
        self_pairs = [
            ([int(g) for n in a for g in body_geoms(ik_model, n)], [int(g) for n in b for g in body_geoms(ik_model, n)])
            for a, b in cfg.ik.collision_pairs
        ]
        if pairs:  # the soles may touch the floor (distance 0), never go through it
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    ik_model, pairs, minimum_distance_from_collisions=0.0, collision_detection_distance=0.03
                )
            )
        if self_pairs:
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    ik_model,
                    self_pairs,
                    minimum_distance_from_collisions=cfg.ik.collision_margin_m,
                    collision_detection_distance=cfg.ik.collision_margin_m + 0.03,
                )
            )
        self._data = mujoco.MjData(base)

    # -- robot numbers -----------------------------------------------------------------------------------------

    def geometry(self) -> RobotGeometry:
        """Leg length (``robot_leg`` chain) and resting foot height of the G1, measured in the zero pose."""
        model, data = self.model, self._data
        data.qpos[:] = 0.0
        a = self.idx.root_qpos_adr
        data.qpos[a + 3] = 1.0  # identity quaternion: upright at the origin
        mujoco.mj_kinematics(model, data)
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in self.cfg.robot_leg]
        leg = float(np.linalg.norm(np.diff(data.xpos[ids], axis=0), axis=1).sum())
        heights = []
        for f in self.cfg.feet:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.body)
            geoms = foot_geoms(model, f.body)
            if geoms.size == 0:
                raise SpecError("feet", f"foot body {f.body!r} has no collision geoms (soles) in the G1 model")
            heights.append(float(data.xpos[bid, 2]) - lowest_collision_z(model, data, geoms))
        return RobotGeometry(leg_length_m=leg, foot_z_m=float(np.mean(heights)) if heights else 0.0)

    # -- solve -------------------------------------------------------------------------------------------------

    def initial_qpos(self, targets: RetargetTargets) -> np.ndarray:
        """Default pose at the first frame's pelvis target (position and heading). Shape: (nq,)."""
        q = self.default_qpos.copy()
        a = self.idx.root_qpos_adr
        names = targets.body_names
        if ROOT_BODY in names:
            i = names.index(ROOT_BODY)
            q[a : a + 3] = targets.pos[0, i]
            yaw = float(yaw_of(targets.rot[0, i]))
            q[a + 3 : a + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        return q

    def solve(self, targets: RetargetTargets, *, progress: Progress | None = None) -> IkResult:
        """Solve every frame of ``targets`` in order, warm-started. Returns qpos (T, nq) within the limits."""
        import mink

        if targets.body_names != tuple(b.body for b in self.cfg.bodies):
            raise ValueError(f"targets are for bodies {targets.body_names}, this IK for the map {self.cfg.name!r}")
        ik = self.cfg.ik
        conf = self.configuration
        conf.update(self.initial_qpos(targets))
        tasks = [*self.tasks, self.posture] + ([self.previous] if ik.smooth_weight > 0.0 else [])
        t_count = targets.num_frames
        qpos = np.empty((t_count, self.ik_model.nq))
        steps = np.zeros(t_count, dtype=np.int64)
        start = time.perf_counter()
        for t in range(t_count):
            for i, task in enumerate(self.tasks):
                task.set_target(
                    mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(targets.rot[t, i]), targets.pos[t, i])
                )
                task.set_position_cost(targets.position_weight[t, i])
                task.set_orientation_cost(targets.orientation_weight[t, i])
            self.previous.set_target(conf.q)  # the last frame's solution (the start pose on frame 0)
            for k in range(ik.first_iterations if t == 0 else ik.iterations):
                dq = mink.solve_ik(conf, tasks, 1.0, ik.solver, damping=ik.damping, limits=self.limits)
                conf.integrate_inplace(dq, 1.0)
                steps[t] = k + 1
                if float(np.linalg.norm(dq)) < ik.tolerance:
                    break
            qpos[t] = conf.q
            if progress is not None:
                progress(t + 1, t_count)
        return IkResult(qpos=qpos, iterations=steps, seconds=time.perf_counter() - start)


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """An independent copy of a compiled model (MjModel supports ``copy.copy`` / ``__copy__``)."""
    import copy

    return copy.copy(model)
