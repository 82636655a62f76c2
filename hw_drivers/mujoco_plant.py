"""MuJoCoPlant: the full MuJoCo G1 of ``g1stack.sim`` behind the Plant protocol, for simulated devices.

The motor law of :mod:`g1stack.hw_drivers.plant` is computed by MuJoCo itself, at every physics step, from the
latest command. Each joint's position actuator (``force = gain·ctrl + b0 + b1·q + b2·q̇``) is re-parametrised on
every :meth:`MuJoCoPlant.set_motor_command`::

    gain = kp,  ctrl = q*,  b0 = tau + kd·dq*,  b1 = −kp,  b2 = −kd
    ⇒ force = tau + kp·(q* − q) + kd·(dq* − q̇),  clipped by the actuator forcerange = ±effort

so the whole sum (feed-forward included) is clipped to ±effort exactly as a motor driver saturates, and the
kd term is integrated implicitly by ``implicitfast`` (stable with stiff gains at 5 ms). Nothing is clamped to
the soft joint limits here: the G1 model's ``ctrlrange`` (the soft limits, a training-side rule) is disabled in
the plant's copy of the model, because a real motor accepts any target; the HAL clamps targets to the hard
limits before they are sent, and the model's joint ranges (the hard limits) stop the links physically.

Joints of the G1 that no device drives (``joint_names`` is a subset) hold the default pose with the hardware
kp/kd of :mod:`g1stack.contract` — on a fixed-base test stand that is how the rest of the robot behaves. Driven
joints start passive (zero gains, zero torque), like motors that are powered but not yet commanded.

Holding the robot (``hold``):

- ``"fixed"``: the pelvis is welded to the world (a MuJoCo weld equality, stiff: solref 10 ms, solimp
  0.999–0.9999; with every joint swinging ±0.3 rad at 1.6 Hz it moves < 0.5 mm) at the default pose raised by
  ``fixed_lift`` so the feet swing clear of the floor — a robot on a test stand, for hardware-in-the-loop tests.
  By default the stand is also counterbalanced (links weightless; the IMU still reads +g) and the links do not
  collide with each other, so a bus test's command moves each joint by what it asks: with the soft 10 Hz
  hardware gains gravity alone leaves 0.05–0.1 rad of sag on a hanging arm, and an arm stepped inward stops on
  the hip. ``gravity_compensation`` / ``self_collision`` turn either back on.
- ``"band"``: an elastic band, as in Unitree's simulator: a spring-damper force on the pelvis (or ``band.body``:
  ``torso_link`` is where Unitree's simulator hooks the G1) toward a point above its standing position,
  ``F = k·(p* − p) − c·v`` (translation only, applied at that body's centre of mass). :meth:`MuJoCoPlant.set_band`
  releases or re-attaches it; ``band.release_after_s`` releases it by itself after the first command with a gain.
- ``"none"``: free; the robot stands on the floor in the default pose and falls unless controlled.

Model perturbation (``perturbation``, a :class:`ModelPerturbation`): a robot that differs from the nominal model
the policy was trained on — heavier links, other foot friction, weaker or stiffer motors — for sim2sim checks on
randomisation the policy never saw. The identity perturbation (the default) changes nothing.

The plant starts in the ``default_pose`` keyframe (upright, the default joint pose, soles on the floor).

It stays one module past ~600 lines on purpose: the motor law, the hold modes and the perturbation all edit the
one MuJoCo model and data of the plant under its one lock, and ``make_g1_plant`` is its only builder.
"""

from __future__ import annotations

import copy
import functools
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated

import mujoco
import numpy as np

from g1stack.contract.dataclass_io import NON_NEGATIVE, POSITIVE, Range, check_fields
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.hw_drivers.plant import joint_positions
from g1stack.hw_drivers.types import HardwareError
from g1stack.sim.g1_model import DEFAULT_POSE_KEY, ROOT_BODY, G1Indices, build_g1_spec, robot_collision_geoms
from g1stack.sim.sensors import FOOT_BODIES, PELVIS_ACCEL, PELVIS_GYRO, PELVIS_LINVEL, PELVIS_QUAT, sensor_slice

