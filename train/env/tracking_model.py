"""The G1 model the tracking env steps: sim/'s G1 plus the sensors the rewards and terminations read.

Rewards need world poses and velocities of the tracked bodies, the centre of mass and forbidden contacts for N envs
every step. Computing them in Python per env (mj_kinematics, mj_comPos) would cost more than the physics, so they
are MuJoCo sensors instead: computed in C inside ``mj_step`` on the physics threads and returned by the batched
backend as one (N, nsensordata) array.

MuJoCo evaluates sensors in mj_step before integrating, so after a control step of 4 substeps the sensor values
describe the state one substep (5 ms) before the final one. The actor observation never reads them (joint state,
base orientation and gyro come from qpos/qvel, exactly what deploy reads from the robot); rewards, terminations and
the privileged critic do, where a 5 ms lag is immaterial.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from g1stack.contract.robot_spec import RobotSpec
from g1stack.sim.g1_model import ROOT_BODY, G1Indices, build_g1_spec
from g1stack.sim.physics import PhysicsSettings
from g1stack.train.env.physics import physics_only_model

TRACKED_BODIES: tuple[str, ...] = (
    "pelvis",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "torso_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_yaw_link",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_yaw_link",
)
"""The 14 bodies the BeyondMimic-family trackers track (algorithms.md §1a)."""

END_EFFECTORS: tuple[str, ...] = (
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
)
"""Hands and feet: DeepMimic's end-effector term and the end-effector height termination."""

ALLOWED_CONTACT_BODIES: tuple[str, ...] = (
    "left_ankle_pitch_link",
    "left_ankle_roll_link",
    "right_ankle_pitch_link",
    "right_ankle_roll_link",
    "left_wrist_roll_link",
    "left_wrist_pitch_link",
    "left_wrist_yaw_link",
    "right_wrist_roll_link",
    "right_wrist_pitch_link",
    "right_wrist_yaw_link",
)
"""Bodies allowed to touch the floor (feet, hands); any other body's contact is a forbidden contact (BM)."""

_FOUND = 1 << 0  # contact sensor data="found"
_REDUCE_NETFORCE = 3


@dataclass(frozen=True)
class SensorLayout:
    """Where the tracking sensors sit in ``sensordata`` (column indices)."""

    body_pos: np.ndarray
    """Shape: (B, 3)."""
    body_quat: np.ndarray
    """Shape: (B, 4)."""
    body_lin_vel: np.ndarray
    """Shape: (B, 3)."""
    body_ang_vel: np.ndarray
    """Shape: (B, 3)."""
    com_pos: np.ndarray
    """Shape: (3,)."""
    forbidden_contacts: np.ndarray
    """One column per non-allowed body: number of its contacts with the world. Shape: (C,)."""


@dataclass(frozen=True)
class TrackingModel:
    """The compiled model with its indices and sensor layout."""

    model: mujoco.MjModel
    idx: G1Indices
    sensors: SensorLayout
    body_names: tuple[str, ...]
    """Tracked bodies, in the order of the body sensor arrays."""
    body_ids: np.ndarray
    """MuJoCo ids of the tracked bodies. Shape: (B,)."""


def _columns(model: mujoco.MjModel, name: str) -> np.ndarray:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if sid < 0:
        raise KeyError(f"the tracking model has no sensor {name!r}")
    adr, dim = int(model.sensor_adr[sid]), int(model.sensor_dim[sid])
    return np.arange(adr, adr + dim)


def build_tracking_model(
    robot: RobotSpec | None = None,
    body_names: Sequence[str] = TRACKED_BODIES,
    physics: PhysicsSettings | None = None,
) -> TrackingModel:
    """The G1 with frame sensors on ``body_names``, a centre-of-mass sensor and forbidden-contact sensors."""
    spec = build_g1_spec(robot, physics=physics)
    bodies = {b.name for b in spec.bodies}
    missing = [b for b in body_names if b not in bodies]
    if missing:
        raise KeyError(f"the G1 model has no bodies {missing}; it has {sorted(bodies)}")
    kinds = (
        ("pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
        ("quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
        ("linvel", mujoco.mjtSensor.mjSENS_FRAMELINVEL),
        ("angvel", mujoco.mjtSensor.mjSENS_FRAMEANGVEL),
    )
    # Kind-major order (every body's position, then every body's orientation, …): each kind is one contiguous
    # block of sensordata, which the env reads as an (N, B, k) view instead of gathering columns.
    for suffix, kind in kinds:
        for body in body_names:
            s = spec.add_sensor(name=f"track_{body}_{suffix}", type=kind)
            s.objtype = mujoco.mjtObj.mjOBJ_XBODY  # the body frame (what clips store), not its inertial frame
            s.objname = body
    com = spec.add_sensor(name="track_com", type=mujoco.mjtSensor.mjSENS_SUBTREECOM)
    com.objtype = mujoco.mjtObj.mjOBJ_BODY
    com.objname = ROOT_BODY
    robot_bodies = [b.name for b in spec.bodies if b.name and b.name != "world"]
    forbidden = [b for b in robot_bodies if b not in ALLOWED_CONTACT_BODIES]
    for body in forbidden:
        s = spec.add_sensor(name=f"contact_{body}", type=mujoco.mjtSensor.mjSENS_CONTACT)
        s.objtype = mujoco.mjtObj.mjOBJ_BODY
        s.objname = "world"
        s.reftype = mujoco.mjtObj.mjOBJ_BODY
        s.refname = body
        s.intprm[:3] = [_FOUND, _REDUCE_NETFORCE, 1]
    model = physics_only_model(spec)  # ~80 kB instead of ~76 MB per env copy, identical dynamics
    idx = G1Indices.from_model(model, robot)

    def stack(suffix: str) -> np.ndarray:
        return np.stack([_columns(model, f"track_{b}_{suffix}") for b in body_names])

    layout = SensorLayout(
        body_pos=stack("pos"),
        body_quat=stack("quat"),
        body_lin_vel=stack("linvel"),
        body_ang_vel=stack("angvel"),
        com_pos=_columns(model, "track_com"),
        forbidden_contacts=np.concatenate([_columns(model, f"contact_{b}") for b in forbidden]),
    )
    ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in body_names], dtype=np.int64)
    return TrackingModel(model=model, idx=idx, sensors=layout, body_names=tuple(body_names), body_ids=ids)
