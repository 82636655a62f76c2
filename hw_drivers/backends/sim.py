"""The sim backend: the MuJoCo G1 of ``g1stack.sim`` behind the HAL, in real time or lock-step.

There is no wire: the backend (the host side) and
:class:`~g1stack.hw_drivers.simulated.sim_g1.SimG1Device` (the motor side: drivers, IMU, the plant
they are bolted to) talk through function calls, but the device behaves like the firmware of a real robot:

- **Motor law at every physics step.** A command is handed to :class:`~g1stack.hw_drivers.mujoco_plant.MuJoCoPlant`,
  which recomputes τ = clip(tau + kp·(q* − q) + kd·(dq* − dq), ±effort) at every 5 ms physics step from the latest
  command, whenever it arrived — like a motor driver running its own loop.
- **Command latency** (``latency_s``): a command takes effect at the first physics step that starts at least
  ``latency_s`` after it was written (plant time), i.e. the latency is rounded up to whole 5 ms steps. Pending
  commands wait in a small preallocated ring; commands that would take effect at the same step are coalesced
  (only the latest counts, as on a real bus where a newer frame overwrites the motor's setpoint).
- **Sensor noise**: Gaussian, added by the plant to the joint and IMU readings (``*_noise_std``).
- **Model perturbation** (``mass_scale``, ``foot_friction``, ``kp_scale``, ``kd_scale``, ``effort_scale``): a robot
  that differs from the nominal model (``mujoco_plant.ModelPerturbation``), for sim2sim on randomisation the policy
  never saw; with ``latency_s``, the ``g1stack eval --sim2sim --perturb`` knobs.
- **Holding the robot**: ``hold`` = ``fixed`` (pelvis welded in the air: a test stand), ``band`` (Unitree-style
  elastic band) or ``none``.
- **Time**: ``mode: realtime`` steps the plant on a PlantRunner thread at ``realtime_factor`` × wall time (for the
  deploy daemon and demos); ``mode: lockstep`` never steps by itself — the owner calls :meth:`SimBackend.step`
  (or ``SimPair.advance``) between write() and read() (for tests: deterministic).

Fault injection (``device.faults``, a FaultConfig) acts on what the backend reads, as it would on a bus:
dropped replies (TIMEOUT, counted in ``health.timeouts`` per joint), corrupted replies (CRC, counted in
``health.crc_errors`` although there is no wire: the reply is treated as a frame that failed its checksum),
delayed replies (a delay beyond ``read_timeout_s`` is a TIMEOUT; shorter delays make read() wait), stale
replies (the last reply repeated with its sequence number: no fresh data; STALE after ``stale_after_s``),
stuck joints (q/dq frozen at the value when the fault began), a disconnected device (DISCONNECTED, counted in
``health.timeouts``; commands are lost too) and motor error bits (bit 0,
:data:`~g1stack.hw_drivers.simulated.sim_g1.MOTOR_ERROR_SIMULATED`).
``device.received`` records every command as it is handed to the plant.

Privileged data: the pelvis velocimeter (linear velocity, m/s, pelvis frame) has no counterpart on the real
robot; with ``expose_base_lin_vel: true`` the backend fills :attr:`SimBackend.base_lin_vel` and lists
``base_lin_vel`` in ``provides`` (RobotState has no field for it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from typing import Annotated, Any

import numpy as np

from g1stack.contract.dataclass_io import POSITIVE, Range, check_fields
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend
from g1stack.hw_drivers.mujoco_plant import (
    HOLDS,
    BandConfig,
    ModelPerturbation,
    MuJoCoPlant,
    SensorNoise,
    make_g1_plant,
)
from g1stack.hw_drivers.plant import Plant
from g1stack.hw_drivers.profile import BackendProfile, parse_options
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.simulated.sim_g1 import MOTOR_ERROR_SIMULATED as MOTOR_ERROR_SIMULATED  # re-exported
from g1stack.hw_drivers.simulated.sim_g1 import DeviceReply, Reply, SimG1Device
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState

MODES = ("realtime", "lockstep")


@dataclass(frozen=True)
class SimBackendConfig:
    """The ``options`` of a sim profile."""

    mode: str = "realtime"
    """``"realtime"``: a thread steps the physics at ``realtime_factor`` × wall time. ``"lockstep"``: the owner
    steps it (``backend.step(n)``, ``SimPair.advance``); write() and read() never advance time."""
    variant: str = "g1_29dof"
    """The G1 model variant simulated (the profile's joints must be joints of it)."""
    hold: str = "band"
    """``"fixed"`` (pelvis welded ``fixed_lift`` above standing height), ``"band"`` (elastic band) or ``"none"``."""
    band_stiffness: float = 1000.0
    """Elastic band spring, N/m."""
    band_damping: float = 200.0
    """Elastic band damper, N·s/m."""
    band_height: float | None = None
    """Height of the band's anchor above the floor, m (default: standing pelvis height + ``band_lift``)."""
    band_lift: float = 0.05
    """Anchor above the standing pelvis height when ``band_height`` is not given, m."""
    band_body: str = "pelvis"
    """The body the band pulls: ``pelvis``, or ``torso_link`` as Unitree's simulator (and ``g1stack sim serve``)
    hooks the G1 — there a robot with passive motors hangs upright instead of tipping over its upper body."""
    band_release_after_s: float | None = None
    """Release the band this long after the first command with any gain, s of simulated time (null: never)."""
    fixed_lift: float = 0.3
    """``hold: fixed``: how far above its standing height the pelvis is pinned, m (the feet swing clear)."""
    gravity_compensation: bool | None = None
    """Weightless links (the IMU still reads gravity). Default: on for ``hold: fixed`` (a counterbalanced test
    stand), off otherwise."""
    self_collision: bool | None = None
    """Links collide with each other. Default: off for ``hold: fixed``, on otherwise (as in training)."""
    latency_s: Annotated[float, Range(ge=0.0, le=1.0, unit="s")] = 0.0
    """Command latency, s: a command acts from the first physics step starting this long after the write
    (rounded up to whole physics steps of 5 ms)."""
    joint_pos_noise_std: float = 0.0
    """Encoder noise, rad (std)."""
    joint_vel_noise_std: float = 0.0
    """Joint velocity noise, rad/s (std)."""
    gyro_noise_std: float = 0.0
    """Gyro noise per axis, rad/s (std)."""
    accel_noise_std: float = 0.0
    """Accelerometer noise per axis, m/s² (std)."""
    quat_noise_std: float = 0.0
    """Orientation noise, rad (std per axis of a small random rotation)."""
    mass_scale: float = 1.0
    """Perturbation: every robot body's mass and inertia × this (dimensionless)."""
    foot_friction: float | None = None
    """Perturbation: sliding friction of the foot geoms, absolute (dimensionless); null = the model's."""
    kp_scale: float = 1.0
    """Perturbation: the stiffness the motors apply = commanded kp × this (dimensionless)."""
    kd_scale: float = 1.0
    """Perturbation: the damping the motors apply = commanded kd × this (dimensionless)."""
    effort_scale: float = 1.0
    """Perturbation: every torque limit × this (dimensionless)."""
    realtime_factor: Annotated[float, POSITIVE] = 1.0
    """``mode: realtime``: simulated seconds per wall-clock second."""
    expose_base_lin_vel: bool = False
    """Fill ``backend.base_lin_vel`` from the pelvis velocimeter (privileged: the real G1 has no such sensor)."""
    seed: int = 0
    """Seed of the sensor noise and of the fault draws."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.hold not in HOLDS:
            raise ValueError(f"hold must be one of {', '.join(HOLDS)}, got {self.hold!r}")
        check_fields(self)
        # Build the parts once so their own checks run now (at profile load), not at configure.
        self.band_config()
        self.noise()
        self.perturbation()

    def band_config(self) -> BandConfig:
        return BandConfig(self.band_stiffness, self.band_damping, self.band_height, self.band_lift, self.band_body,
                          self.band_release_after_s)  # fmt: skip

    def noise(self) -> SensorNoise:
        return SensorNoise(
            self.joint_pos_noise_std, self.joint_vel_noise_std, self.gyro_noise_std, self.accel_noise_std,
            self.quat_noise_std,
        )  # fmt: skip

    def perturbation(self) -> ModelPerturbation:
        return ModelPerturbation(self.mass_scale, self.foot_friction, self.kp_scale, self.kd_scale, self.effort_scale)

    def build_plant(self, joint_names: tuple[str, ...]) -> MuJoCoPlant:
        return make_g1_plant(
            joint_names, hold=self.hold, variant=self.variant, band=self.band_config(), fixed_lift=self.fixed_lift,
            noise=self.noise(), seed=self.seed, gravity_compensation=self.gravity_compensation,
            self_collision=self.self_collision, perturbation=self.perturbation(),
        )  # fmt: skip


_PLANT_OPTIONS = frozenset(
    {"variant", "hold", "band_stiffness", "band_damping", "band_height", "band_lift", "band_body"}
    | {"band_release_after_s", "fixed_lift"}
    | {"gravity_compensation", "self_collision"}
    | {"mass_scale", "foot_friction", "kp_scale", "kd_scale", "effort_scale"}
    | {f.name for f in fields(SimBackendConfig) if f.name.endswith("_noise_std")}
)
"""Options that shape the plant; meaningless when simulated_pair is handed a plant."""


class SimBackend(HardwareBackend):
    """The MuJoCo G1 as a hardware backend (see the module docstring).

    Args:
        limits: the joints driven and their limits (joints of ``config.variant``).
        config: the profile options.
        timing: read timeout, staleness, damping.
        device: an already built device (``simulated_pair``); None: the backend builds its plant and device at
            configure (compiling the G1 model, ~1 s the first time in a process) and stops them at close.
    """

    backend_name = "sim"
    provides = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})

    def __init__(
        self,
        limits: JointLimits,
        config: SimBackendConfig | None = None,
        *,
        timing: BackendTiming | None = None,
        device: SimG1Device | None = None,
    ) -> None:
        super().__init__(limits, timing=timing, has_imu=True)
        self.config = config if config is not None else SimBackendConfig()
        try:
            robot = g1_robot_spec(self.config.variant)
        except ValueError as exc:
            raise HardwareError(f"sim: {exc}") from None
        unknown = [n for n in self.joint_names if n not in robot.joint_names]
        if unknown:
            raise HardwareError(f"sim: joint(s) {unknown} are not joints of the simulated {robot.variant}")
        if device is not None and device.joint_names != self.joint_names:
            raise HardwareError("sim: the device drives other joints than the backend")
        self.device = device
        self._owns_device = device is None
        if self.config.expose_base_lin_vel:
            self.provides = type(self).provides | {"base_lin_vel"}
        self.base_lin_vel = np.zeros(3)
        """Pelvis linear velocity, pelvis frame, m/s; filled by read() when ``expose_base_lin_vel`` (privileged)."""
        self._reply = DeviceReply(len(self.joint_names))
        self._last_seq = 0

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> SimBackend:
        config = parse_options(SimBackendConfig, profile.options, f"{profile.source}: options")
        with profile.naming_errors():
            return cls(profile.limits, config, timing=profile.timing)

    @property
    def plant(self) -> Plant | None:
        """The physics (None before configure when the backend builds its own)."""
        return self.device.plant if self.device is not None else None

    def step(self, n: int = 1) -> None:
        """Lock-step only: advance the physics by ``n`` steps of the plant's dt (5 ms)."""
        if self.config.mode != "lockstep":
            raise HardwareError("sim: step() is for mode 'lockstep'; in real time the physics thread steps")
        if self.device is None:
            raise HardwareError("sim: configure the backend before stepping it")
        self.device.plant.step(n)

    # -- protocol hooks ------------------------------------------------------------------------------------

    def _configure(self) -> None:
        if self.device is None:
            cfg = self.config
            self.device = SimG1Device(
                cfg.build_plant(self.joint_names), self.joint_names, latency_s=cfg.latency_s,
                realtime=cfg.mode == "realtime", realtime_factor=cfg.realtime_factor, seed=cfg.seed,
            )  # fmt: skip
            self.device.start()
        if self.config.expose_base_lin_vel and not self.device.has_lin_vel:
            raise HardwareError("sim: expose_base_lin_vel needs a plant with a velocimeter (MuJoCoPlant)")

    def _configured(self) -> SimG1Device:
        """The device: given to the constructor or made by _configure, which the lifecycle runs before the hooks
        that use it."""
        device = self.device
        assert device is not None
        return device

    def _activate(self) -> None:
        self._configured().enable(True)

    def _deactivate(self) -> None:
        self._configured().enable(False)

    def _close(self) -> None:
        if self.device is not None and self._owns_device:
            self.device.stop()

    def _write(self, cmd: JointCommand) -> None:
        device = self.device
        assert device is not None  # configured before any write (see _configured)
        device.command(cmd)

    def _read(self, state: RobotState) -> bool:
        reply, health, device = self._reply, self.health, self.device
        assert device is not None  # configured before any read (see _configured)
        status = device.poll(reply, self.timing.read_timeout_s)
        if status is not Reply.OK:
            n = len(self.joint_names)
            if status is Reply.CORRUPT:
                # There is no wire: a corrupted reply stands for a frame that failed its checksum.
                health.crc_errors += 1
                state.joint_fault[:] = JointFault.CRC
            else:
                health.timeouts += n  # no reply from any joint (a disconnected device answers nothing)
                fault = JointFault.DISCONNECTED if status is Reply.DISCONNECTED else JointFault.TIMEOUT
                state.joint_fault[:] = fault
            self._fault(f"sim device: reply {status.value}")
            return False
        if reply.seq == self._last_seq:
            return False  # a repeated reply: no fresh data (the template marks STALE after stale_after_s)
        self._last_seq = reply.seq
        np.copyto(state.q, reply.q)
        np.copyto(state.dq, reply.dq)
        np.copyto(state.tau_est, reply.tau)
        np.copyto(state.motor_error, reply.motor_error)
        np.copyto(state.imu_quat, reply.quat)
        np.copyto(state.imu_gyro, reply.gyro)
        np.copyto(state.imu_accel, reply.accel)
        if self.config.expose_base_lin_vel:
            np.copyto(self.base_lin_vel, reply.lin_vel)
        state.device_tick = reply.tick_ms
        state.joint_fault[:] = JointFault.OK
        state.joint_stamp[:] = time.monotonic()
        return True


def simulated_pair(
    *, joint_names: tuple[str, ...] | None = None, seed: int = 0, plant: Plant | None = None, **options: Any
) -> SimPair:
    """The sim backend (built, not configured) with its device started, for tests and ``g1stack hw selftest``.

    Args:
        joint_names: joints to drive (default: the plant's, or every joint of ``variant``).
        seed: seed of the fault draws and the sensor noise.
        plant: a plant to drive (default: ``make_g1_plant`` from the options); plant-shaping options (hold,
            band, noise, variant) are then refused.
        options: SimBackendConfig fields; here ``mode`` defaults to ``"lockstep"`` and ``hold`` to ``"fixed"``.
    """
    if plant is not None:
        clash = sorted(set(options) & _PLANT_OPTIONS - {"variant"})
        if clash:
            raise HardwareError(f"sim simulated_pair: {clash} shape the plant; build the plant with them instead")
    raw = {"mode": "lockstep", "hold": "fixed", **options, "seed": seed}
    config = parse_options(SimBackendConfig, raw, "sim simulated_pair")
    robot = g1_robot_spec(config.variant)
    if joint_names is None:
        joint_names = tuple(plant.joint_names) if plant is not None else robot.joint_names
    joint_names = tuple(joint_names)
    unknown = [n for n in joint_names if n not in robot.joint_names]
    if unknown:
        raise HardwareError(f"sim simulated_pair: joint(s) {unknown} are not joints of the simulated {robot.variant}")
    limits = JointLimits.from_robot_spec(robot, joint_names)
    if plant is None:
        plant = config.build_plant(joint_names)
    device = SimG1Device(
        plant, joint_names, latency_s=config.latency_s, realtime=config.mode == "realtime",
        realtime_factor=config.realtime_factor, seed=seed,
    )  # fmt: skip
    backend = SimBackend(limits, config, device=device)
    device.start()
    return SimPair(
        backend=backend,
        device=device,
        plant=plant,
        lock_step=config.mode == "lockstep",
        settle_s=0.0,  # the device answers synchronously: nothing to wait for
        notes={"mode": config.mode, "hold": config.hold, "latency_s": config.latency_s, "q_tolerance": 1e-12},
    )
