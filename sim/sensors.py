"""The sensors of the simulated G1: two IMUs and foot contact, with their names, sizes, frames and units.

The official MJCF's own sensors are replaced by these (see :func:`add_g1_sensors`), so every consumer reads
sensors by one of the names below: ``data.sensor(PELVIS_GYRO).data``, shape ``(3,)``.

The pelvis IMU mirrors the robot's main IMU (``LowState_.imu_state``); the torso IMU mirrors the secondary IMU
(``rt/secondary_imu``). Both sites carry no rotation relative to their bodies in the official MJCF, so the
sensor frames are the pelvis and torso body frames (x forward, y left, z up).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import mujoco

PELVIS_IMU_SITE = "imu_in_pelvis"
"""Site of the main IMU in the official MJCF (body ``pelvis``)."""
TORSO_IMU_SITE = "imu_in_torso"
"""Site of the secondary IMU in the official MJCF (body ``torso_link``)."""
FOOT_BODIES: dict[str, str] = {"left": "left_ankle_roll_link", "right": "right_ankle_roll_link"}
"""Body holding each foot's collision capsules, by side."""

PELVIS_GYRO = "pelvis_imu_gyro"
PELVIS_ACCEL = "pelvis_imu_accel"
PELVIS_QUAT = "pelvis_imu_quat"
PELVIS_LINVEL = "pelvis_imu_linvel"
TORSO_GYRO = "torso_imu_gyro"
TORSO_ACCEL = "torso_imu_accel"
TORSO_QUAT = "torso_imu_quat"
LEFT_FOOT_CONTACT = "left_foot_contact"
RIGHT_FOOT_CONTACT = "right_foot_contact"
LEFT_FOOT_FORCE = "left_foot_force"
RIGHT_FOOT_FORCE = "right_foot_force"

# Contact-sensor parameters (mjModel.sensor_intprm = [data fields bitmask, reduction, number of matches]).
_CONTACT_FOUND = 1 << 0  # data="found": number of matching contacts
_CONTACT_FORCE = 1 << 1  # data="force": contact force, 3 values
_REDUCE_NETFORCE = 3  # reduce="netforce": one match holding the sum over all matching contacts, world frame


@dataclass(frozen=True)
class SensorDef:
    """One sensor g1stack adds to the G1 model."""

    name: str
    kind: str
    """MuJoCo sensor type: gyro, accelerometer, framequat, velocimeter or contact."""
    dim: int
    """Number of values in ``data.sensordata``."""
    unit: str
    frame: str
    description: str
    site: str = ""
    """Site the sensor sits at (IMU sensors)."""
    foot_body: str = ""
    """Foot body whose contacts with the world are summed (contact sensors)."""


