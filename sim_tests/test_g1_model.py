"""The compiled G1 model against the constants in g1stack.contract: every joint, limit, gain and sensor."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER, MOTORS, g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.sim import sensors
from g1stack.sim.errors import JointOrderError, MissingJointsError, UnexpectedJointsError
from g1stack.sim.g1_model import (
    DEFAULT_POSE_KEY,
    G1Indices,
    build_g1_spec,
    lowest_collision_z,
    robot_collision_geoms,
)
from g1stack.sim.physics import PhysicsSettings
from g1stack.sim.scene import FLOOR_GEOM


def _joint_names(model: mujoco.MjModel) -> list[str]:
    return [model.joint(i).name for i in range(model.njnt)]


def _reset_default(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(DEFAULT_POSE_KEY).id)
    mujoco.mj_forward(model, data)
    return data


# -- structure ---------------------------------------------------------------------------------------------


def test_sizes(g1_model: mujoco.MjModel) -> None:
    # free joint (7 qpos, 6 dof) + 29 hinges
    assert (g1_model.nq, g1_model.nv, g1_model.nu, g1_model.njnt) == (36, 35, 29, 30)
    assert g1_model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert g1_model.body(int(g1_model.jnt_bodyid[0])).name == "pelvis"


def test_joint_and_actuator_order_is_sdk_order(g1_model: mujoco.MjModel) -> None:
    assert _joint_names(g1_model)[1:] == list(G1_JOINT_NAMES_SDK_ORDER)
    assert [g1_model.actuator(i).name for i in range(g1_model.nu)] == list(G1_JOINT_NAMES_SDK_ORDER)
    # actuator i drives joint i + 1 (after the free joint), whose dof is 6 + i and qpos 7 + i
    np.testing.assert_array_equal(g1_model.actuator_trnid[:, 0], np.arange(1, 30))
    np.testing.assert_array_equal(g1_model.jnt_dofadr[1:], np.arange(6, 35))
    np.testing.assert_array_equal(g1_model.jnt_qposadr[1:], np.arange(7, 36))


def test_indices_helper(g1_model: mujoco.MjModel, waist_locked_model: mujoco.MjModel, robot: RobotSpec) -> None:
    idx = G1Indices.from_model(g1_model, robot)
    np.testing.assert_array_equal(idx.qpos_adr, np.arange(7, 36))
    np.testing.assert_array_equal(idx.qvel_adr, np.arange(6, 35))
    np.testing.assert_array_equal(idx.actuator_ids, np.arange(29))
    assert (idx.root_qpos_adr, idx.root_qvel_adr) == (0, 0)
    with pytest.raises(KeyError, match="waist_roll_joint"):
        G1Indices.from_model(waist_locked_model, robot)


# -- every joint against the constants -------------------------------------------------------------------------


def test_every_joint_limit_and_armature(g1_model: mujoco.MjModel, robot: RobotSpec) -> None:
    for jspec in robot.joints:
        joint = g1_model.joint(jspec.name)
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE, jspec.name
        assert bool(g1_model.jnt_limited[joint.id]), jspec.name
        assert tuple(joint.range) == (jspec.lower, jspec.upper), jspec.name
        assert g1_model.dof_armature[joint.dofadr[0]] == jspec.armature, jspec.name


def test_official_mjcf_ranges_equal_the_constants(official_mjcf: Path, robot: RobotSpec) -> None:
    """The constants (not the file) set the model's ranges; this catches the two drifting apart."""
    spec = mujoco.MjSpec.from_file(str(official_mjcf))
    file_ranges = {j.name: tuple(j.range) for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE}
    assert list(file_ranges) == list(G1_JOINT_NAMES_SDK_ORDER)
    for jspec in robot.joints:
        assert file_ranges[jspec.name] == pytest.approx((jspec.lower, jspec.upper), abs=1e-12), jspec.name


