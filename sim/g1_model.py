"""The simulated G1: the official MJCF, edited with MjSpec into a robot g1stack can train and deploy against.

What :func:`build_g1_spec` adds to the MJCF (the file itself is never modified):

- a check that every joint of the robot variant exists (MissingJointsError names them and the file) and that
  the file declares them in SDK motor-slot order (JointOrderError: joints are mapped by name, never reordered);
- joint ranges and armature (reflected rotor inertia) from the constants in ``g1stack.contract``; without
  armature, stiff PD on the light wrist links is unstable at 5 ms steps;
- one position actuator per joint, named like the joint, in canonical order, with the hardware-derived gains
  (force = kp·(ctrl − q) − kd·q̇), clipped to ±effort, and ``ctrlrange`` = the SOFT joint limits, so a target
  beyond the soft limits cannot be commanded (MuJoCo clamps ctrl into ctrlrange);
- joints the variant lacks (waist roll/pitch on the waist-locked G1) are deleted: their bodies are welded at 0;
- the sensors of :mod:`g1stack.sim.sensors` (the MJCF's own sensors, actuators and keyframes are replaced);
- the floor scene of :mod:`g1stack.sim.scene` and the solver settings of :mod:`g1stack.sim.physics`;
- a keyframe ``default_pose``: the default joint pose, ctrl = that pose, and the pelvis height at which the
  lowest collision point (the soles, in this pose) just touches the floor, computed with ``mj_kinematics``.

The model's joint, dof and actuator orders equal the RobotSpec order, after the free joint of the pelvis:
``qpos = [pelvis xyz (3), pelvis quat wxyz (4), joints (n)]``, ``qvel = [lin vel (3), ang vel (3), joints (n)]``,
``ctrl = joint position targets (n)``. :class:`G1Indices` gives the addresses explicitly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER, g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.sim.errors import JointOrderError, MissingJointsError, MjcfError, UnexpectedJointsError
from g1stack.sim.physics import PhysicsSettings
from g1stack.sim.scene import add_floor_scene
from g1stack.sim.sensors import add_g1_sensors

ROOT_BODY = "pelvis"
"""The floating base: the body carrying the free joint."""
DEFAULT_POSE_KEY = "default_pose"
"""Name of the keyframe holding the default pose (standing on the floor)."""

_FREE_QPOS = 7  # free joint: position (3) + quaternion w, x, y, z (4)


def build_g1_spec(
    robot: RobotSpec | None = None,
    mjcf: str | os.PathLike[str] | None = None,
    physics: PhysicsSettings | None = None,
) -> mujoco.MjSpec:
    """The G1 as an MjSpec, ready to compile (see the module docstring for everything it adds).

    Args:
        robot: the robot variant (default: ``g1_robot_spec()``, the 29-DoF G1).
        mjcf: the MJCF to load (default: resolved by ``g1stack.assets.resolve_g1_mjcf``: $G1STACK_MJCF,
            the user config, then the installed official model; AssetsMissingError if none).
        physics: solver settings (default: ``PhysicsSettings()``).

    Raises:
        AssetsMissingError: no MJCF given and the official model is not installed.
        MissingJointsError, UnexpectedJointsError, JointOrderError: the MJCF does not fit the variant.
        MjcfError: the MJCF cannot be parsed or compiled.
    """
    return _build(robot, mjcf, physics)[0]


def build_g1_model(
    robot: RobotSpec | None = None,
    mjcf: str | os.PathLike[str] | None = None,
    physics: PhysicsSettings | None = None,
) -> mujoco.MjModel:
    """The compiled G1 model (same arguments and errors as :func:`build_g1_spec`)."""
    spec, path = _build(robot, mjcf, physics)
    return _compile(spec, path)


def _build(
    robot: RobotSpec | None, mjcf: str | os.PathLike[str] | None, physics: PhysicsSettings | None
) -> tuple[mujoco.MjSpec, Path]:
    from g1stack.assets import resolve_g1_mjcf

    robot = robot if robot is not None else g1_robot_spec()
    physics = physics if physics is not None else PhysicsSettings()
    path = resolve_g1_mjcf(mjcf)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise MjcfError(path, f"cannot be loaded: {exc}") from None

    joints = _check_joints(spec, robot, path)
    for joint, jspec in zip(joints, robot.joints, strict=True):
        joint.range = [jspec.lower, jspec.upper]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.armature = jspec.armature

    for element in (*spec.actuators, *spec.keys):
        spec.delete(element)
    _add_actuators(spec, robot)
    try:
        add_g1_sensors(spec)
    except KeyError as exc:
        raise MjcfError(path, str(exc.args[0])) from None
    add_floor_scene(spec)
    physics.apply(spec)

    # The keyframe needs the compiled kinematics (pelvis height), so compile once without it.
    model = _compile(spec, path)
    qpos, ctrl = standing_pose(model, robot)
    spec.add_key(name=DEFAULT_POSE_KEY, qpos=qpos.tolist(), qvel=[0.0] * model.nv, ctrl=ctrl.tolist())
    return spec, path


def _compile(spec: mujoco.MjSpec, path: Path) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        raise MjcfError(path, f"does not compile: {exc}") from None


def _check_joints(spec: mujoco.MjSpec, robot: RobotSpec, path: Path) -> list[mujoco.MjsJoint]:
    """The MJCF's joints of ``robot`` in canonical order; deletes the G1 joints the variant locks.

    Raises the MjcfError subclasses described in :func:`build_g1_spec`.
    """
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    root = spec.body(ROOT_BODY)
    if len(free) != 1 or root is None or free[0].parent.name != ROOT_BODY:
        raise MjcfError(path, f"expected exactly one free joint, on body {ROOT_BODY!r} (the floating base)")
    others = [j for j in spec.joints if j.type != mujoco.mjtJoint.mjJNT_FREE]
    by_name = {j.name: j for j in others}

    wanted = set(robot.joint_names)
    missing = [name for name in robot.joint_names if name not in by_name]
    if missing:
        raise MissingJointsError(path, robot.variant, missing)
    locked = [j for j in others if j.name not in wanted and j.name in G1_JOINT_NAMES_SDK_ORDER]
    unexpected = [j.name for j in others if j.name not in wanted and j.name not in G1_JOINT_NAMES_SDK_ORDER]
    if unexpected:
        raise UnexpectedJointsError(path, robot.variant, unexpected)
    not_hinge = [j.name for j in others if j.name in wanted and j.type != mujoco.mjtJoint.mjJNT_HINGE]
    if not_hinge:
        raise MjcfError(path, f"joint(s) {', '.join(not_hinge)} must be hinge joints")
    found = [j.name for j in others if j.name in wanted]
    if found != list(robot.joint_names):
        raise JointOrderError(path, robot.joint_names, found)
    for joint in locked:
        spec.delete(joint)  # the body is now welded to its parent at joint angle 0
    return [by_name[name] for name in robot.joint_names]


def _add_actuators(spec: mujoco.MjSpec, robot: RobotSpec) -> None:
    """One position actuator per joint, canonical order: force = kp·(ctrl − q) − kd·q̇, clipped to ±effort."""
    for jspec, soft_lo, soft_hi in zip(robot.joints, robot.soft_lower, robot.soft_upper, strict=True):
        spec.add_actuator(
            name=jspec.name,
            target=jspec.name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[jspec.kp] + [0.0] * 9,  # N·m/rad
            biasprm=[0.0, -jspec.kp, -jspec.kd] + [0.0] * 7,  # bias = −kp·q − kd·q̇
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[float(soft_lo), float(soft_hi)],  # rad: targets beyond the soft limits are clamped
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-jspec.effort, jspec.effort],  # N·m
        )


# -- pose helpers ----------------------------------------------------------------------------------------


def _geom_lowest_z(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> float:
    """Lowest world z of geom ``geom`` at the current kinematics, m (exact for primitives and meshes)."""
    size = model.geom_size[geom]
    rot = data.geom_xmat[geom].reshape(3, 3)  # columns: geom axes in world
    z = float(data.geom_xpos[geom][2])
    up = rot[2]  # z component of each geom axis
    kind = model.geom_type[geom]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return z - size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return z - abs(up[2]) * size[1] - size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return z - abs(up[2]) * size[1] - size[0] * float(np.sqrt(max(0.0, 1.0 - up[2] ** 2)))
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return z - float(np.abs(up) @ size)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return z - float(np.linalg.norm(up * size))
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        verts = model.mesh_vert[start : start + count]  # mesh frame = geom frame after compilation
        return z + float(np.min(verts @ up))
    raise ValueError(f"geom {model.geom(geom).name!r}: cannot find the lowest point of geom type {kind}")


def robot_collision_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms that collide and belong to the robot (not to the world body). Shape: (n_geoms,)."""
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    return np.flatnonzero(collides & (model.geom_bodyid != 0))


