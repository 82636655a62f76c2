"""Forward kinematics of the sim G1 for motion clips: fill the ``body_*`` arrays, and check stored ones.

The clip's root pose and joint angles (mapped to the model by NAME) set ``qpos``; its root and joint velocities set
``qvel`` (the free joint's angular velocity is in the pelvis frame in MuJoCo, the clip's in the world frame:
``qvel[3:6] = Rᵀ · root_ang_vel``). Per frame, ``mj_kinematics`` + ``mj_comPos`` + ``mj_comVel`` give each body's
pose (``xpos``, ``xquat``) and its spatial velocity; body velocities are those of the body frame origin in the world
frame, exactly what ``mj_objectVelocity(model, data, mjOBJ_XBODY, id, res, 0)`` reports for the same qpos/qvel, so a
reference built here and the simulated robot speak of the same quantity. (``mjOBJ_BODY`` would give the velocity at
the body's centre of mass, ``xipos``; Isaac Lab's ``body_lin_vel_w`` is also a centre-of-mass velocity, which is why
velocities are not compared with FK by default.)

pure numpy + mujoco (no torch).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from g1stack.contract.errors import JointMapError
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.joint_map import JointMap
from g1stack.contract.motion import MotionClip, MotionError, MotionIssue, quat_log
from g1stack.contract.robot_spec import RobotSpec
from g1stack.contract.rotations import quat_apply_inverse, quat_conjugate, quat_mul
from g1stack.sim.g1_model import G1Indices, build_g1_model, lowest_collision_z

Progress = Callable[[int, int], None]
"""``progress(frames_done, frames_total)``, called every few hundred frames and at the end."""

DEFAULT_POS_TOL = 0.01
"""FK consistency: largest accepted distance between a stored body position and FK, m. Loose enough for another
simulator's copy of the G1 (Isaac's URDF import), tight enough to catch a body or joint order mix-up (≥ 5 cm)."""
DEFAULT_ROT_TOL = 0.05
"""FK consistency: largest accepted angle between a stored body orientation and FK, rad (≈ 3°)."""

_PROGRESS_EVERY = 250  # frames between progress callbacks


@dataclass(frozen=True, eq=False)
class BodyStates:
    """Per-frame world state of named bodies. Shapes: (T, B, 3) / (T, B, 4)."""

    body_names: tuple[str, ...]
    pos: np.ndarray
    """Body frame origins, m, world."""
    quat: np.ndarray
    """Orientations, unit (w, x, y, z), body → world."""
    lin_vel: np.ndarray
    """Linear velocities of the body frame origins, m/s, world."""
    ang_vel: np.ndarray
    """Angular velocities, rad/s, world."""


@dataclass(frozen=True, eq=False)
class FkReport:
    """How far a clip's stored bodies are from FK of its root and joints (per body: worst frame)."""

    body_names: tuple[str, ...]
    pos_err: np.ndarray
    """Largest position error over the frames, m. Shape: (B,)."""
    pos_frame: np.ndarray
    """Frame of that error. Shape: (B,), int."""
    rot_err: np.ndarray
    """Largest orientation error (angle of q_fk* ⊗ q_stored), rad. Shape: (B,)."""
    rot_frame: np.ndarray
    """Frame of that error. Shape: (B,), int."""
    lin_vel_err: np.ndarray
    """Largest linear velocity error, m/s. Shape: (B,)."""
    ang_vel_err: np.ndarray
    """Largest angular velocity error, rad/s. Shape: (B,)."""
    issues: tuple[MotionIssue, ...]
    """Errors for bodies beyond the tolerances (with a guess of which body the data really belongs to)."""

    @property
    def ok(self) -> bool:
        return not any(i.severity == "error" for i in self.issues)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready summary (worst body of each kind, and the issues)."""

        def worst(err: np.ndarray, frames: np.ndarray | None = None) -> dict[str, object] | None:
            if err.size == 0:
                return None
            i = int(np.argmax(err))
            out: dict[str, object] = {"body": self.body_names[i], "error": float(err[i])}
            if frames is not None:
                out["frame"] = int(frames[i])
            return out

        return {
            "ok": self.ok,
            "worst_pos_m": worst(self.pos_err, self.pos_frame),
            "worst_rot_rad": worst(self.rot_err, self.rot_frame),
            "worst_lin_vel_m_s": worst(self.lin_vel_err),
            "worst_ang_vel_rad_s": worst(self.ang_vel_err),
            "issues": [str(i) for i in self.issues],
        }


def model_body_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """Every body of the model except the world, in MuJoCo (depth-first, MJCF) order."""
    return tuple(model.body(i).name for i in range(1, model.nbody))


def breadth_first_body_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """The model's bodies in breadth-first order of the kinematic tree, children in MJCF order.

    This is the order Isaac Lab / PhysX reports articulation links in (BeyondMimic NPZ files), as opposed to
    MuJoCo's depth-first order (mjlab NPZ files).
    """
    children: dict[int, list[int]] = {i: [] for i in range(model.nbody)}
    for i in range(1, model.nbody):
        children[int(model.body_parentid[i])].append(i)
    order: list[int] = []
    frontier = list(children[0])
    while frontier:
        order.extend(frontier)
        frontier = [c for b in frontier for c in children[b]]
    return tuple(model.body(i).name for i in order)


def breadth_first_joint_names(model: mujoco.MjModel, robot: RobotSpec) -> tuple[str, ...]:
    """The robot's joints in the breadth-first body order (Isaac Lab / BeyondMimic joint order)."""
    order = breadth_first_body_names(model)
    by_body: dict[str, list[str]] = {}
    for name in robot.joint_names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        by_body.setdefault(model.body(int(model.jnt_bodyid[jid])).name, []).append(name)
    return tuple(j for b in order for j in by_body.get(b, []))