def test_every_actuator_gain_and_limit(g1_model: mujoco.MjModel, robot: RobotSpec) -> None:
    soft_lo, soft_hi = robot.soft_lower, robot.soft_upper
    for i, jspec in enumerate(robot.joints):
        act = g1_model.actuator(jspec.name)
        assert act.id == i
        assert act.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT
        assert act.dyntype[0] == mujoco.mjtDyn.mjDYN_NONE
        assert act.gaintype[0] == mujoco.mjtGain.mjGAIN_FIXED
        assert act.biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE
        assert act.gear[0] == 1.0
        assert act.gainprm[0] == jspec.kp, jspec.name
        assert tuple(act.biasprm[:3]) == (0.0, -jspec.kp, -jspec.kd), jspec.name
        assert bool(g1_model.actuator_forcelimited[i])
        assert tuple(act.forcerange) == (-jspec.effort, jspec.effort)
        assert bool(g1_model.actuator_ctrllimited[i])
        assert tuple(act.ctrlrange) == (soft_lo[i], soft_hi[i]), jspec.name
        # soft limits: 0.9 of the hard range about its centre, inside the hard range
        assert jspec.lower < soft_lo[i] < soft_hi[i] < jspec.upper
        assert soft_hi[i] - soft_lo[i] == pytest.approx(0.9 * (jspec.upper - jspec.lower))


def test_gains_follow_the_armature_formula(robot: RobotSpec) -> None:
    """kp = J·ω², kd = 2·ζ·J·ω with ω = 2π·10 Hz, ζ = 2, scale = 0.25·effort/kp (reference table values)."""
    omega = 2.0 * math.pi * 10.0
    for jspec in robot.joints:
        assert jspec.kp == pytest.approx(jspec.armature * omega**2, rel=1e-12)
        assert jspec.kd == pytest.approx(2.0 * 2.0 * jspec.armature * omega, rel=1e-12)
        assert jspec.action_scale == pytest.approx(0.25 * jspec.effort / jspec.kp, rel=1e-12)
    # hand-checked against shared/reference/g1_interface.md (3-4 significant figures there)
    reference = {"5020": (14.25, 0.907), "7520-14": (40.18, 2.558), "7520-22": (99.10, 6.309), "4010": (16.78, 1.068)}
    for motor, (kp, kd) in reference.items():
        assert MOTORS[motor].kp == pytest.approx(kp, abs=0.01)
        assert MOTORS[motor].kd == pytest.approx(kd, abs=0.001)
    assert robot.joint("left_wrist_pitch_joint").action_scale == pytest.approx(0.0745, abs=5e-5)


def test_position_targets_beyond_the_soft_limits_are_clamped(g1_model: mujoco.MjModel, robot: RobotSpec) -> None:
    data = _reset_default(g1_model)
    knee = robot.joint_index("left_knee_joint")
    q = data.qpos[7 + knee]
    data.ctrl[knee] = robot.upper[knee] + 1.0  # far beyond the hard limit
    mujoco.mj_forward(g1_model, data)
    expected = np.clip(robot.kp[knee] * (robot.soft_upper[knee] - q), -robot.effort[knee], robot.effort[knee])
    assert data.actuator_force[knee] == pytest.approx(expected)
    assert expected == robot.effort[knee]  # and the torque is capped at the effort limit


# -- physics, sensors, scene ---------------------------------------------------------------------------------


def test_physics_settings(g1_model: mujoco.MjModel) -> None:
    settings = PhysicsSettings()
    opt = g1_model.opt
    assert opt.timestep == settings.timestep == 0.005
    assert opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert (opt.iterations, opt.ls_iterations) == (10, 20)
    assert opt.tolerance == settings.tolerance
    assert opt.impratio == settings.impratio
    np.testing.assert_array_equal(opt.gravity, [0.0, 0.0, -9.81])


