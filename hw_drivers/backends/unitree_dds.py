"""UnitreeDdsBackend: the G1's own low-level interface, ``rt/lowcmd`` and ``rt/lowstate`` over Cyclone DDS 0.10.

One process on the PC publishes LowCmd_ on ``rt/lowcmd`` (the robot obeys one publisher) and the robot publishes
LowState_ on ``rt/lowstate`` at 500 Hz. Both carry 35 motor slots; joint ``i`` of the profile travels in slot
``RobotSpec.sdk_indices[i]`` (map by name, never by position), unused slots are sent disabled (mode 0, zero gains).

Receiving. A reader thread blocks on the DDS reader (GIL released), turns each CDR sample back into the C struct
(:mod:`g1stack.hw_drivers.dds.types`), checks its CRC-32 (bad: counted in ``health.crc_errors``, discarded) and
copies the newest good one into a double buffer with its arrival time. ``read()`` waits up to ``read_timeout_s`` for
a good sample newer than the one it last consumed, then decodes it into the RobotState (q, dq, tau_est, the hotter of
the two motor temperatures, the motor error word, the pelvis IMU, the wireless-remote bytes, ``device_tick`` = tick).
A sample whose tick did not advance is stale: it is not fresh and does not renew ``joint_stamp``, so the joints go
STALE after ``stale_after_s`` (a frozen firmware keeps publishing the same state). No good sample within the read
timeout: every joint is CRC or MALFORMED when only bad samples came, else TIMEOUT — or DISCONNECTED once no
publisher of rt/lowstate is matched any more (the robot left discovery: its lease expired or it said goodbye).

Sending. ``write()`` packs the command into the C struct with the codec (the CRC is over those bytes), echoes the
mode_machine of the newest LowState_ (the robot silently ignores a command with another value), sets mode_pr = 0
(PR: ankles and waist as serial pitch/roll joints, what every deployed policy uses) and mode 1 on the driven slots,
converts to CDR and publishes. A write is refused (counted as a backend error) while the robot reports a
mode_machine other than the profile's: commands computed for one variant must not drive another.

Lifecycle. ``configure`` opens the participant on the configured interface and domain and waits up to
``state_timeout_s`` for the first good LowState_; ``activate`` refuses a robot of another variant and waits for
the robot's rt/lowcmd subscriber to match (a writer's samples before discovery are lost); ``deactivate`` sends the
damping command (base class) and then, with ``deactivate: disable`` (default), a command with every motor disabled.

Before running this against the robot, release Unitree's built-in locomotion controller (docs/hw/unitree_dds.md).
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend
from g1stack.hw_drivers.codecs.crc import crc32_unitree
from g1stack.hw_drivers.codecs.frames import FrameError
from g1stack.hw_drivers.codecs.unitree_hg import LOWSTATE_CRC_OFFSET, LOWSTATE_SIZE, LowCmdCodec, LowStateCodec
from g1stack.hw_drivers.dds.participant import (
    COMMAND_WRITER_QOS,
    MAX_DOMAIN_ID,
    STATE_READER_QOS,
    DdsSession,
    RawReader,
    RawWriter,
    interface_config,
)
from g1stack.hw_drivers.dds.types import LowCmd_, LowState_, lowcmd_transcoder, lowstate_transcoder
from g1stack.hw_drivers.profile import BackendProfile, parse_options
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState

MODE_MACHINE_NAMES = {4: "G1 23-DoF", 5: "G1 29-DoF rev 1.0", 6: "G1 29-DoF waist-locked"}
"""LowState_.mode_machine codes we can name (shared/reference/g1_interface.md)."""

_U32 = struct.Struct("<I")
_MODE_MACHINE_OFFSET = 9
"""Byte offset of LowState_.mode_machine in the C layout (version u32[2], mode_pr u8, mode_machine u8)."""


@dataclass(frozen=True)
class UnitreeDdsConfig:
    """``options`` of a unitree_dds profile."""

    interface: str
    """Network interface the robot is reached on, e.g. ``enp3s0`` (the PC's port on the robot's 192.168.123.0/24
    network); ``lo`` for the simulated G1, which also keeps all traffic on 127.0.0.1 (no multicast, unicast peer)."""
    domain_id: int = 0
    """DDS domain: 0 on the robot; simulators conventionally use 1."""
    variant: str = "g1_29dof"
    """G1 variant (``g1stack.contract.g1_constants``): the joint → motor-slot map and the expected mode_machine."""
    mode_machine: int | None = None
    """mode_machine the robot must report (None: the variant's, 5 for g1_29dof); another value refuses activation."""
    mode_pr: int = 0
    """0 = PR (serial pitch/roll ankles and waist). AB (1, raw parallel motors) is not supported."""
    state_timeout_s: float = 2.0
    """How long configure waits for the first LowState_, and activate for the robot's rt/lowcmd subscriber, s."""
    lease_s: float | None = None
    """DDS lease of our participant, s (None: Cyclone's 10 s): how soon peers forget us if we die unannounced."""
    deactivate: str = "disable"
    """After the damping command on deactivate: ``disable`` (every motor mode 0, passive) or ``damping`` (leave the
    damping command as the last one the robot got)."""
    lowstate_topic: str = "rt/lowstate"
    lowcmd_topic: str = "rt/lowcmd"

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= MAX_DOMAIN_ID:
            raise ValueError(f"domain_id must be 0..{MAX_DOMAIN_ID}, got {self.domain_id}")
        if self.mode_pr != 0:
            raise ValueError("mode_pr must be 0 (PR); AB mode needs the ankle/waist linkage transform, not implemented")
        if self.mode_machine is not None and not 0 <= self.mode_machine <= 255:
            raise ValueError(f"mode_machine is a u8, got {self.mode_machine}")
        if not self.state_timeout_s > 0:
            raise ValueError("state_timeout_s must be > 0")
        if self.lease_s is not None and not self.lease_s > 0:
            raise ValueError("lease_s must be > 0 (or null for the default)")
        if self.deactivate not in ("disable", "damping"):
            raise ValueError(f"deactivate must be 'disable' or 'damping', got {self.deactivate!r}")
        if not self.interface:
            raise ValueError("interface must name a network interface (e.g. enp3s0, or lo for the simulator)")


def _describe_mode_machine(code: int | None) -> str:
    """``"5 (G1 29-DoF rev 1.0)"``, the bare code when unnamed, ``"None"`` before any LowState arrived."""
    return f"{code} ({MODE_MACHINE_NAMES[code]})" if code in MODE_MACHINE_NAMES else str(code)


class UnitreeDdsBackend(HardwareBackend):
    """The G1 over rt/lowcmd + rt/lowstate. Build it with :meth:`from_profile` (configs/hw/unitree_dds_g1.yaml)."""

    backend_name = "unitree_dds"
    provides = frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"})

    def __init__(self, limits: JointLimits, config: UnitreeDdsConfig, *, timing: BackendTiming | None = None) -> None:
        super().__init__(limits, timing=timing, has_imu=True)
        self.config = config
        try:
            robot = g1_robot_spec(config.variant)
        except ValueError as exc:
            raise HardwareError(f"unitree_dds: {exc}") from None
        unknown = [n for n in self.joint_names if n not in robot.joint_names]
        if unknown:
            raise HardwareError(f"unitree_dds: joints {unknown} are not motors of {robot.variant}")
        self.robot = robot
        self.expected_mode_machine = robot.mode_machine if config.mode_machine is None else config.mode_machine
        self.slots = np.array([robot.joint(n).sdk_index for n in self.joint_names], dtype=np.int64)
        """SDK motor slot of each joint. Shape: (num_joints,)."""
        # Main-thread codecs (read/write run on the control thread); the reader thread has its own transcoder.
        self._cmd_codec = LowCmdCodec(self.slots)
        self._cmd_cdr = lowcmd_transcoder()
        self._state_codec = LowStateCodec(self.slots, check_crc=False)  # the reader thread has checked it
        self._frame = bytearray(LOWSTATE_SIZE)  # the consumed sample, private to read()
        # Shared with the reader thread, under _cond: the newest good sample and counters.
        self._cond = threading.Condition(threading.Lock())
        self._latest = bytearray(LOWSTATE_SIZE)
        self._latest_stamp = float("-inf")
        self._good = 0  # good samples received
        self._arrived = 0  # samples received, good or bad
        self._crc_bad = 0
        self._malformed = 0
        self._reader_errors = 0
        self.latest_mode_machine: int | None = None
        """mode_machine of the newest good LowState_ (None before the first); echoed in every LowCmd_."""
        # What read() has consumed / already counted.
        self._seen_good = self._seen_arrived = self._seen_crc = self._seen_malformed = self._seen_errors = 0
        self._last_tick: int | None = None
        self._session: DdsSession | None = None
        self._reader: RawReader | None = None
        self._writer: RawWriter | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> UnitreeDdsBackend:
        options = dict(profile.options)
        options.setdefault("variant", profile.robot)  # the profile's `robot:` unless options say otherwise
        if options["variant"] != profile.robot:
            raise HardwareError(
                f"{profile.source}: options.variant {options['variant']!r} contradicts robot: {profile.robot!r}"
            )
        config = parse_options(UnitreeDdsConfig, options, f"{profile.source}: options")
        return cls(profile.limits, config, timing=profile.timing)

    # -- lifecycle hooks -------------------------------------------------------------------------------------------

    def _where(self) -> str:
        return f"domain {self.config.domain_id} on interface {self.config.interface}"

    def _configure(self) -> None:
        cfg = self.config
        names = [name for _, name in socket.if_nameindex()]
        if cfg.interface not in names:
            raise HardwareError(
                f"unitree_dds: network interface {cfg.interface!r} does not exist; this machine has {names}"
            )
        self._session = DdsSession(cfg.domain_id, interface_config(cfg.interface, lease_s=cfg.lease_s))
        try:
            self._reader = self._session.reader(cfg.lowstate_topic, LowState_, STATE_READER_QOS)
            self._writer = self._session.writer(cfg.lowcmd_topic, LowCmd_, COMMAND_WRITER_QOS)
            self._stop.clear()
            self._thread = threading.Thread(target=self._receive_loop, name="unitree-dds-lowstate", daemon=True)
            self._thread.start()
            with self._cond:
                got = self._cond.wait_for(lambda: self._good > 0, timeout=cfg.state_timeout_s)
                bad = self._arrived - self._good
            if not got:
                detail = f" ({bad} samples arrived, all with a bad CRC or layout)" if bad else ""
                raise HardwareError(
                    f"unitree_dds: no LowState on {cfg.lowstate_topic} in {self._where()} within "
                    f"{cfg.state_timeout_s} s{detail}: is the robot on, the interface right, the built-in controller "
                    "released?"
                )
        except BaseException:
            self._shutdown()
            raise

    def _activate(self) -> None:
        reported = self.latest_mode_machine
        if reported != self.expected_mode_machine:
            raise HardwareError(
                f"unitree_dds: the robot reports mode_machine {_describe_mode_machine(reported)}, but this profile "
                f"drives {self.robot.variant} (mode_machine {_describe_mode_machine(self.expected_mode_machine)}); "
                "refusing to activate: use the profile (variant) of this robot"
            )
        assert self._writer is not None
        if not self._writer.wait_for_match(self.config.state_timeout_s):
            raise HardwareError(
                f"unitree_dds: nothing subscribes to {self.config.lowcmd_topic} in {self._where()} within "
                f"{self.config.state_timeout_s} s; commands would be lost"
            )

    def _deactivate(self) -> None:
        if self.config.deactivate != "disable":
            return
        try:
            self._publish(0.0, 0.0, 0.0, 0.0, 0.0, mode=0)
        except Exception as exc:  # the damping command went out; a lost disable must not stop the shutdown
            self.health.backend_errors += 1
            self._fault(f"disable command on deactivate failed: {exc!r}")

    def _close(self) -> None:
        self._shutdown()

    def _shutdown(self) -> None:
        self._stop.set()
        if self._reader is not None:
            self._reader.wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._session is not None:
            self._session.close()
        self._session = self._reader = self._writer = None

    # -- receiving (reader thread) --------------------------------------------------------------------------------

    def _receive_loop(self) -> None:
        self.apply_io_thread_priority("unitree-dds-lowstate")  # the writer waits on this thread's states
        reader = self._reader
        assert reader is not None
        transcoder = lowstate_transcoder()
        cond = self._cond
        while not self._stop.is_set():
            try:
                reader.wait(0.1)
                if self._stop.is_set():
                    return
                samples = reader.take(16)
            except Exception:
                with cond:
                    self._reader_errors += 1
                self._stop.wait(0.01)
                continue
            for sample in samples:
                now = time.monotonic()
                try:
                    frame = transcoder.from_cdr(sample)
                except FrameError:
                    with cond:
                        self._arrived += 1
                        self._malformed += 1
                    continue
                (stored,) = _U32.unpack_from(frame, LOWSTATE_CRC_OFFSET)
                if crc32_unitree(frame, LOWSTATE_CRC_OFFSET) != stored:
                    with cond:
                        self._arrived += 1
                        self._crc_bad += 1
                    continue
                with cond:
                    self._latest[:] = frame
                    self._latest_stamp = now
                    self.latest_mode_machine = frame[_MODE_MACHINE_OFFSET]
                    self._arrived += 1
                    self._good += 1
                    cond.notify_all()

    # -- protocol hooks -------------------------------------------------------------------------------------------

    def _read(self, state: RobotState) -> bool:
        health, cond = self.health, self._cond
        with cond:
            if self._good == self._seen_good:
                cond.wait_for(lambda: self._good != self._seen_good, timeout=self.timing.read_timeout_s)
            good, arrived, stamp = self._good, self._arrived, self._latest_stamp
            crc_bad, malformed, errors = self._crc_bad, self._malformed, self._reader_errors
            if good != self._seen_good:
                self._frame[:] = self._latest
        # Frame-level faults are counted here, on the caller's thread, so BusHealth has a single writer.
        health.crc_errors += crc_bad - self._seen_crc
        health.malformed_frames += malformed - self._seen_malformed
        health.backend_errors += errors - self._seen_errors
        new_crc, new_malformed = crc_bad > self._seen_crc, malformed > self._seen_malformed
        new_arrivals = arrived != self._seen_arrived
        self._seen_crc, self._seen_malformed, self._seen_errors = crc_bad, malformed, errors
        self._seen_arrived = arrived
        if good == self._seen_good:
            if new_crc:
                state.joint_fault[:] = JointFault.CRC
                self._fault(f"LowState_ with a bad CRC discarded ({crc_bad} so far)")
            elif new_malformed:
                state.joint_fault[:] = JointFault.MALFORMED
                self._fault(f"malformed LowState_ discarded ({malformed} so far)")
            elif not new_arrivals:
                assert self._reader is not None
                gone = self._reader.matched() == 0
                state.joint_fault[:] = JointFault.DISCONNECTED if gone else JointFault.TIMEOUT
                health.timeouts += state.joint_fault.size
                self._fault(
                    f"no publisher of {self.config.lowstate_topic} in {self._where()}"
                    if gone
                    else f"no LowState_ within {self.timing.read_timeout_s * 1e3:.1f} ms"
                )
            return False
        self._seen_good = good
        msg = self._state_codec.decode(self._frame)
        if msg.tick == self._last_tick:
            # The robot's clock did not advance: a repeated state. Links are fine, data is not fresh; the base
            # class turns the joints STALE once their last good stamp is older than stale_after_s.
            state.joint_fault[:] = JointFault.OK
            return False
        self._last_tick = msg.tick
        np.copyto(state.q, msg.q)
        np.copyto(state.dq, msg.dq)
        np.copyto(state.tau_est, msg.tau_est)
        np.maximum(msg.temperature[:, 0], msg.temperature[:, 1], out=state.temperature, casting="unsafe")
        np.copyto(state.motor_error, msg.motorstate)
        np.copyto(state.imu_quat, msg.quaternion)
        np.copyto(state.imu_gyro, msg.gyroscope)
        np.copyto(state.imu_accel, msg.accelerometer)
        np.copyto(state.wireless_remote, msg.wireless_remote)
        state.device_tick = msg.tick
        state.joint_fault[:] = JointFault.OK
        state.joint_stamp[:] = stamp
        return True

    def _write(self, cmd: JointCommand) -> None:
        self._publish(cmd.q, cmd.dq, cmd.tau, cmd.kp, cmd.kd, mode=1)

    def _publish(
        self,
        q: np.ndarray | float,
        dq: np.ndarray | float,
        tau: np.ndarray | float,
        kp: np.ndarray | float,
        kd: np.ndarray | float,
        *,
        mode: int,
    ) -> None:
        """Encode (arrays (num_joints,) or scalars, SI units) with ``mode`` on the driven slots, and publish."""
        echo = self.latest_mode_machine
        if echo is None or echo != self.expected_mode_machine:  # None: no LowState yet, never the expected code
            raise HardwareError(
                f"robot reports mode_machine {echo}, expected {self.expected_mode_machine}: command not sent"
            )
        if self._writer is None:
            raise HardwareError("unitree_dds: not configured")
        frame = self._cmd_codec.encode(q, dq, tau, kp, kd, mode=mode, mode_pr=self.config.mode_pr, mode_machine=echo)
        self._writer.write(self._cmd_cdr.to_cdr(frame))

    # -- introspection ---------------------------------------------------------------------------------------------

    @property
    def lowstate_publishers(self) -> int:
        """Publishers of rt/lowstate currently matched (0 before configure)."""
        return 0 if self._reader is None else self._reader.matched()

    @property
    def lowcmd_subscribers(self) -> int:
        """Subscribers of rt/lowcmd currently matched (0 before configure)."""
        return 0 if self._writer is None else self._writer.matched()

    @property
    def last_tick(self) -> int | None:
        """Tick of the newest LowState_ read() consumed, ms (None before the first)."""
        return self._last_tick