HOLDS = ("fixed", "band", "none")

_WELD_NAME = "g1stack_pelvis_fixed"
# Weld stiffness: a 10 ms time constant (2 physics steps, the stiffest MuJoCo integrates stably) and an impedance
# close to a hard constraint; measured 0.45 mm pelvis motion with every joint swinging ±0.3 rad at 1.6 Hz
# (solimp 0.99–0.999 gave 2.3 mm).
_WELD_SOLREF = (0.01, 1.0)
_WELD_SOLIMP = (0.999, 0.9999, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class BandConfig:
    """The elastic band of ``hold="band"``: ``F = stiffness·(p* − p) − damping·v`` on ``body``, world frame."""

    stiffness: Annotated[float, Range(ge=0.0, unit="N/m")] = 1000.0
    """N/m. 1000 N/m carries the 33 kg robot's weight at 0.33 m of stretch."""
    damping: Annotated[float, Range(ge=0.0, unit="N·s/m")] = 200.0
    """N·s/m (≈ 0.55 of critical damping for the whole robot's mass on this spring)."""
    height: Annotated[float | None, Range(gt=0.0, unit="m")] = None
    """Height of the anchor point p*, m above the floor (default: the standing pelvis height + ``lift``)."""
    lift: Annotated[float, Range(unit="m")] = 0.05
    """When ``height`` is None: how far above the standing pelvis height the anchor sits, m."""
    body: str = ROOT_BODY
    """The body the band pulls, at its centre of mass (p, v: that point's position and velocity). The pelvis (the
    sim backend's band, for a robot whose joints are held) or ``torso_link``, where Unitree's simulator hooks its
    G1: a robot whose motors are passive hangs from the torso with its legs below, where from the pelvis its upper
    body tips over. With a body other than the pelvis, ``height`` defaults to that body's standing height + lift."""
    release_after_s: Annotated[float | None, Range(ge=0.0, unit="s")] = None
    """Release the band this long after the first motor command with any gain (kp or kd > 0), s of simulated
    time: the robot hangs while its controller damps and stands it up, then stands on its own. None: never."""

    def __post_init__(self) -> None:
        check_fields(self, lambda name, message: ValueError(f"band {name}: {message}"))
        if not isinstance(self.body, str) or not self.body:
            raise ValueError(f"band body must be a body name, got {self.body!r}")


@dataclass(frozen=True)
class SensorNoise:
    """Zero-mean Gaussian noise added to what the plant reports (standard deviations; 0 = exact)."""

    joint_pos_std: Annotated[float, Range(ge=0.0, unit="rad")] = 0.0
    """rad."""
    joint_vel_std: Annotated[float, Range(ge=0.0, unit="rad/s")] = 0.0
    """rad/s."""
    gyro_std: Annotated[float, Range(ge=0.0, unit="rad/s")] = 0.0
    """rad/s, per axis."""
    accel_std: Annotated[float, Range(ge=0.0, unit="m/s²")] = 0.0
    """m/s², per axis."""
    quat_std: Annotated[float, Range(ge=0.0, unit="rad")] = 0.0
    """rad: the reported orientation is rotated by a random small rotation with this std per axis."""

    def __post_init__(self) -> None:
        check_fields(self, lambda name, message: ValueError(f"sensor noise {name}: {message}"))

    @property
    def any(self) -> bool:
        return any((self.joint_pos_std, self.joint_vel_std, self.gyro_std, self.accel_std, self.quat_std))


@dataclass(frozen=True)
class ModelPerturbation:
    """How the simulated robot differs from the nominal model (1.0 / None everywhere: not at all).

    Written into the plant's own model copy once, at construction. The gains and the torque limit act on the motor
    law: a command with kp, kd is applied as kp·kp_scale, kd·kd_scale and clipped to ±effort·effort_scale — what a
    motor whose real gains or strength differ from the nominal ones does.
    """

    mass_scale: Annotated[float, POSITIVE] = 1.0
    """Multiplier of every robot body's mass and rotational inertia (a uniform density change), dimensionless."""
    foot_friction: Annotated[float | None, NON_NEGATIVE] = None
    """Sliding friction coefficient of the foot collision geoms, ABSOLUTE (dimensionless, as the training
    randomisation's ``friction``); the feet get the highest contact priority so MuJoCo uses it rather than
    max(floor, foot). None: the model's."""
    kp_scale: Annotated[float, POSITIVE] = 1.0
    """Multiplier of the stiffness every motor applies (commanded kp and the undriven joints' kp), dimensionless."""
    kd_scale: Annotated[float, POSITIVE] = 1.0
    """Multiplier of the damping every motor applies (commanded kd and the undriven joints' kd), dimensionless."""
    effort_scale: Annotated[float, POSITIVE] = 1.0
    """Multiplier of every actuator's torque limit ±effort (motor strength), dimensionless."""

    def __post_init__(self) -> None:
        check_fields(self, lambda name, message: ValueError(f"perturbation {name}: {message}"))

    @property
    def is_identity(self) -> bool:
        """True when the perturbation changes nothing."""
        scales = (self.mass_scale, self.kp_scale, self.kd_scale, self.effort_scale)
        return self.foot_friction is None and all(s == 1.0 for s in scales)


@dataclass(frozen=True)
class PlantConfig:
    """How :func:`make_g1_plant` builds a MuJoCoPlant."""

    hold: str = "fixed"
    """``"fixed"`` (pelvis welded in the air), ``"band"`` (elastic band) or ``"none"`` (free)."""
    fixed_lift: Annotated[float, Range(ge=0.0, unit="m")] = 0.3
    """``hold="fixed"``: the pelvis is pinned this far above its standing height, m, so the feet swing clear."""
    band: BandConfig = field(default_factory=BandConfig)
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 0
    """Seed of the sensor noise."""
    gravity_compensation: bool | None = None
    """Make the links weightless (MuJoCo ``body_gravcomp`` = 1; the IMU still reads gravity). None: only for
    ``hold="fixed"``, a counterbalanced test stand on which a command moves a joint by what it asks, without
    the 0.05–0.1 rad gravity sag the soft 10 Hz hardware gains leave on a hanging arm."""
    self_collision: bool | None = None
    """Collide the robot's links with each other (the floor always collides). None: not for ``hold="fixed"``
    (on the stand, bus tests step every joint at once and an arm stepped inward would stop on the hip), yes
    otherwise (as in training)."""
    perturbation: ModelPerturbation = field(default_factory=ModelPerturbation)
    """Mass, foot friction, motor gains and strength differing from the nominal model (default: none)."""

    @property
    def weightless(self) -> bool:
        return self.hold == "fixed" if self.gravity_compensation is None else self.gravity_compensation

    @property
    def links_collide(self) -> bool:
        return self.hold != "fixed" if self.self_collision is None else self.self_collision

    def __post_init__(self) -> None:
        if self.hold not in HOLDS:
            raise ValueError(f"unknown hold {self.hold!r}; known: {', '.join(HOLDS)}")
        check_fields(self)
        if not isinstance(self.perturbation, ModelPerturbation):
            raise ValueError(f"perturbation must be a ModelPerturbation, got {type(self.perturbation).__name__}")


@functools.lru_cache(maxsize=4)
def _base_model(variant: str) -> mujoco.MjModel:
    """The compiled G1 of ``variant`` with an (inactive) pelvis weld added; shared, never modified (copy it)."""
    spec = build_g1_spec(g1_robot_spec(variant))
    spec.add_equality(
        name=_WELD_NAME,
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=ROOT_BODY,  # body2 omitted: the world
        active=0,
        # anchor (3), relpose pos (3) + quat (4), torquescale, …: a zero quaternion asks the compiler for the
        # relative pose at qpos0; the plant overwrites it with the pose it pins.
        data=[0.0] * 10 + [1.0, 0.0],
        solref=list(_WELD_SOLREF),
        solimp=list(_WELD_SOLIMP),
    )
    # MuJoCo computes gravity compensation only when a body had it at compile time (mjModel.ngravcomp > 0):
    # compile with it on, and plants that are not weightless switch it off in their copy.
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    return spec.compile()


_base_model_lock = threading.Lock()


def g1_plant_model(variant: str = "g1_29dof") -> mujoco.MjModel:
    """A private copy of the plant's G1 model (compiled once per variant and process, then copied: ~50 ms)."""
    with _base_model_lock:
        base = _base_model(variant)
    return copy.deepcopy(base)


class MuJoCoPlant:
    """The MuJoCo G1 as a Plant: per-joint motor commands in, joint state and pelvis IMU out. Thread-safe.

    Args:
        model: a G1 model from :func:`g1_plant_model` (this plant's own copy: its actuator parameters are
            rewritten on every command).
        robot: the RobotSpec of the model's variant.
        joint_names: the joints devices drive (default: all of the variant's), in the order of every per-joint
            array of this plant.
        config: hold, band, noise (see :class:`PlantConfig`).

    Attributes:
        model, data: the MuJoCo model and data; hold ``lock`` while touching them from another thread.
        cmd_q, cmd_dq, cmd_kp, cmd_kd, cmd_tau: the latest command per driven joint. Shape: (n,).
        effort: torque limit per driven joint, N·m. Shape: (n,).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot: RobotSpec,
        joint_names: tuple[str, ...] | None = None,
        config: PlantConfig | None = None,
    ) -> None:
        self.config = config if config is not None else PlantConfig()
        self.robot = robot
        self.model = model
        self.data = mujoco.MjData(model)
        self.dt = float(model.opt.timestep)
        self.joint_names = tuple(joint_names) if joint_names is not None else robot.joint_names
        unknown = [n for n in self.joint_names if n not in robot.joint_names]
        if unknown:
            raise HardwareError(
                f"the {robot.variant} plant has no joint(s) {unknown}; it has {list(robot.joint_names)}"
            )
        if len(set(self.joint_names)) != len(self.joint_names):
            raise HardwareError(f"duplicate joint names in {self.joint_names}")
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self.lock = threading.RLock()  # re-entrant: step callbacks may call set_motor_command under the lock

        idx = G1Indices.from_model(model, robot)
        self._indices = idx
        robot_idx = np.array([robot.joint_index(n) for n in self.joint_names], dtype=np.int64)
        self._act = idx.actuator_ids[robot_idx]
        self._qadr = idx.qpos_adr[robot_idx]
        self._vadr = idx.qvel_adr[robot_idx]
        self._root_q, self._root_v = idx.root_qpos_adr, idx.root_qvel_adr
        self._pelvis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
        self._weld = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, _WELD_NAME)
        if self._weld < 0:
            raise HardwareError("MuJoCoPlant needs a model from g1_plant_model() (it carries the pelvis weld)")
        self._key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, DEFAULT_POSE_KEY)
        self._s_quat = sensor_slice(model, PELVIS_QUAT)
        self._s_gyro = sensor_slice(model, PELVIS_GYRO)
        self._s_accel = sensor_slice(model, PELVIS_ACCEL)
        self._s_linvel = sensor_slice(model, PELVIS_LINVEL)

        # A motor accepts any target: no clamping of ctrl to the soft limits (see the module docstring).
        model.actuator_ctrllimited[:] = 0
        model.body_gravcomp[1:] = 1.0 if self.config.weightless else 0.0  # every body but the world
        if not self.config.links_collide:
            # Robot geoms: contype 2, conaffinity 0 → no robot–robot pair; world geoms also accept type 2, so the
            # feet still meet the floor. (Pairs collide when contype₁ & conaffinity₂ or contype₂ & conaffinity₁.)
            robot_geoms = robot_collision_geoms(model)
            model.geom_contype[robot_geoms] = 2
            model.geom_conaffinity[robot_geoms] = 0
            world = model.geom_bodyid == 0
            model.geom_conaffinity[world] |= 2
        perturbation = self.config.perturbation
        self._kp_scale, self._kd_scale = perturbation.kp_scale, perturbation.kd_scale
        if not perturbation.is_identity:
            _perturb_model(model, self.data, perturbation)
        # The hardware kp/kd the model was built with, as the (perturbed) motors apply them: b1 = −kp, b2 = −kd.
        self._hw_gainprm = model.actuator_gainprm[:, 0] * self._kp_scale
        self._hw_biasprm = model.actuator_biasprm[:, :3] * np.array([1.0, self._kp_scale, self._kd_scale])
        self.effort = model.actuator_forcerange[self._act, 1].copy()
        n = len(self.joint_names)
        self.cmd_q, self.cmd_dq = np.zeros(n), np.zeros(n)
        self.cmd_kp, self.cmd_kd, self.cmd_tau = np.zeros(n), np.zeros(n), np.zeros(n)
        self._callbacks: list[Callable[[float], None]] = []
        self._rng = np.random.default_rng(self.config.seed)
        self._warmstart = np.zeros(model.nv)
        self._fresh_sensors = False  # data.sensordata matches the current qpos/qvel
        self._band_anchor = np.zeros(3)
        self._band_force = np.zeros(3)
        self._band_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.config.band.body)
        if self._band_body < 0:
            raise HardwareError(f"band body {self.config.band.body!r} is not a body of the {robot.variant} model")
        self._band_at_root = self._band_body == self._pelvis
        self._band_vel = np.zeros(6)
        self._band_release_at: float | None = None
        self.band_released_at: float | None = None
        """Simulated time the band was released, s (None: still attached, or never had one)."""
        self._band_on = self.config.hold == "band"
        self.reset()

    # -- state ---------------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the default pose at t = 0 (hold applied), driven joints passive, commands cleared."""
        with self.lock:
            model, data = self.model, self.data
            mujoco.mj_resetDataKeyframe(model, data, self._key)
            # Undriven joints hold the default pose with the hardware gains the model was built with.
            model.actuator_gainprm[:, 0] = self._hw_gainprm
            model.actuator_biasprm[:, :3] = self._hw_biasprm
            for a in (self.cmd_dq, self.cmd_kp, self.cmd_kd, self.cmd_tau):
                a[:] = 0.0
            # The default pose is where a passive driven joint starts; its (unused) target starts there too.
            self.cmd_q[:] = data.qpos[self._qadr]
            self._apply(np.arange(len(self.joint_names)))
            hold = self.config.hold
            root = slice(self._root_q, self._root_q + 3)
            standing = data.qpos[root].copy()
            data.eq_active[self._weld] = hold == "fixed"
            if hold == "fixed":
                data.qpos[self._root_q + 2] += self.config.fixed_lift
                pos = data.qpos[root]
                # Weld of body1 = pelvis to body2 = world: relpose is the world's pose in the pelvis frame, i.e.
                # the inverse of the pinned pelvis pose (upright: position −p, identity rotation).
                model.eq_data[self._weld, 0:3] = 0.0
                model.eq_data[self._weld, 3:6] = -pos
                model.eq_data[self._weld, 6:10] = data.qpos[self._root_q + 3 : self._root_q + 7]
            band = self.config.band
            if not self._band_at_root:  # the body's standing centre of mass, at the keyframe
                mujoco.mj_forward(model, data)
                standing = data.xipos[self._band_body].copy()
            height = band.height if band.height is not None else standing[2] + band.lift
            self._band_anchor[:] = (standing[0], standing[1], height)
            data.xfrc_applied[:] = 0.0
            self._band_on = hold == "band"  # a released band is attached again
            self._band_release_at = self.band_released_at = None
            mujoco.mj_forward(model, data)
            self._fresh_sensors = True

    @property
    def time(self) -> float:
        """Simulated time since start, s."""
        return float(self.data.time)

    @property
    def hold(self) -> str:
        return self.config.hold

    @property
    def band_enabled(self) -> bool:
        """Whether the elastic band pulls now (``hold="band"`` until :meth:`set_band` releases it)."""
        return self._band_on

    def set_band(self, enabled: bool) -> None:
        """Release (False) or re-attach (True) the elastic band of a ``hold="band"`` plant, from the next step on.

        Unitree's simulator toggles its band from the keyboard the same way: hang the robot in the band while the
        controller starts, then let it stand on its own. HardwareError on a plant held otherwise.
        """
        if self.config.hold != "band":
            raise HardwareError(f"the plant is held {self.config.hold!r}: only hold='band' has a band to release")
        with self.lock:
            self._band_on = bool(enabled)
            self._band_release_at = None
            self.band_released_at = None if self._band_on else float(self.data.time)
            if not self._band_on:
                self.data.xfrc_applied[self._band_body, :3] = 0.0

    @property
    def band_anchor(self) -> np.ndarray:
        """The point the band pulls the pelvis toward, world frame, m. Shape: (3,)."""
        return self._band_anchor.copy()

    def joint_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        return joint_positions(self._index, names)

    # -- commands ------------------------------------------------------------------------------------------

    def set_motor_command(
        self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray
    ) -> None:
        """Latest joint-side command for joints ``idx`` (rad, rad/s, N·m/rad, N·m·s/rad, N·m); held until the next.

        Takes effect from the next physics step on; the torque is recomputed from it at every step.
        """
        with self.lock:
            self.cmd_q[idx], self.cmd_dq[idx] = q, dq
            self.cmd_kp[idx], self.cmd_kd[idx], self.cmd_tau[idx] = kp, kd, tau
            self._apply(idx)
            self._fresh_sensors = False  # the accelerometer depends on the actuator forces
            release = self.config.band.release_after_s
            armed = self._band_on and self._band_release_at is None
            # the controller took over: the band lets go ``release`` s from now
            if armed and release is not None and (np.any(np.asarray(kp) > 0.0) or np.any(np.asarray(kd) > 0.0)):
                self._band_release_at = float(self.data.time) + release

    def _apply(self, idx: np.ndarray) -> None:
        """Write the commands of joints ``idx`` into their actuators (lock held)."""
        model, a = self.model, self._act[idx]
        kp, kd = self.cmd_kp[idx] * self._kp_scale, self.cmd_kd[idx] * self._kd_scale  # the motors' real gains
        model.actuator_gainprm[a, 0] = kp
        model.actuator_biasprm[a, 0] = self.cmd_tau[idx] + kd * self.cmd_dq[idx]
        model.actuator_biasprm[a, 1] = -kp
        model.actuator_biasprm[a, 2] = -kd
        self.data.ctrl[a] = self.cmd_q[idx]

    def add_step_callback(self, callback: Callable[[float], None]) -> None:
        """Call ``callback(t)`` before every physics step, t = the simulated time the step starts at, s.

        Runs with the plant's lock held, on whichever thread steps the plant (latency rings use it to release
        commands at the right step). It must be quick and must not raise.
        """
        with self.lock:
            self._callbacks.append(callback)

    def remove_step_callback(self, callback: Callable[[float], None]) -> None:
        with self.lock:
            if callback in self._callbacks:
                self._callbacks.remove(callback)

    # -- physics -------------------------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of ``dt`` (the lock is released between steps)."""
        model, data = self.model, self.data
        band = self.config.band
        lin = slice(self._root_v, self._root_v + 3)
        pos = slice(self._root_q, self._root_q + 3)
        for _ in range(n):
            with self.lock:
                for callback in self._callbacks:
                    callback(float(data.time))
                if self._band_release_at is not None and data.time >= self._band_release_at:
                    self.set_band(False)
                if self._band_on:  # read under the lock: set_band may release it between two steps
                    f = self._band_force
                    if self._band_at_root:
                        np.subtract(self._band_anchor, data.qpos[pos], out=f)
                        f *= band.stiffness
                        f -= band.damping * data.qvel[lin]
                    else:  # the body's centre of mass, from the last step's kinematics (one step behind qpos)
                        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, self._band_body,
                                                 self._band_vel, 0)  # fmt: skip
                        np.subtract(self._band_anchor, data.xipos[self._band_body], out=f)
                        f *= band.stiffness
                        f -= band.damping * self._band_vel[3:]
                    data.xfrc_applied[self._band_body, :3] = f
                mujoco.mj_step(model, data)
                self._fresh_sensors = False

    def _forward_sensors(self) -> None:
        """Recompute sensordata for the current state (lock held) without perturbing the next step.

        After mj_step, sensordata describes the state at the start of that step; mj_forward brings it up to
        date. The solver warm start is restored so the trajectory does not depend on when anyone reads.
        """
        if not self._fresh_sensors:
            np.copyto(self._warmstart, self.data.qacc_warmstart)
            mujoco.mj_forward(self.model, self.data)
            np.copyto(self.data.qacc_warmstart, self._warmstart)
            self._fresh_sensors = True

    # -- reading -------------------------------------------------------------------------------------------

    def read_joints(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of (q [rad], dq [rad/s], motor torque [N·m]) of joints ``idx``, sensor noise added.

        The torque is the motor law evaluated on the current state and latest command, clipped to ±effort:
        what the actuator applies in the next step (and what a motor's current sensor would report).
        """
        n = len(idx)
        q, dq, tau = np.empty(n), np.empty(n), np.empty(n)
        self.read_joints_into(idx, q, dq, tau)
        return q, dq, tau

    def read_joints_into(self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> None:
        """:meth:`read_joints` into preallocated arrays of shape (len(idx),)."""
        noise = self.config.noise
        with self.lock:
            np.take(self.data.qpos, self._qadr[idx], out=q)
            np.take(self.data.qvel, self._vadr[idx], out=dq)
            # τ = clip(tau + kp·(q* − q) + kd·(dq* − dq), ±effort), from the exact state (before noise), with the
            # gains the motors really apply (the commanded ones × the perturbation's scales).
            np.subtract(self.cmd_q[idx], q, out=tau)
            tau *= self.cmd_kp[idx] * self._kp_scale
            tau += self.cmd_tau[idx]
            tau += (self.cmd_kd[idx] * self._kd_scale) * (self.cmd_dq[idx] - dq)
            effort = self.effort[idx]
            np.clip(tau, -effort, effort, out=tau)
            if noise.joint_pos_std:
                q += noise.joint_pos_std * self._rng.standard_normal(len(q))
            if noise.joint_vel_std:
                dq += noise.joint_vel_std * self._rng.standard_normal(len(dq))

    def read_imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(quaternion w,x,y,z body→world, gyro rad/s body, specific force m/s² body) of the pelvis IMU."""
        quat, gyro, accel = np.empty(4), np.empty(3), np.empty(3)
        self.read_imu_into(quat, gyro, accel)
        return quat, gyro, accel

    def read_imu_into(self, quat: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """:meth:`read_imu` into preallocated arrays of shapes (4,), (3,), (3,)."""
        noise = self.config.noise
        with self.lock:
            self._forward_sensors()
            sensordata = self.data.sensordata
            np.copyto(quat, sensordata[self._s_quat])
            np.copyto(gyro, sensordata[self._s_gyro])
            np.copyto(accel, sensordata[self._s_accel])
            if noise.gyro_std:
                gyro += noise.gyro_std * self._rng.standard_normal(3)
            if noise.accel_std:
                accel += noise.accel_std * self._rng.standard_normal(3)
            if noise.quat_std:
                _rotate_by_small(quat, noise.quat_std * self._rng.standard_normal(3))

    def read_base_lin_vel(self, out: np.ndarray | None = None) -> np.ndarray:
        """Pelvis linear velocity in the pelvis frame, m/s (the velocimeter: privileged, no real sensor). (3,)."""
        out = np.empty(3) if out is None else out
        with self.lock:
            self._forward_sensors()
            np.copyto(out, self.data.sensordata[self._s_linvel])
        return out

    def pelvis_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the pelvis (position m, quaternion w,x,y,z) in the world."""
        with self.lock:
            qpos = self.data.qpos
            return qpos[self._root_q : self._root_q + 3].copy(), qpos[self._root_q + 3 : self._root_q + 7].copy()


def _rotate_by_small(quat: np.ndarray, rotvec: np.ndarray) -> None:
    """quat ← quat ⊗ exp(rotvec/2) in place (body-frame perturbation), renormalised. quat (4,), rotvec (3,) rad."""
    half = 0.5 * rotvec
    w1, x1, y1, z1 = quat
    w2, (x2, y2, z2) = 1.0, half  # first-order exponential; renormalised below
    quat[0] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    quat[1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    quat[2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    quat[3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    quat /= np.linalg.norm(quat)


def _perturb_model(model: mujoco.MjModel, data: mujoco.MjData, p: ModelPerturbation) -> None:
    """Write the model terms of ``p`` into ``model`` (the plant's own copy; once, before the first reset)."""
    if p.mass_scale != 1.0:
        model.body_mass[1:] *= p.mass_scale  # every body but the world
        model.body_inertia[1:] *= p.mass_scale
        mujoco.mj_setConst(model, data)  # subtree masses and inverse weights follow the new masses
    if p.foot_friction is not None:
        foot_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in FOOT_BODIES.values()]
        robot_geoms = robot_collision_geoms(model)
        feet = robot_geoms[np.isin(model.geom_bodyid[robot_geoms], foot_ids)]
        if feet.size == 0:
            raise HardwareError("perturbation foot_friction: the model has no foot collision geoms")
        others = np.setdiff1d(np.arange(model.ngeom), feet)
        model.geom_friction[feet, 0] = p.foot_friction
        # Equal priorities mix as max(floor 1.0, foot): a higher priority makes the contact use the foot's value.
        model.geom_priority[feet] = int(model.geom_priority[others].max(initial=0)) + 1
    if p.effort_scale != 1.0:
        model.actuator_forcerange[:] *= p.effort_scale


def make_g1_plant(
    joint_names: tuple[str, ...] | None = None,
    *,
    hold: str = "fixed",
    variant: str = "g1_29dof",
    band: BandConfig | None = None,
    fixed_lift: float | None = None,
    noise: SensorNoise | None = None,
    seed: int = 0,
    gravity_compensation: bool | None = None,
    self_collision: bool | None = None,
    perturbation: ModelPerturbation | None = None,
) -> MuJoCoPlant:
    """A MuJoCo G1 plant driving ``joint_names`` (default: all joints of ``variant``).

    The first plant of a variant compiles the model (~1 s); later ones copy it (~50 ms). See
    :class:`PlantConfig` for the options; raises HardwareError for an unknown variant, hold or joint.
    """
    try:
        robot = g1_robot_spec(variant)
        defaults = PlantConfig()
        config = PlantConfig(
            hold=hold,
            fixed_lift=defaults.fixed_lift if fixed_lift is None else fixed_lift,
            band=band if band is not None else defaults.band,
            noise=noise if noise is not None else defaults.noise,
            seed=seed,
            gravity_compensation=gravity_compensation,
            self_collision=self_collision,
            perturbation=perturbation if perturbation is not None else defaults.perturbation,
        )
    except ValueError as exc:
        raise HardwareError(f"G1 plant: {exc}") from None
    return MuJoCoPlant(g1_plant_model(variant), robot, joint_names, config)