def test_physics_settings_validate() -> None:
    with pytest.raises(ValueError, match="integrator"):
        PhysicsSettings(integrator="verlet")
    with pytest.raises(ValueError, match="timestep"):
        PhysicsSettings(timestep=0.0)


def test_sensor_names_dims_and_sites(g1_model: mujoco.MjModel) -> None:
    assert [g1_model.sensor(i).name for i in range(g1_model.nsensor)] == list(sensors.SENSOR_NAMES)
    pelvis_site = g1_model.site(sensors.PELVIS_IMU_SITE).id
    torso_site = g1_model.site(sensors.TORSO_IMU_SITE).id
    assert g1_model.body(int(g1_model.site_bodyid[pelvis_site])).name == "pelvis"
    assert g1_model.body(int(g1_model.site_bodyid[torso_site])).name == "torso_link"
    for sdef in sensors.G1_SENSORS:
        s = g1_model.sensor(sdef.name)
        assert s.dim[0] == sdef.dim, sdef.name
        if sdef.site:
            assert s.objtype[0] == mujoco.mjtObj.mjOBJ_SITE
            assert g1_model.site(int(s.objid[0])).name == sdef.site
        else:
            assert s.type[0] == mujoco.mjtSensor.mjSENS_CONTACT
            assert g1_model.body(int(s.refid[0])).name == sdef.foot_body
    assert (
        sensors.sensor_slice(g1_model, sensors.PELVIS_QUAT).stop
        - sensors.sensor_slice(g1_model, sensors.PELVIS_QUAT).start
        == 4
    )
    with pytest.raises(KeyError, match="imu_lin_vel"):
        sensors.sensor_slice(g1_model, "imu_lin_vel")  # the MJCF's own sensors are gone


def test_floor_scene(g1_model: mujoco.MjModel) -> None:
    floor = g1_model.geom(FLOOR_GEOM)
    assert floor.type[0] == mujoco.mjtGeom.mjGEOM_PLANE
    assert floor.bodyid[0] == 0
    assert g1_model.ntex >= 2
    assert g1_model.nlight >= 1


# -- default pose ----------------------------------------------------------------------------------------------


