"""Simulated MIT-protocol CAN motors: one thread on python-can's virtual bus answering like the real firmware.

:class:`CanMotorDevice` opens its own ``can.Bus(interface="virtual", channel=…)`` on the backend's channel and
answers every frame addressed to one of its motors with one reply from that motor's id, as bgkatz firmware,
CubeMars AK and Damiao do:

- a command frame is decoded with the motor's ranges, mapped to the joint side with the same direction, zero offset
  and gear ratio as the backend (the device is built from the same :class:`MotorConfig` list: the simulated
  mechanism matches the profile), recorded in ``received`` and, if the motor is enabled, handed to the plant;
- enter / exit motor mode enable / disable the motor (disabled: zero torque in the plant, commands ignored);
- set-zero makes the motor's current angle its zero (``encoder_zero``), as the firmware does;
- the reply carries the plant's joint state mapped to the motor side, with ±``torque_noise_codes`` codes of
  uniform noise on the torque field and never the same bytes twice in a row (a live current sensor jitters;
  without it a motor at rest would send byte-identical replies, which the backend takes for a frozen motor),
  the temperature bytes and the error field where the reply layout has them.

Frames arriving together are handled as one batch (one plant update, one plant read), so 29 motors cost one
lock round trip rather than 29.

Faults (``device.faults``, applied to each reply): ``drop_rate`` (no reply), ``corrupt_crc_rate`` (MIT frames have
no checksum: the reply is sent truncated to 5 bytes or with an id byte no motor has, alternately at random),
``delay_s`` (each reply leaves that long after its command), ``stale`` (the motor's previous reply bytes again),
``stuck_joints`` (reported position/velocity frozen), ``disconnected`` (frames are not received at all; the motors'
CAN watchdog zeroes their commands; ``disconnected_buses = (0,)`` does the same: this device is one bus),
``motor_error_joints`` (Damiao: ERR nibble 0xA, over-current; AK 8-byte replies: error byte 1; the 6-byte plain
reply has no error field, so the fault cannot be shown and is counted in ``unrepresentable_errors``).
"""

from __future__ import annotations

import heapq
import threading
import time
import uuid
from typing import Any

import can
import numpy as np

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.backends.can_mit import (
    AK_TEMP_RANGE,
    DAMIAO_ENABLED,
    CanMitBackend,
    CanMitConfig,
    MotorConfig,
    reply_id_byte,
    reply_keys,
    resolve_layout,
)
from g1stack.hw_drivers.backends.joint_map import joint_to_motor, motor_to_joint
from g1stack.hw_drivers.base import BackendTiming
from g1stack.hw_drivers.codecs import mit_can as mit
from g1stack.hw_drivers.plant import JointSpacePlant, Plant
from g1stack.hw_drivers.profile import parse_options
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError, JointLimits
from g1stack.hw_drivers.wire_time import frame_bits

DAMIAO_OVER_CURRENT = 0xA
"""ERR nibble the simulated Damiao reports for ``motor_error_joints``."""
AK_ERROR_CODE = 0x1
"""Error byte the simulated AK 8-byte reply reports for ``motor_error_joints``."""
DAMIAO_REPLY_BASE = 0x80
"""The default G1 table gives each Damiao motor MST_ID = 0x80 + can_id (clear of every command id)."""