G1_SENSORS: tuple[SensorDef, ...] = (
    SensorDef(PELVIS_GYRO, "gyro", 3, "rad/s", "pelvis IMU", "angular velocity", site=PELVIS_IMU_SITE),
    SensorDef(
        PELVIS_ACCEL,
        "accelerometer",
        3,
        "m/s²",
        "pelvis IMU",
        "specific force (includes gravity: +9.81 on z when still and upright, like the real IMU)",
        site=PELVIS_IMU_SITE,
    ),
    SensorDef(
        PELVIS_QUAT,
        "framequat",
        4,
        "unit quaternion (w, x, y, z)",
        "pelvis IMU in world",
        "orientation (same convention as LowState_.imu_state.quaternion)",
        site=PELVIS_IMU_SITE,
    ),
    SensorDef(
        PELVIS_LINVEL,
        "velocimeter",
        3,
        "m/s",
        "pelvis IMU",
        "linear velocity (privileged: the real robot has no such sensor)",
        site=PELVIS_IMU_SITE,
    ),
    SensorDef(TORSO_GYRO, "gyro", 3, "rad/s", "torso IMU", "angular velocity", site=TORSO_IMU_SITE),
    SensorDef(
        TORSO_ACCEL, "accelerometer", 3, "m/s²", "torso IMU", "specific force (includes gravity)", site=TORSO_IMU_SITE
    ),
    SensorDef(
        TORSO_QUAT,
        "framequat",
        4,
        "unit quaternion (w, x, y, z)",
        "torso IMU in world",
        "orientation",
        site=TORSO_IMU_SITE,
    ),
    *(
        SensorDef(
            name,
            "contact",
            1,
            "count",
            "—",
            f"number of contact points between the {side} foot and the world (floor, terrain); 0 = in the air",
            foot_body=FOOT_BODIES[side],
        )
        for side, name in (("left", LEFT_FOOT_CONTACT), ("right", RIGHT_FOOT_CONTACT))
    ),
    *(
        SensorDef(
            name,
            "contact",
            3,
            "N",
            "world",
            f"net contact force of the world on the {side} foot (+z ≈ the weight it carries when standing)",
            foot_body=FOOT_BODIES[side],
        )
        for side, name in (("left", LEFT_FOOT_FORCE), ("right", RIGHT_FOOT_FORCE))
    ),
)
"""Every sensor of the G1 model, in ``sensordata`` order."""

SENSOR_NAMES: tuple[str, ...] = tuple(s.name for s in G1_SENSORS)


def add_g1_sensors(spec: mujoco.MjSpec) -> None:
    """Delete the MJCF's own sensors and add :data:`G1_SENSORS` (in place).

    Raises KeyError naming the site or body when the MJCF lacks one the sensors need.
    """
    import mujoco

    for sensor in list(spec.sensors):
        spec.delete(sensor)
    sites = {s.name for s in spec.sites}
    bodies = {b.name for b in spec.bodies}
    for sdef in G1_SENSORS:
        sensor = spec.add_sensor(name=sdef.name)
        if sdef.kind == "contact":
            if sdef.foot_body not in bodies:
                raise KeyError(f"sensor {sdef.name!r} needs body {sdef.foot_body!r}, which the MJCF lacks")
            sensor.type = mujoco.mjtSensor.mjSENS_CONTACT
            # Primary object: the world body (its geoms: the floor and any static terrain); secondary: the foot.
            # With this order the reported force is the world's force on the foot.
            sensor.objtype = mujoco.mjtObj.mjOBJ_BODY
            sensor.objname = "world"
            sensor.reftype = mujoco.mjtObj.mjOBJ_BODY
            sensor.refname = sdef.foot_body
            field = _CONTACT_FOUND if sdef.dim == 1 else _CONTACT_FORCE
            sensor.intprm[:3] = [field, _REDUCE_NETFORCE, 1]
            continue
        if sdef.site not in sites:
            raise KeyError(f"sensor {sdef.name!r} needs site {sdef.site!r}, which the MJCF lacks")
        sensor.type = {
            "gyro": mujoco.mjtSensor.mjSENS_GYRO,
            "accelerometer": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
            "framequat": mujoco.mjtSensor.mjSENS_FRAMEQUAT,
            "velocimeter": mujoco.mjtSensor.mjSENS_VELOCIMETER,
        }[sdef.kind]
        sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
        sensor.objname = sdef.site
        if sdef.kind == "framequat":
            sensor.reftype = mujoco.mjtObj.mjOBJ_UNKNOWN  # relative to the world frame


def sensor_slice(model: mujoco.MjModel, name: str) -> slice:
    """Where sensor ``name`` sits in ``data.sensordata``; KeyError naming the known sensors if absent."""
    import mujoco

    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if sid < 0:
        known = [model.sensor(i).name for i in range(model.nsensor)]
        raise KeyError(f"the model has no sensor {name!r}; it has {', '.join(known)}")
    adr = int(model.sensor_adr[sid])
    return slice(adr, adr + int(model.sensor_dim[sid]))