def test_default_pose_keyframe(g1_model: mujoco.MjModel, robot: RobotSpec) -> None:
    key = g1_model.key(DEFAULT_POSE_KEY)
    np.testing.assert_array_equal(key.qpos[7:], robot.default_pos)
    np.testing.assert_array_equal(key.qpos[3:7], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(key.ctrl, robot.default_pos)
    np.testing.assert_array_equal(key.qvel, np.zeros(g1_model.nv))
    height = key.qpos[2]
    assert 0.74 < height < 0.80, height
    print(f"default pelvis height {height:.6f} m")

    data = _reset_default(g1_model)
    assert lowest_collision_z(g1_model, data) == pytest.approx(0.0, abs=1e-12)  # touches, no penetration
    feet = [g for g in robot_collision_geoms(g1_model) if g1_model.geom_bodyid[g] in _foot_body_ids(g1_model)]
    assert lowest_collision_z(g1_model, data, np.array(feet)) == pytest.approx(0.0, abs=1e-12)  # with the soles
    # the default pose is inside the soft limits (a target the actuators can hold)
    assert np.all(robot.soft_lower <= robot.default_pos)
    assert np.all(robot.default_pos <= robot.soft_upper)


def _foot_body_ids(model: mujoco.MjModel) -> list[int]:
    return [model.body(name).id for name in sensors.FOOT_BODIES.values()]


def test_holding_the_default_pose_stays_finite_without_warnings(g1_model: mujoco.MjModel) -> None:
    data = _reset_default(g1_model)
    for _ in range(100):  # 0.5 s at 5 ms, ctrl = default pose
        mujoco.mj_step(g1_model, data)
    assert np.all(np.isfinite(data.qpos))
    assert np.all(np.isfinite(data.qacc))
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    # the soft hardware gains let the robot sag a little without a policy, but it is still standing
    assert data.qpos[2] > 0.70
    total_weight = mujoco.mj_getTotalmass(g1_model) * 9.81  # N
    for contact, force in (
        (sensors.LEFT_FOOT_CONTACT, sensors.LEFT_FOOT_FORCE),
        (sensors.RIGHT_FOOT_CONTACT, sensors.RIGHT_FOOT_FORCE),
    ):
        assert data.sensor(contact).data[0] > 0
        assert data.sensor(force).data[2] > 0.25 * total_weight  # the world pushes each foot up
    both = data.sensor(sensors.LEFT_FOOT_FORCE).data[2] + data.sensor(sensors.RIGHT_FOOT_FORCE).data[2]
    assert both == pytest.approx(total_weight, rel=0.25)
    # upright and still: the accelerometers read about +g on z, the orientation is near identity
    assert data.sensor(sensors.PELVIS_ACCEL).data[2] == pytest.approx(9.81, rel=0.25)
    assert abs(data.sensor(sensors.PELVIS_QUAT).data[0]) > 0.98


def test_feet_in_the_air_sense_no_contact(g1_model: mujoco.MjModel) -> None:
    data = _reset_default(g1_model)
    data.qpos[2] += 0.2  # lift the robot 20 cm
    mujoco.mj_forward(g1_model, data)
    for name in (
        sensors.LEFT_FOOT_CONTACT,
        sensors.RIGHT_FOOT_CONTACT,
        sensors.LEFT_FOOT_FORCE,
        sensors.RIGHT_FOOT_FORCE,
    ):
        np.testing.assert_array_equal(data.sensor(name).data, 0.0)


# -- variants and bad MJCFs ------------------------------------------------------------------------------------


def test_waist_locked_variant(waist_locked_model: mujoco.MjModel) -> None:
    robot = g1_robot_spec("g1_29dof_waist_locked")
    model = waist_locked_model
    assert (model.nu, model.nq, model.nv) == (27, 34, 33)
    assert _joint_names(model)[1:] == list(robot.joint_names)
    assert [model.actuator(i).name for i in range(model.nu)] == list(robot.joint_names)
    assert model.body_jntnum[model.body("waist_roll_link").id] == 0  # welded to waist_yaw_link
    assert model.body_jntnum[model.body("torso_link").id] == 0
    np.testing.assert_array_equal(model.key(DEFAULT_POSE_KEY).ctrl, robot.default_pos)


def test_mjcf_lacking_a_joint_names_it_and_the_file(mjcf_without_left_knee: Path) -> None:
    path = mjcf_without_left_knee
    with pytest.raises(MissingJointsError) as info:
        build_g1_spec(mjcf=path)
    assert info.value.missing == ("left_knee_joint",)
    assert "left_knee_joint" in str(info.value)
    assert str(path) in str(info.value)


def test_mjcf_in_another_joint_order_is_refused(edited_mjcf) -> None:
    def swap_hips(text: str) -> str:
        return (
            text.replace('"left_hip_pitch_joint"', '"tmp_joint"')
            .replace('"right_hip_pitch_joint"', '"left_hip_pitch_joint"')
            .replace('"tmp_joint"', '"right_hip_pitch_joint"')
        )

    path = edited_mjcf(swap_hips)
    with pytest.raises(JointOrderError, match="SDK order") as info:
        build_g1_spec(mjcf=path)
    assert info.value.index == 0
    assert str(path) in str(info.value)


def test_mjcf_with_an_unknown_joint_is_refused(edited_mjcf) -> None:
    def add_joint(text: str) -> str:
        anchor = '<joint name="left_wrist_yaw_joint" axis="0 0 1" range="-1.61443 1.61443"/>'
        return text.replace(anchor, anchor + '<joint name="left_thumb_joint" axis="1 0 0"/>')

    path = edited_mjcf(add_joint)
    with pytest.raises(UnexpectedJointsError, match="left_thumb_joint"):
        build_g1_spec(mjcf=path)