def lowest_collision_z(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray | None = None) -> float:
    """Lowest world z of the given geoms (default: the robot's collision geoms) at ``data``'s kinematics, m."""
    ids = robot_collision_geoms(model) if geoms is None else geoms
    return min(_geom_lowest_z(model, data, int(g)) for g in ids)


def standing_pose(
    model: mujoco.MjModel, robot: RobotSpec | None = None, joint_pos: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """qpos and ctrl of the robot standing upright at the origin, its lowest collision point on the floor.

    Args:
        model: a compiled G1 model.
        robot: the variant (default 29-DoF G1).
        joint_pos: joint angles, rad, canonical order, shape (num_joints,) (default: ``robot.default_pos``).

    Returns:
        ``(qpos, ctrl)``, shapes (nq,) and (nu,); ctrl holds ``joint_pos`` as the position targets.
        The pelvis height is ``qpos[idx.root_qpos_adr + 2]``.
    """
    robot = robot if robot is not None else g1_robot_spec()
    joint_pos = robot.default_pos if joint_pos is None else np.asarray(joint_pos, dtype=np.float64)
    idx = G1Indices.from_model(model, robot)
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[idx.root_qpos_adr : idx.root_qpos_adr + _FREE_QPOS] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    data.qpos[idx.qpos_adr] = joint_pos
    mujoco.mj_kinematics(model, data)
    data.qpos[idx.root_qpos_adr + 2] = -lowest_collision_z(model, data)
    ctrl = np.zeros(model.nu)
    ctrl[idx.actuator_ids] = joint_pos
    return data.qpos.copy(), ctrl


# -- indices ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class G1Indices:
    """Addresses of the robot's joints in a compiled G1 model, canonical (SDK) order.

    Every array has shape ``(num_joints,)`` and dtype int64; ``data.qpos[idx.qpos_adr]`` are the joint
    positions in canonical order.
    """

    joint_ids: np.ndarray
    """mjModel joint ids."""
    qpos_adr: np.ndarray
    """Addresses in ``data.qpos``."""
    qvel_adr: np.ndarray
    """Addresses in ``data.qvel`` (and ``qacc``, ``qfrc_*``)."""
    actuator_ids: np.ndarray
    """Addresses in ``data.ctrl`` / ``data.actuator_force``."""
    root_qpos_adr: int
    """Start of the pelvis free joint in qpos: position xyz (m) then quaternion wxyz."""
    root_qvel_adr: int
    """Start of the pelvis free joint in qvel: linear (m/s, world) then angular velocity (rad/s, body)."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel, robot: RobotSpec | None = None) -> G1Indices:
        """Look every joint of ``robot`` up by name; KeyError naming the first one the model lacks."""
        robot = robot if robot is not None else g1_robot_spec()

        def lookup(kind: mujoco.mjtObj, name: str) -> int:
            idx = mujoco.mj_name2id(model, kind, name)
            if idx < 0:
                raise KeyError(f"the model has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
            return idx

        joint_ids = np.array([lookup(mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names], dtype=np.int64)
        actuator_ids = np.array([lookup(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in robot.joint_names], dtype=np.int64)
        root_body = lookup(mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
        root_joint = int(model.body_jntadr[root_body])
        out = cls(
            joint_ids=joint_ids,
            qpos_adr=model.jnt_qposadr[joint_ids].astype(np.int64),
            qvel_adr=model.jnt_dofadr[joint_ids].astype(np.int64),
            actuator_ids=actuator_ids,
            root_qpos_adr=int(model.jnt_qposadr[root_joint]),
            root_qvel_adr=int(model.jnt_dofadr[root_joint]),
        )
        for array in (out.joint_ids, out.qpos_adr, out.qvel_adr, out.actuator_ids):
            array.flags.writeable = False
        return out