# -- the default G1 motor table -----------------------------------------------------------------------------------
#
# Per joint group: (model, gear_ratio). The model's output covers the G1's hard limits (RobotSpec) through the gear:
# torque T·g ≥ effort, speed V/g ≥ velocity, position P/g ≥ |limit|. No listed model reaches the legs' 88 and
# 139 N·m directly (the strongest, AK10-9 V1.1, gives 65 N·m), so those use an external reduction:
#   hip pitch/yaw, waist yaw  88 N·m, 32 rad/s, |q| ≤ 2.88: AK10-9 V1.1 × 1.4 → 91 N·m, 35.7 rad/s, ±8.9 rad
#   hip roll, knee           139 N·m, 20 rad/s, |q| ≤ 2.97: AK10-9 V1.1 × 2.2 → 143 N·m, 22.7 rad/s, ±5.7 rad
#   ankles, waist roll/pitch  50 N·m, 37 rad/s, |q| ≤ 0.87: DM8009 × 1 → 54 N·m, 45 rad/s
#   shoulders, elbow, wrist roll 25 N·m, 37 rad/s, |q| ≤ 3.09: DM8006 × 1 → 40 N·m, 45 rad/s
#   wrist pitch/yaw           5 N·m, 22 rad/s, |q| ≤ 1.61: DM4310 (24 V) × 1 → 10 N·m, 30 rad/s
# Every model here reports an error field (AK 8-byte reply, Damiao ERR nibble). Right-side motors are mounted
# mirrored (direction −1).
_G1_GROUPS: tuple[tuple[tuple[str, ...], str, float], ...] = (
    (("hip_pitch", "hip_yaw", "waist_yaw"), "ak10-9-v1.1", 1.4),
    (("hip_roll", "knee"), "ak10-9-v1.1", 2.2),
    (("ankle_pitch", "ankle_roll", "waist_roll", "waist_pitch"), "dm8009", 1.0),
    (("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll"), "dm8006", 1.0),
    (("wrist_pitch", "wrist_yaw"), "dm4310", 1.0),
)


def g1_motor_table(joint_names: tuple[str, ...] | None = None) -> tuple[MotorConfig, ...]:
    """A plausible MIT-motor assignment for G1 joints: can_id = G1 joint index + 1, models as in the table above."""
    robot = g1_robot_spec()
    names = robot.joint_names if joint_names is None else tuple(joint_names)
    motors = []
    for name in names:
        group = next((g for g in _G1_GROUPS if any(f"{key}_joint" in name for key in g[0])), None)
        if group is None or name not in robot.joint_names:
            raise HardwareError(f"no default CAN motor for joint {name!r}: pass motors=… to simulated_pair")
        _, model, gear = group
        can_id = robot.joint_index(name) + 1
        damiao = mit.motor_ranges(model).err_in_id_byte
        motors.append(
            MotorConfig(
                joint=name,
                can_id=can_id,
                model=model,
                direction=-1 if name.startswith("right_") else 1,
                gear_ratio=gear,
                reply_id=DAMIAO_REPLY_BASE + can_id if damiao else None,
            )
        )
    return tuple(motors)