class MotionKinematics:
    """Forward kinematics of clips on one compiled G1 model (one MjData, reused; not thread-safe)."""

    def __init__(self, model: mujoco.MjModel | None = None, robot: RobotSpec | None = None) -> None:
        """``model``: a compiled G1 model (default: ``build_g1_model(robot)``); ``robot``: its variant (default
        29-DoF G1)."""
        self.robot = robot if robot is not None else g1_robot_spec()
        self.model = model if model is not None else build_g1_model(self.robot)
        self.data = mujoco.MjData(self.model)
        self.idx = G1Indices.from_model(self.model, self.robot)
        self.body_names = model_body_names(self.model)
        """Bodies FK can fill, MuJoCo order (world excluded)."""
        self._body_id = {n: i + 1 for i, n in enumerate(self.body_names)}

    # -- clip → qpos / qvel ---------------------------------------------------------------------------------------

    def joint_map(self, clip: MotionClip) -> JointMap:
        """Clip columns → model (canonical) joint order; MotionError naming missing/extra joints."""
        try:
            return JointMap.between(clip.joint_names, self.robot.joint_names)
        except JointMapError as exc:
            raise MotionError("joint_names", f"the clip does not fit robot {self.robot.variant!r}: {exc}") from None

    def qpos(self, clip: MotionClip) -> np.ndarray:
        """MuJoCo qpos per frame: root xyz, root quat (w, x, y, z), joints. Shape: (T, nq)."""
        jmap = self.joint_map(clip)
        out = np.tile(self.model.qpos0, (clip.num_frames, 1))
        a = self.idx.root_qpos_adr
        out[:, a : a + 3] = clip.root_pos
        out[:, a + 3 : a + 7] = clip.root_quat
        out[:, self.idx.qpos_adr] = jmap.apply(clip.joint_pos)
        return out

    def qvel(self, clip: MotionClip) -> np.ndarray:
        """MuJoCo qvel per frame: root linear velocity (world), root angular velocity (PELVIS frame), joints.

        Shape: (T, nv).
        """
        jmap = self.joint_map(clip)
        out = np.zeros((clip.num_frames, self.model.nv))
        a = self.idx.root_qvel_adr
        out[:, a : a + 3] = clip.root_lin_vel
        out[:, a + 3 : a + 6] = quat_apply_inverse(clip.root_quat, clip.root_ang_vel)
        out[:, self.idx.qvel_adr] = jmap.apply(clip.joint_vel)
        return out

    # -- FK -----------------------------------------------------------------------------------------------------

    def _body_ids(self, body_names: Sequence[str] | None) -> tuple[tuple[str, ...], np.ndarray]:
        names = self.body_names if body_names is None else tuple(body_names)
        unknown = [n for n in names if n not in self._body_id]
        if unknown:
            raise MotionError(
                "body_names", f"the G1 model has no bodies {unknown} (its bodies: {list(self.body_names)})"
            )
        return names, np.array([self._body_id[n] for n in names], dtype=np.int64)

    def bodies(
        self, clip: MotionClip, body_names: Sequence[str] | None = None, *, progress: Progress | None = None
    ) -> BodyStates:
        """FK of every frame for ``body_names`` (default: every model body, MuJoCo order)."""
        names, ids = self._body_ids(body_names)
        qpos, qvel = self.qpos(clip), self.qvel(clip)
        t, b = clip.num_frames, len(ids)
        pos, quat = np.empty((t, b, 3)), np.empty((t, b, 4))
        lin, ang = np.empty((t, b, 3)), np.empty((t, b, 3))
        model, data = self.model, self.data
        root_of = model.body_rootid[ids]
        for k in range(t):
            data.qpos[:] = qpos[k]
            data.qvel[:] = qvel[k]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_comVel(model, data)
            xpos = data.xpos[ids]
            pos[k] = xpos
            quat[k] = data.xquat[ids]
            cvel = data.cvel[ids]  # [ω, v] about the subtree centre of mass of each body's tree, world axes
            ang[k] = cvel[:, :3]
            # shift the linear part from the subtree COM to the body frame origin: v_p = v_c + ω × (p − c)
            lin[k] = cvel[:, 3:] + np.cross(cvel[:, :3], xpos - data.subtree_com[root_of])
            if progress is not None and (k + 1) % _PROGRESS_EVERY == 0:
                progress(k + 1, t)
        if progress is not None:
            progress(t, t)
        return BodyStates(names, pos, quat, lin, ang)

    def fill_bodies(
        self, clip: MotionClip, body_names: Sequence[str] | None = None, *, progress: Progress | None = None
    ) -> MotionClip:
        """The clip with its ``body_*`` arrays replaced by FK of its root and joints (default: all model bodies)."""
        states = self.bodies(clip, body_names, progress=progress)
        return clip.replace(
            body_names=states.body_names,
            body_pos_w=states.pos,
            body_quat_w=states.quat,
            body_lin_vel_w=states.lin_vel,
            body_ang_vel_w=states.ang_vel,
        )

    def lowest_point_z(self, clip: MotionClip, geoms: np.ndarray | None = None) -> np.ndarray:
        """Lowest world z of the robot's collision geoms (or ``geoms``) per frame, m. Shape: (T,)."""
        qpos = self.qpos(clip)
        out = np.empty(clip.num_frames)
        for k in range(clip.num_frames):
            self.data.qpos[:] = qpos[k]
            mujoco.mj_kinematics(self.model, self.data)
            out[k] = lowest_collision_z(self.model, self.data, geoms)
        return out

    # -- consistency --------------------------------------------------------------------------------------------

    def check(
        self,
        clip: MotionClip,
        *,
        pos_tol: float = DEFAULT_POS_TOL,
        rot_tol: float = DEFAULT_ROT_TOL,
        lin_vel_tol: float | None = None,
        ang_vel_tol: float | None = None,
        progress: Progress | None = None,
    ) -> FkReport:
        """Compare the clip's stored bodies with FK of its root and joints.

        Positions beyond ``pos_tol`` m and orientations beyond ``rot_tol`` rad are errors; velocities are compared
        only when a tolerance is given (other tools define body velocities differently, e.g. at the COM). Each
        error names the body, the frame and, when the stored data fits another body's FK much better, that body
        (the signature of a body-order mix-up). A clip without bodies gives an empty, passing report.
        """
        names, _ = self._body_ids(clip.body_names)
        fk = self.bodies(clip, names, progress=progress)
        assert clip.body_pos_w is not None and clip.body_quat_w is not None
        assert clip.body_lin_vel_w is not None and clip.body_ang_vel_w is not None
        pos_e = np.linalg.norm(clip.body_pos_w - fk.pos, axis=-1)  # (T, B)
        rot_e = np.linalg.norm(quat_log(quat_mul(quat_conjugate(fk.quat), clip.body_quat_w)), axis=-1)
        lin_e = np.linalg.norm(clip.body_lin_vel_w - fk.lin_vel, axis=-1)
        ang_e = np.linalg.norm(clip.body_ang_vel_w - fk.ang_vel, axis=-1)

        def peak(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            if e.shape[1] == 0:
                return np.zeros(0), np.zeros(0, dtype=np.int64)
            return e.max(axis=0), e.argmax(axis=0)

        (pos_err, pos_frame), (rot_err, rot_frame) = peak(pos_e), peak(rot_e)
        lin_err, ang_err = peak(lin_e)[0], peak(ang_e)[0]
        issues: list[MotionIssue] = []
        all_fk = None
        for i in np.argsort(-pos_err, kind="stable"):
            if pos_err[i] <= pos_tol:
                break
            if all_fk is None:
                all_fk = self.bodies(clip) if len(names) < len(self.body_names) else fk
            # which FK body do the stored positions follow? (mean distance over the clip)
            mean = np.linalg.norm(clip.body_pos_w[:, i][:, None, :] - all_fk.pos, axis=-1).mean(axis=0)
            best = int(np.argmin(mean))
            hint = ""
            if all_fk.body_names[best] != names[i] and mean[best] < 0.5 * pos_tol + 0.2 * float(pos_err[i]):
                hint = (
                    f"; its data follows FK of {all_fk.body_names[best]!r} (mean {mean[best] * 100:.1f} cm): "
                    "the body names do not match the data's body order"
                )
            issues.append(
                MotionIssue(
                    "error",
                    "body_pos_w",
                    f"body {names[i]!r} is {pos_err[i] * 100:.1f} cm from forward kinematics at frame "
                    f"{int(pos_frame[i])} (tolerance {pos_tol * 100:g} cm){hint}",
                )
            )
        for i in np.argsort(-rot_err, kind="stable"):
            if rot_err[i] <= rot_tol:
                break
            issues.append(
                MotionIssue(
                    "error",
                    "body_quat_w",
                    f"body {names[i]!r} is {np.degrees(rot_err[i]):.1f}° from forward kinematics at frame "
                    f"{int(rot_frame[i])} (tolerance {np.degrees(rot_tol):.1f}°)",
                )
            )
        for key, err, tol, unit in (
            ("body_lin_vel_w", lin_err, lin_vel_tol, "m/s"),
            ("body_ang_vel_w", ang_err, ang_vel_tol, "rad/s"),
        ):
            if tol is None or err.size == 0 or err.max() <= tol:
                continue
            i = int(np.argmax(err))
            n = int((err > tol).sum())
            issues.append(
                MotionIssue(
                    "error",
                    key,
                    f"body {names[i]!r} differs from forward kinematics by {err[i]:.3f} {unit} "
                    f"(tolerance {tol:g}; {n} body(ies) beyond)",
                )
            )
        return FkReport(names, pos_err, pos_frame, rot_err, rot_frame, lin_err, ang_err, tuple(issues))
