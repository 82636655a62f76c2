"""The CAN backend itself: CanMitBackend sends one MIT command frame per motor per write() and collects the
replies in read() (one receive path, no Notifier thread), with the per-motor bookkeeping and fault detection of the
package docstring."""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import numpy as np

from g1stack.hw_drivers.backends.can_mit.addressing import reply_keys, resolve_layout
from g1stack.hw_drivers.backends.can_mit.config import (
    AK_TEMP_RANGE,
    DAMIAO_FAULT_MIN,
    MAX_STANDARD_ID,
    MOTOR_DISABLED_WHILE_ACTIVE,
    REPLY_LENGTH,
    CanMitConfig,
    MotorConfig,
)
from g1stack.hw_drivers.backends.joint_map import JointMotorMap
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend, Lifecycle
from g1stack.hw_drivers.codecs import mit_can as mit
from g1stack.hw_drivers.profile import BackendProfile, parse_options
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState


class CanMitBackend(HardwareBackend):
    """MIT-protocol motors on one CAN bus, one motor per joint.

    Args:
        limits: the joints (their order is the backend's) and their limits.
        config: bus and motors (see :class:`CanMitConfig`); checked in ``configure()``.
        timing: read timeout, staleness, damping.

    Attributes (after configure): ``motors`` in joint order; ``codec_clamps`` per joint, how many commands the
    motor's representable range clamped (beyond the joint limits' clamping). Shape: (num_joints,), int64.
    """

    backend_name = "can"

    def __init__(self, limits: JointLimits, config: CanMitConfig, *, timing: BackendTiming | None = None) -> None:
        super().__init__(limits, timing=timing)
        self.config = config
        self.bus: can.BusABC | None = None
        n = self.limits.num_joints
        self.motors: tuple[MotorConfig, ...] = ()
        self.codec_clamps = np.zeros(n, dtype=np.int64)
        self.foreign_frames = 0
        """Remote or extended-id frames that passed the bus filters and were ignored."""
        self.late_replies = 0
        """Frames still queued when the next command went out (their read had timed out): discarded."""
        # Per-cycle reply bookkeeping, filled by _collect and consumed by _finish.
        self._outstanding = np.zeros(n, dtype=bool)  # a frame was sent and its reply not yet accounted for
        self._got = np.zeros(n, dtype=bool)  # a decodable, plausible-so-far reply arrived
        self._new = np.zeros(n, dtype=bool)  # … and it differs from that motor's previous reply
        self._bad = np.zeros(n, dtype=bool)  # a reply arrived but was discarded
        self._p, self._v, self._t = np.zeros(n), np.zeros(n), np.zeros(n)  # motor side, as decoded
        self._temp = np.full(n, np.nan)
        self._err = np.zeros(n, dtype=np.uint32)
        self._last_raw: list[bytes | None] = [None] * n
        self._fresh_pending = False  # activate()/set_zero() decoded replies the next read() reports as fresh
        self._motors_enabled = False
        # Scratch for the vectorised conversions (no allocation per cycle).
        self._wq, self._wdq, self._wkp, self._wkd, self._wtau = (np.zeros(n) for _ in range(5))
        self._sq, self._sdq, self._stau = np.zeros(n), np.zeros(n), np.zeros(n)
        self._mask, self._mask2 = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        self._codec_clamped = np.zeros(n, dtype=bool)
        self._deadline = np.zeros(n)

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> CanMitBackend:
        config = parse_options(CanMitConfig, profile.options, f"{profile.source}: options")
        return cls(profile.limits, config, timing=profile.timing)

    def buses(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        return ((f"can:{self.config.channel}", self.joint_names),)

    # -- configure -------------------------------------------------------------------------------------------

    def _configure(self) -> None:
        self._build_tables()
        cfg = self.config
        reply_ids = sorted({int(a) for a in self._reply_arb})
        filters = [{"can_id": a, "can_mask": MAX_STANDARD_ID, "extended": False} for a in reply_ids]
        try:
            self.bus = can.Bus(
                interface=cfg.interface,
                channel=cfg.channel,
                bitrate=cfg.bitrate,
                can_filters=filters,
                receive_own_messages=False,
                **cfg.bus_options,
            )
        except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
            hint = (
                f" (does it exist? `ip link show {cfg.channel}`; a test bus: `ip link add dev vcan0 type vcan`)"
                if cfg.interface == "socketcan"
                else ""
            )
            raise HardwareError(
                f"can: cannot open interface {cfg.interface!r} channel {cfg.channel!r}: {exc}{hint}"
            ) from None

    def _build_tables(self) -> None:
        """Check the motor list against the joints and build the per-joint arrays (joint order)."""
        cfg, names = self.config, self.joint_names
        index = {n: i for i, n in enumerate(names)}
        problems: list[str] = []
        by_joint: dict[str, int] = {}
        by_id: dict[int, int] = {}
        for k, m in enumerate(cfg.motors):
            who = f"motors[{k}] ({m.joint}, can_id {m.can_id})"
            if m.joint not in index:
                problems.append(f"{who}: joint {m.joint!r} is not one of the profile's joints")
            elif m.joint in by_joint:
                problems.append(f"{who}: joint {m.joint!r} already driven by motors[{by_joint[m.joint]}]")
            else:
                by_joint[m.joint] = k
            if m.can_id in by_id:
                problems.append(f"{who}: can_id {m.can_id} already used by motors[{by_id[m.can_id]}]")
            else:
                by_id[m.can_id] = k
            try:
                mit.motor_ranges(m.model)
            except mit.UnknownMotorModel as exc:
                problems.append(f"{who}: {exc}")
        missing = [n for n in names if n not in by_joint]
        if missing:
            problems.append(f"joints without a motor entry: {missing}")
        if problems:
            raise HardwareError("can: bad motor list:\n  " + "\n  ".join(problems))
        motors = tuple(cfg.motors[by_joint[n]] for n in names)
        ranges = tuple(mit.motor_ranges(m.model) for m in motors)
        # Built over the profile's order so that a clash names the entries as the user wrote them.
        self._keys = {key: index[cfg.motors[k].joint] for key, k in reply_keys(cfg.motors, cfg.host_id).items()}
        self._reply_arb = np.array([cfg.host_id if m.reply_id is None else m.reply_id for m in motors])
        clash = sorted(set(self._reply_arb.tolist()) & set(by_id))
        if clash:
            raise HardwareError(
                f"can: replies on id(s) {[hex(c) for c in clash]} would reach the motor(s) with that can_id as "
                "commands; choose host_id / reply_id apart from every can_id"
            )
        layouts = tuple(resolve_layout(m, r) for m, r in zip(motors, ranges, strict=True))
        for m, r, lay in zip(motors, ranges, layouts, strict=True):
            if lay == "damiao" and not r.err_in_id_byte:
                raise HardwareError(f"can: motor {m.joint} (can_id {m.can_id}): layout 'damiao' needs a DM model")
        self.motors, self._ranges, self._layouts = motors, ranges, layouts
        self._min_len = tuple(REPLY_LENGTH[lay] for lay in layouts)
        d = np.array([m.direction for m in motors], dtype=np.float64)
        g = np.array([m.gear_ratio for m in motors], dtype=np.float64)
        self.joint_map = JointMotorMap(d, np.array([m.zero_offset for m in motors], dtype=np.float64), g)
        """Joint ↔ motor (direction, zero offset, gear ratio), joint order."""
        p_min = np.array([r.p_min for r in ranges])
        p_max = np.array([r.p_max for r in ranges])
        lim = self.limits
        # The joint range must map inside the motor's representable positions, clear of the two edge codes that
        # the reader rejects as saturated.
        edge = 2.0 * np.array([r.quantum("p") for r in ranges])
        lo_m, hi_m = self.joint_map.range_to_motor(lim.lower, lim.upper)
        outside = (lo_m < p_min + edge) | (hi_m > p_max - edge)
        if outside.any():
            bad = [
                f"{motors[i].joint} [{lim.lower[i]:.4g}, {lim.upper[i]:.4g}] rad → motor [{lo_m[i]:.4g}, "
                f"{hi_m[i]:.4g}] rad, {motors[i].model} represents ±{ranges[i].p_max:g}"
                for i in np.flatnonzero(outside)
            ]
            raise HardwareError(
                "can: joint limits outside the motor's position range (lower gear_ratio or move zero_offset): "
                + "; ".join(bad)
            )
        # Targets are kept one code inside the limits: the motor decodes codes by truncation, so a value at a
        # limit could decode up to one code beyond it (which side depends on the direction).
        q_code = np.array([r.quantum("p") for r in ranges]) / g
        v_code = np.array([r.quantum("v") for r in ranges]) / g
        t_code = np.array([r.quantum("t") for r in ranges]) * g
        pad = 1.0 + 1e-6
        self._q_lo, self._q_hi = lim.lower + pad * q_code, lim.upper - pad * q_code
        self._dq_max = np.maximum(lim.velocity - pad * v_code, 0.0)
        self._tau_max = np.maximum(lim.effort - pad * t_code, 0.0)
        self._q_plaus_lo = lim.lower - self.config.position_margin
        self._q_plaus_hi = lim.upper + self.config.position_margin
        self._idle_q = np.clip(0.0, self._q_lo, self._q_hi)
        self._timeouts = np.array(
            [self.timing.read_timeout_s if m.reply_timeout_s is None else m.reply_timeout_s for m in motors]
        )
        self._has_temp = np.array([lay != "plain" for lay in layouts])
        self._msgs = [
            can.Message(arbitration_id=m.can_id, is_extended_id=False, data=bytearray(mit.COMMAND_SIZE)) for m in motors
        ]

    # -- lifecycle hooks -------------------------------------------------------------------------------------

    def _activate(self) -> None:
        cfg, n = self.config, self.limits.num_joints
        self._drain()
        # A zero-gain, zero-torque command first: some firmware executes the last command it stored the moment it
        # enters motor mode (canmotorlib's "initial kick"); this makes that command harmless.
        self._send_idle(np.ones(n, dtype=bool))
        self._exchange(cfg.enable_timeout_s)
        answered = np.zeros(n, dtype=bool)
        for _ in range(cfg.enable_attempts):
            todo = ~answered
            self._send_special(mit.MitSpecial.ENTER_MOTOR_MODE, todo)
            answered |= self._exchange(cfg.enable_timeout_s)
            if answered.all():
                break
        if not answered.all():
            # Leave nothing enabled behind: the backend stays INACTIVE.
            self._send_special(mit.MitSpecial.EXIT_MOTOR_MODE, answered)
            self._exchange(cfg.enable_timeout_s)
            silent = ", ".join(
                f"{m.joint} (can_id {m.can_id})" for m, ok in zip(self.motors, answered, strict=True) if not ok
            )
            raise HardwareError(
                f"can: no answer to enter-motor-mode from {silent} on {cfg.interface} {cfg.channel!r} after "
                f"{cfg.enable_attempts} tries of {cfg.enable_timeout_s:g} s (power, wiring, id, bitrate?)"
            )
        self._motors_enabled = True

    def _deactivate(self) -> None:
        # The template has just sent the damping command; collect its replies, then leave motor mode.
        cfg, n = self.config, self.limits.num_joints
        self._motors_enabled = False
        self._exchange(self.timing.read_timeout_s)
        answered = np.zeros(n, dtype=bool)
        for _ in range(cfg.enable_attempts):
            self._send_special(mit.MitSpecial.EXIT_MOTOR_MODE, ~answered)
            answered |= self._exchange(cfg.enable_timeout_s)
            if answered.all():
                return
        silent = [m.joint for m, ok in zip(self.motors, answered, strict=True) if not ok]
        # Not raised: deactivate runs on shutdown paths; the motors' own CAN timeout zeroes their commands.
        self._fault(f"exit-motor-mode not confirmed by {silent}")

    def _close(self) -> None:
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception as exc:  # _close must not raise
                self._fault(f"bus shutdown failed: {exc!r}")

    def set_zero(self, joint: str) -> None:
        """Make ``joint``'s motor take its current position as zero (the joint then reads its ``zero_offset``).

        Put the joint at its ``zero_offset`` pose first. Allowed only while INACTIVE (motors out of motor mode);
        bgkatz firmware and Damiao store the zero in the motor. Raises HardwareError if the motor does not answer.
        """
        with self._lock:
            self._require(Lifecycle.INACTIVE, action="set zero")
            if joint not in self.joint_names:
                raise HardwareError(f"can: set_zero: unknown joint {joint!r}")
            mask = np.zeros(self.limits.num_joints, dtype=bool)
            mask[self.joint_names.index(joint)] = True
            self._drain()
            self._send_special(mit.MitSpecial.SET_ZERO, mask)
            if not (self._exchange(self.config.enable_timeout_s) & mask).any():
                m = self.motors[int(np.flatnonzero(mask)[0])]
                raise HardwareError(f"can: no answer to set-zero from {m.joint} (can_id {m.can_id})")

    # -- write -----------------------------------------------------------------------------------------------

    def _write(self, cmd: JointCommand) -> None:
        lim = self.limits
        q, dq, kp, kd, tau = self._wq, self._wdq, self._wkp, self._wkd, self._wtau
        # Within the limits once more (the template clamped user commands; damping and polls come here directly),
        # kept one code inside them (see _build_tables).
        np.clip(cmd.q, self._q_lo, self._q_hi, out=q)
        np.clip(cmd.dq, -self._dq_max, self._dq_max, out=dq)
        np.clip(cmd.kp, 0.0, lim.kp_max, out=kp)
        np.clip(cmd.kd, 0.0, lim.kd_max, out=kd)
        np.clip(cmd.tau, -self._tau_max, self._tau_max, out=tau)
        # Joint → motor, in place: p = d·(q − q0)·g, v = d·g·dq, kp/g², kd/g², t = d·tau/g.
        m = self.joint_map
        m.position_to_motor(q, out=q)
        m.velocity_to_motor(dq, out=dq)
        m.gain_to_motor(kp, out=kp)
        m.gain_to_motor(kd, out=kd)
        m.torque_to_motor(tau, out=tau)
        clamped = self._codec_clamped
        self._send_commands(q, dq, kp, kd, tau, clamped)
        if clamped.any():
            # The motor's range clamped what the joint limits allowed: reported like a limit clamp.
            self.codec_clamps += clamped
            result = self._result
            if not result.clamped:
                result.clamped = True
                self.health.clamped_commands += 1
            joints = result.clamped_joints
            assert joints is not None  # the template allocates it
            np.logical_or(joints, clamped, out=joints)

    def _send_commands(
        self, p: np.ndarray, v: np.ndarray, kp: np.ndarray, kd: np.ndarray, t: np.ndarray, clamped: np.ndarray
    ) -> None:
        """Encode and send one command frame per motor (motor-side values); ``clamped`` (out) marks codec clamps."""
        bus = self._bus()
        # Whatever is queued now arrived after the read that awaited it gave up: late, and no answer to what is sent
        # next. (A reply later still, inside the next read, cannot be told from the answer to the next command.)
        while (late := bus.recv(timeout=0.0)) is not None:
            if late.is_error_frame:
                self.health.crc_errors += 1
            else:
                self.late_replies += 1
        clamped[:] = False
        failed = []
        timeout = self.config.send_timeout_s
        rows = zip(self._ranges, self._msgs, p.tolist(), v.tolist(), kp.tolist(), kd.tolist(), t.tolist(), strict=True)
        for i, (ranges, msg, pi, vi, kpi, kdi, ti) in enumerate(rows):
            frame, fields = mit.encode_command(ranges, pi, vi, kpi, kdi, ti)
            if fields:
                clamped[i] = True
            msg.data[:] = frame
            try:
                bus.send(msg, timeout=timeout)
            except can.CanError:
                failed.append(i)
        # Every motor is awaited, including those whose frame failed: they time out, per joint.
        self._outstanding[:] = True
        if failed:
            raise HardwareError(f"can: send failed for {[self.motors[i].joint for i in failed]}")

    def _send_idle(self, mask: np.ndarray) -> None:
        """A zero-gain, zero-torque command (inert in any motor mode) to the motors in ``mask``."""
        p = self._sq
        self.joint_map.position_to_motor(self._idle_q, out=p)
        self._send_frames(mask, lambda i: mit.encode_command(self._ranges[i], float(p[i]), 0.0, 0.0, 0.0, 0.0).frame)

    def _send_special(self, frame: mit.MitSpecial, mask: np.ndarray) -> None:
        self._send_frames(mask, lambda i: bytes(frame))

    def _send_frames(self, mask: np.ndarray, frame_of: Callable[[int], bytes]) -> None:
        bus = self._bus()
        for i in np.flatnonzero(mask):
            msg = self._msgs[i]
            msg.data[:] = frame_of(int(i))
            try:
                bus.send(msg, timeout=self.config.send_timeout_s)
            except can.CanError as exc:
                self._fault(f"send to {self.motors[i].joint} failed: {exc!r}")
            self._outstanding[i] = True

    def _bus(self) -> can.BusABC:
        if self.bus is None:
            raise HardwareError("can: bus is not open")
        return self.bus

    # -- read ------------------------------------------------------------------------------------------------

    def _read(self, state: RobotState) -> bool:
        if self.config.poll_when_inactive and self.lifecycle is Lifecycle.INACTIVE and not self._outstanding.any():
            self._send_idle(np.ones(self.limits.num_joints, dtype=bool))
        self._collect(self._timeouts)
        fresh = self._finish(state)
        fresh, self._fresh_pending = fresh or self._fresh_pending, False
        return fresh

    def _exchange(self, timeout_s: float) -> np.ndarray:
        """Collect the replies to what was just sent (waiting up to ``timeout_s``) into the state; who answered."""
        self._deadline[:] = timeout_s
        self._collect(self._deadline)
        answered = self._got.copy()
        if self._finish(self.state):
            self._fresh_pending = True
        return answered

    def _drain(self) -> None:
        """Discard everything queued (late replies of an earlier session or cycle)."""
        bus = self._bus()
        while bus.recv(timeout=0.0) is not None:
            pass

    def _collect(self, timeouts: np.ndarray) -> None:
        """Receive until every outstanding motor answered or the longest of their timeouts passed, then drain."""
        bus = self._bus()
        outstanding = self._outstanding
        pending = int(np.count_nonzero(outstanding))
        wait = float(timeouts.max(initial=0.0, where=outstanding)) if pending else 0.0
        deadline = time.monotonic() + wait
        answered = self._mask2
        answered[:] = False
        while True:
            remaining = deadline - time.monotonic() if pending > 0 else 0.0
            msg = bus.recv(timeout=max(remaining, 0.0))
            if msg is None:
                return
            i = self._handle(msg)
            if i is not None and outstanding[i] and not answered[i]:
                answered[i] = True
                pending -= 1

    def _handle(self, msg: can.Message) -> int | None:
        """Decode one received frame into the per-motor buffers; returns the motor index it came from, if known."""
        health = self.health
        if msg.is_error_frame:
            # The CAN controller saw a bad frame on the wire (CRC, stuffing, form): CAN's own checksum failed.
            health.crc_errors += 1
            self._fault(f"CAN error frame 0x{msg.arbitration_id:X}")
            return None
        if msg.is_remote_frame or msg.is_extended_id:
            self.foreign_frames += 1
            return None
        data = msg.data
        if not data:
            health.malformed_frames += 1
            self._fault(f"empty frame on id 0x{msg.arbitration_id:X}")
            return None
        i = self._keys.get(msg.arbitration_id << 8 | data[0])
        if i is None:
            health.malformed_frames += 1
            self._fault(f"reply from unknown motor id 0x{data[0]:02X} on id 0x{msg.arbitration_id:X}")
            return None
        size = len(data)
        if size < self._min_len[i] or size > mit.REPLY_MAX_SIZE:
            return self._reject(i, f"{size}-byte reply ({self._layouts[i]} layout needs {self._min_len[i]})")
        p_code = data[1] << 8 | data[2]
        if p_code == 0 or p_code == 0xFFFF:
            return self._reject(i, "position at the edge of the motor's range (saturated)")
        raw = bytes(data)
        reply = mit.decode_reply(self._ranges[i], raw)
        self._p[i], self._v[i], self._t[i] = reply.p, reply.v, reply.t
        layout = self._layouts[i]
        if layout == "ak":
            lo, hi = AK_TEMP_RANGE
            self._temp[i] = mit.uint_to_float(raw[6], lo, hi, 8)
            self._err[i] = raw[7]
        elif layout == "damiao":
            self._temp[i] = max(raw[6], raw[7])  # MOS and rotor temperature, °C: the hotter one
            code = reply.error or 0
            err = code if code >= DAMIAO_FAULT_MIN else 0
            if self._motors_enabled and code == 0:
                err |= MOTOR_DISABLED_WHILE_ACTIVE
            self._err[i] = err
        elif reply.error is not None:  # a DM model read with the plain layout: its state nibble still counts
            self._err[i] = reply.error if reply.error >= DAMIAO_FAULT_MIN else 0
        if raw != self._last_raw[i]:
            self._new[i] = True
        self._last_raw[i] = raw
        self._got[i] = True
        return i

    def _reject(self, i: int, why: str) -> int:
        self.health.malformed_frames += 1
        self._bad[i] = True
        self._fault(f"{self.motors[i].joint} (can_id {self.motors[i].can_id}): {why}")
        return i

    def _finish(self, state: RobotState) -> bool:
        """Map the collected replies to joints, set the per-joint faults and reset the cycle; True if fresh."""
        got, bad, new, health = self._got, self._bad, self._new, self.health
        q, dq, tau, mask = self._sq, self._sdq, self._stau, self._mask
        # Motor → joint: q = d·p/g + q0, dq = d·v/g, tau = d·g·t.
        self.joint_map.state_to_joint(self._p, self._v, self._t, q, dq, tau)
        # Plausibility: a position far outside the joint's limits is a corrupted field or a wrong zero offset.
        np.less(q, self._q_plaus_lo, out=mask)
        mask |= q > self._q_plaus_hi
        mask &= got
        if mask.any():
            health.malformed_frames += int(np.count_nonzero(mask))
            i = int(np.flatnonzero(mask)[0])
            self._fault(f"{self.joint_names[i]}: reply position {q[i]:.4g} rad is outside its limits (corrupt?)")
            bad |= mask
            got &= ~mask
        np.copyto(state.q, q, where=got)
        np.copyto(state.dq, dq, where=got)
        np.copyto(state.tau_est, tau, where=got)
        np.logical_and(got, self._has_temp, out=mask)
        np.copyto(state.temperature, self._temp, where=mask)
        np.copyto(state.motor_error, self._err, where=got)
        fresh_mask = self._mask2
        np.logical_and(got, new, out=fresh_mask)
        fresh = bool(fresh_mask.any())
        if fresh:
            np.copyto(state.joint_stamp, time.monotonic(), where=fresh_mask)
        faults = state.joint_fault
        np.copyto(faults, int(JointFault.OK), where=got)
        if self.config.max_temperature_c is not None:
            np.greater(state.temperature, self.config.max_temperature_c, out=mask)
            mask &= got
            np.copyto(faults, int(JointFault.OVER_TEMPERATURE), where=mask)
        np.logical_and(bad, ~got, out=mask)
        np.copyto(faults, int(JointFault.MALFORMED), where=mask)
        # TIMEOUT: awaited, nothing usable arrived.
        np.logical_or(got, bad, out=mask)
        np.logical_and(self._outstanding, ~mask, out=mask)
        missing = int(np.count_nonzero(mask))
        if missing:
            np.copyto(faults, int(JointFault.TIMEOUT), where=mask)
            health.timeouts += missing
            i = int(np.flatnonzero(mask)[0])
            m = self.motors[i]
            self._fault(f"no reply from {missing} motor(s), e.g. {m.joint} (can_id {m.can_id})")
        for a in (self._outstanding, got, bad, new):
            a[:] = False
        return fresh