class CanMotorDevice:
    """The motors of one bus, simulated on one thread (see the module docstring).

    Args:
        channel: the virtual channel (the backend's).
        motors: the motors, as in the backend's profile; ``received`` is indexed in ``joint_names`` order.
        joint_names: order of ``received`` (the backend's joints).
        plant: drives the shafts; it must know every motor's joint.
        host_id: reply id of motors without their own ``reply_id``.
        seed: seeds the fault draws and the sensor noise.
        torque_noise_codes: uniform noise on the reply torque field, ± this many codes, and no two consecutive
            replies identical (0 = exact, and a motor at rest repeats itself).
        temperature_c: initial motor temperature, °C (``device.temperature_c`` is per joint and may be changed).
        wire_bitrate: model the bus's wire time at this bit rate, bit/s (None: replies leave at once). Every
            exchange (command and reply frame, :func:`frame_bits` each) occupies the bus in turn, so the k-th reply
            of a batch leaves k exchanges after the first command arrived: what a real classic-CAN bus allows
            (arbitration reorders frames, not the total).
    """

    def __init__(
        self,
        channel: str,
        motors: tuple[MotorConfig, ...],
        joint_names: tuple[str, ...],
        plant: Plant,
        *,
        host_id: int = 0,
        seed: int = 0,
        torque_noise_codes: int = 1,
        temperature_c: float = 35.0,
        wire_bitrate: float | None = None,
    ) -> None:
        by_joint = {m.joint: m for m in motors}
        if wire_bitrate is not None and not wire_bitrate > 0:
            raise HardwareError(f"simulated CAN motors: wire_bitrate must be > 0 bit/s, got {wire_bitrate!r}")
        self.wire_bitrate = wire_bitrate
        self._wire_free = 0.0  # time.monotonic() when the modelled bus is next idle
        missing = [n for n in joint_names if n not in by_joint]
        if missing:
            raise HardwareError(f"simulated CAN motors: no motor for joint(s) {missing}")
        self.channel = channel
        self.joint_names = tuple(joint_names)
        self.motors = tuple(by_joint[n] for n in self.joint_names)
        self.plant = plant
        self.faults = FaultConfig(seed=seed)
        self.received = CommandLog(self.joint_names)
        n = len(self.motors)
        self.temperature_c = np.full(n, float(temperature_c))
        self.enabled = np.zeros(n, dtype=bool)
        """Per motor: in motor mode (enabled)."""
        self.encoder_zero = np.zeros(n)
        """Per motor: the raw motor angle its set-zero stored, rad (motor side)."""
        self.frames_in = 0
        self.replies_out = 0
        self.unrepresentable_errors = 0
        """Replies that should have shown a motor error but whose layout has no error field."""
        self.errors: list[BaseException] = []
        """Exceptions caught on the device thread (a test asserts this stays empty)."""
        self.torque_noise_codes = int(torque_noise_codes)

        self._ranges = tuple(mit.motor_ranges(m.model) for m in self.motors)
        self._layouts = tuple(resolve_layout(m, r) for m, r in zip(self.motors, self._ranges, strict=True))
        self._by_can_id = {m.can_id: i for i, m in enumerate(self.motors)}
        self._plant_idx = plant.joint_index(self.joint_names)
        d = np.array([m.direction for m in self.motors], dtype=np.float64)
        g = np.array([m.gear_ratio for m in self.motors], dtype=np.float64)
        self._off = np.array([m.zero_offset for m in self.motors])
        self._dir, self._gear, self._dir_g, self._g2 = d, g, d * g, g * g
        self._t_quantum = np.array([r.quantum("t") for r in self._ranges])
        self._reply_arb = [host_id if m.reply_id is None else m.reply_id for m in self.motors]
        self._id_byte = [reply_id_byte(m, r) for m, r in zip(self.motors, self._ranges, strict=True)]
        try:
            keys = reply_keys(self.motors, host_id)
        except HardwareError:
            keys = {}  # an ambiguous table is the backend's configure error to report; the motors still answer
        # An id byte no motor replying on the same arbitration id uses: the "unknown id" corruption.
        self._unknown_head = [next(h for h in range(256) if (arb << 8 | h) not in keys) for arb in self._reply_arb]
        self._last_frame: list[bytes | None] = [None] * n
        self._stuck: dict[int, tuple[float, float]] = {}
        self._rng = np.random.default_rng(seed)
        self._unplugged = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus: can.BusABC | None = None

    # -- lifecycle -------------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self._zero_plant(np.arange(len(self.motors)))  # powered, not in motor mode: passive shafts
        self._bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"can-motors-{self.channel}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop answering, join the thread and leave the bus. Idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)
        bus, self._bus = self._bus, None
        if bus is not None:
            bus.shutdown()

    # -- the device thread -----------------------------------------------------------------------------------

    def _run(self) -> None:
        bus = self._bus
        assert bus is not None
        pending: list[tuple[float, int, can.Message]] = []  # (due time, seq, reply) for delayed replies
        seq = 0
        while not self._stop.is_set():
            timeout = 0.005  # bounds how long stop() waits for the thread
            if pending:
                timeout = min(timeout, max(0.0, pending[0][0] - time.monotonic()))
            try:
                msg = bus.recv(timeout=timeout)
                batch = []
                while msg is not None:
                    batch.append(msg)
                    msg = bus.recv(timeout=0.0) if len(batch) < 64 else None
                if batch:
                    for reply, delay in self._wire(self._process(batch)):
                        if delay > 0.0:
                            seq += 1
                            heapq.heappush(pending, (time.monotonic() + delay, seq, reply))
                        else:
                            bus.send(reply)
                            self.replies_out += 1
                now = time.monotonic()
                while pending and pending[0][0] <= now:
                    bus.send(heapq.heappop(pending)[2])
                    self.replies_out += 1
            except Exception as exc:  # keep answering; the test sees it in device.errors
                self.errors.append(exc)

    def _wire(self, replies: list[tuple[can.Message, float]]) -> list[tuple[can.Message, float]]:
        """With ``wire_bitrate``: each reply delayed until its exchange has had its turn on the modelled bus."""
        if self.wire_bitrate is None or not replies:
            return replies
        now = time.monotonic()
        free = max(self._wire_free, now)
        out = []
        for msg, delay in replies:
            free += (frame_bits(mit.COMMAND_SIZE) + frame_bits(len(msg.data))) / self.wire_bitrate
            out.append((msg, max(delay, free - now)))
        self._wire_free = free
        return out

    def _process(self, batch: list[can.Message]) -> list[tuple[can.Message, float]]:
        """Apply a batch of received frames; the replies to send and their delays, s."""
        faults = self.faults
        if faults.bus_disconnected(0):
            if not self._unplugged:
                # Unplugged: the motors' CAN timeout fires and they zero their commands.
                self._zero_plant(np.arange(len(self.motors)))
                self._unplugged = True
            return []
        self._unplugged = False
        commands: list[tuple[int, mit.MitCommand]] = []
        answer: list[int] = []
        for msg in batch:
            if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
                continue
            i = self._by_can_id.get(msg.arbitration_id)
            if i is None:
                continue  # not addressed to one of these motors (e.g. another motor's reply)
            self.frames_in += 1
            data = bytes(msg.data)
            if len(data) != mit.COMMAND_SIZE:
                continue  # the firmware only parses 8-byte frames
            # Special frames start FF FF …; checking that first skips the enum lookup for ordinary commands.
            special = mit.special_command(data) if data[0] == 0xFF and data[1] == 0xFF else None
            if special is mit.MitSpecial.ENTER_MOTOR_MODE:
                self.enabled[i] = True
                self.received.set_enabled(np.array([i]), True)
                self._zero_plant(np.array([i]))  # no torque until the first command
            elif special is mit.MitSpecial.EXIT_MOTOR_MODE:
                self.enabled[i] = False
                self.received.set_enabled(np.array([i]), False)
                self._zero_plant(np.array([i]))
            elif special is mit.MitSpecial.SET_ZERO:
                q, _, _ = self.plant.read_joints(self._plant_idx[[i]])
                self.encoder_zero[i] = self._dir_g[i] * (q[0] - self._off[i])  # the raw angle becomes zero
            else:
                commands.append((i, mit.decode_command(self._ranges[i], data)))
            answer.append(i)
        if commands:
            self._apply_commands(commands)
        return self._replies(answer) if answer else []

    def _apply_commands(self, commands: list[tuple[int, mit.MitCommand]]) -> None:
        idx = np.array([i for i, _ in commands], dtype=np.int64)
        fields = np.array([(c.p, c.v, c.kp, c.kd, c.t) for _, c in commands])  # (n, 5)
        p, v, kp_m, kd_m, t = fields.T
        # The motor's angle counts from its own zero (set-zero); the mechanism maps it to the joint.
        q, dq, tau = motor_to_joint(p + self.encoder_zero[idx], v, t, **self._mechanism(idx))
        kp, kd = self._g2[idx] * kp_m, self._g2[idx] * kd_m
        if len(np.unique(idx)) == len(idx):
            self.received.record(idx, q=q, dq=dq, kp=kp, kd=kd, tau=tau)
        else:  # a motor commanded twice in one batch: record each, or a later one would hide an earlier extreme
            for k in range(len(idx)):
                self.received.record(idx[k : k + 1], q=q[k : k + 1], dq=dq[k : k + 1], kp=kp[k : k + 1],
                                     kd=kd[k : k + 1], tau=tau[k : k + 1])  # fmt: skip
        on = self.enabled[idx]
        if on.any():
            self.plant.set_motor_command(self._plant_idx[idx[on]], q[on], dq[on], kp[on], kd[on], tau[on])

    def _mechanism(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {"direction": self._dir[idx], "zero_offset": self._off[idx], "gear_ratio": self._gear[idx]}

    def _zero_plant(self, idx: np.ndarray) -> None:
        z = np.zeros(len(idx))
        self.plant.set_motor_command(self._plant_idx[idx], z, z, z, z, z)

    def _replies(self, answer: list[int]) -> list[tuple[can.Message, float]]:
        faults = self.faults
        idx = np.array(answer, dtype=np.int64)
        q, dq, tau = self.plant.read_joints(self._plant_idx[idx])
        stuck = {self.joint_names.index(n) for n in faults.stuck_joints if n in self.joint_names}
        for i in list(self._stuck):
            if i not in stuck:
                del self._stuck[i]
        for k, i in enumerate(answer):
            if i in stuck:
                q[k], dq[k] = self._stuck.setdefault(i, (q[k], dq[k]))
        zero = np.zeros(len(idx))
        p, v, _, _, t = joint_to_motor(q, dq, zero, zero, tau, **self._mechanism(idx))
        p -= self.encoder_zero[idx]
        if self.torque_noise_codes:
            n = self.torque_noise_codes
            t += self._t_quantum[idx] * self._rng.integers(-n, n + 1, size=len(idx))
        error_joints = set(faults.motor_error_joints)
        out = []
        for k, i in enumerate(answer):
            if faults.drop():
                continue
            last = self._last_frame[i]
            if faults.stale and last is not None:
                frame = last
            else:
                error = self.joint_names[i] in error_joints
                frame = self._encode(i, float(p[k]), float(v[k]), float(t[k]), error)
                if frame == self._last_frame[i] and self.torque_noise_codes:
                    # A live current sensor never reads exactly the same twice for long; byte-identical replies
                    # are the stale fault's signature, so the noise moves the torque by one code (inward).
                    nudge = -self._t_quantum[i] if t[k] > 0.0 else self._t_quantum[i]
                    frame = self._encode(i, float(p[k]), float(v[k]), float(t[k] + nudge), error)
                self._last_frame[i] = frame
            if faults.corrupt():
                # No checksum to break: a truncated frame, or one whose id byte no motor owns.
                truncate = self._rng.random() < 0.5
                frame = frame[:5] if truncate else bytes((self._unknown_head[i],)) + frame[1:]
            msg = can.Message(arbitration_id=self._reply_arb[i], is_extended_id=False, data=frame)
            out.append((msg, faults.delay_s))
        return out

    def _encode(self, i: int, p: float, v: float, t: float, motor_error: bool) -> bytes:
        ranges, layout = self._ranges[i], self._layouts[i]
        error, extra = 0, b""
        temp = float(self.temperature_c[i])
        if layout == "ak":
            lo, hi = AK_TEMP_RANGE
            code = mit.float_to_uint(min(max(temp, lo), hi), lo, hi, 8)
            extra = bytes((code, AK_ERROR_CODE if motor_error else 0))
        elif layout == "damiao":
            t_byte = int(min(max(round(temp), 0), 255))
            extra = bytes((t_byte, t_byte))  # MOS and rotor temperature
        elif motor_error:
            self.unrepresentable_errors += 1
        if ranges.err_in_id_byte:
            error = DAMIAO_OVER_CURRENT if motor_error else (DAMIAO_ENABLED if self.enabled[i] else 0)
        return mit.encode_reply(ranges, self._id_byte[i], p, v, t, error=error, extra=extra).frame


# -- the simulated pair -------------------------------------------------------------------------------------------

_DEVICE_KEYS = ("torque_noise_codes", "temperature_c", "wire_bitrate")

SIM_TIMING = BackendTiming(read_timeout_s=0.015)
"""Default timing of simulated pairs. One 29-motor exchange on python-can's virtual bus takes ~3.5 ms in Python
(every frame is deep-copied per receiver, the motors run on a thread sharing the GIL), against ~0.2 ms per motor
on a real 1 Mbit/s bus; 15 ms keeps a loaded CI machine from reporting spurious TIMEOUTs. Pass ``timing=`` to
test with the real profile's 5 ms."""


def simulated_pair(
    *, joint_names: tuple[str, ...] | None = None, seed: int = 0, plant: Plant | None = None, **options: Any
) -> SimPair:
    """A CAN backend (not configured) and simulated motors on a fresh virtual channel, driven by ``plant``.

    Options: ``motors`` (MotorConfig or mappings; default :func:`g1_motor_table`), any other
    :class:`CanMitConfig` key (``interface`` is always ``"virtual"``; ``channel`` defaults to a unique name),
    ``limits`` (JointLimits; default the G1's), ``timing`` (BackendTiming or mapping; default :data:`SIM_TIMING`),
    and the device's
    ``torque_noise_codes`` / ``temperature_c`` / ``wire_bitrate``. Default plant: the MuJoCo G1 (pelvis fixed) for
    G1 joints, else a JointSpacePlant with the limits' efforts.

    ``pair.notes["q_quantum"]``: per joint, one position code on the joint side, rad — the quantisation of
    ``state.q``; ``pair.notes["q_tolerance"]``: how far ``state.q`` may be from the plant's q after a read, rad
    (the state reflects the plant when the motor received the command, as a real motor replies).
    """
    robot = g1_robot_spec()
    names = robot.joint_names if joint_names is None else tuple(joint_names)
    limits = options.pop("limits", None)
    if limits is None:
        limits = JointLimits.from_robot_spec(robot, names)
    elif limits.joint_names != names:
        limits = limits.subset(names)
    timing = options.pop("timing", None)
    if isinstance(timing, dict):
        timing = parse_options(BackendTiming, timing, "simulated_pair: timing")
    elif timing is None:
        timing = SIM_TIMING
    device_kwargs = {k: options.pop(k) for k in _DEVICE_KEYS if k in options}
    raw_motors = options.pop("motors", None)
    if raw_motors is None:
        motors = g1_motor_table(names)
    else:
        motors = tuple(
            m if isinstance(m, MotorConfig) else parse_options(MotorConfig, m, f"simulated_pair: motors[{k}]")
            for k, m in enumerate(raw_motors)
        )
    channel = options.pop("channel", f"g1stack-can-{uuid.uuid4().hex}")
    if options.pop("interface", "virtual") != "virtual":
        raise HardwareError("simulated_pair: the simulated motors live on the 'virtual' interface")
    try:
        config = CanMitConfig(motors=motors, interface="virtual", channel=channel, **options)
    except TypeError as exc:
        raise HardwareError(f"simulated_pair: {exc}") from None
    if plant is None:
        if all(n in robot.joint_names for n in names):
            from g1stack.hw_drivers.mujoco_plant import make_g1_plant  # mujoco only when asked for

            plant = make_g1_plant(names)
        else:
            plant = JointSpacePlant(names, effort=limits.effort)
    backend = CanMitBackend(limits, config, timing=timing)
    device = CanMotorDevice(channel, motors, names, plant, host_id=config.host_id, seed=seed, **device_kwargs)
    device.start()
    by_joint = {m.joint: m for m in motors}
    q_quantum = np.array(
        [mit.motor_ranges(by_joint[n].model).quantum("p") / by_joint[n].gear_ratio if n in by_joint else np.nan
         for n in names]
    )  # fmt: skip
    # state.q vs the plant: one position code of quantisation plus the motion of one physics step (the reply
    # reflects the plant when the command arrived, before pair.advance stepped it).
    q_tolerance = max(2e-3, 2.0 * float(np.nanmax(q_quantum)))
    return SimPair(
        backend=backend,
        device=device,
        plant=plant,
        lock_step=True,
        notes={"channel": channel, "q_quantum": q_quantum, "q_tolerance": q_tolerance, "motors": motors},
    )
