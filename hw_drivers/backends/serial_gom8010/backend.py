"""The serial backend itself: GoM8010Backend joins the ports' workers into one robot (the command and reply
buffers, cycle requests, lifecycle hooks, the fault codes of read()); see the package docstring for the design."""

from __future__ import annotations

import threading
import time
from typing import ClassVar

import numpy as np

from g1stack.hw_drivers.backends.serial_gom8010.config import GoM8010Options
from g1stack.hw_drivers.backends.serial_gom8010.rotor_map import RotorMap, fit_limits
from g1stack.hw_drivers.backends.serial_gom8010.worker import (
    _CRC,
    _DISCONNECTED,
    _MALFORMED,
    _OK,
    _TIMEOUT,
    PortStats,
    _PortWorker,
    require_pyserial,
)
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend
from g1stack.hw_drivers.bus_workers import LostBuses
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.profile import BackendProfile, parse_options
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState

# Columns of the per-joint reply array the workers fill (joint order). _SAME counts consecutive identical FOC
# readings, _RUN is when the current run of identical readings began.
_Q, _DQ, _TAU, _TEMP, _ERR, _MODE, _STATUS, _STAMP, _SEQ, _SAME, _RUN = range(11)
_NFIELDS = 11
# Columns of the per-motor command array the workers read (bus order): mode, then rotor q, dq, tau, kp, kd.
_CMD_MODE = 0

_STATUS_TEXT = {
    _TIMEOUT: "no reply in time",
    _CRC: "bad CRC",
    _MALFORMED: "malformed reply",
    _DISCONNECTED: "port lost",
}


class GoM8010Backend(HardwareBackend):
    """GO-M8010-6 motors on one or more RS-485 ports (see the module docstring).

    Args:
        limits: the joints and their limits (tightened to what the codec can carry, see :func:`fit_limits`).
        options: ports and motors; every joint of ``limits`` must have exactly one motor and vice versa.
        timing: read timeout, stale age, damping kd.
    """

    backend_name: ClassVar[str] = "serial"

    def __init__(self, limits: JointLimits, options: GoM8010Options, *, timing: BackendTiming | None = None) -> None:
        require_pyserial()
        motors = {m.joint: (p, m) for p in options.ports for m in p.motors}
        names = limits.joint_names
        missing = [n for n in names if n not in motors]
        extra = [j for j in motors if j not in names]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"joints {missing} have no motor in options.ports")
            if extra:
                parts.append(f"motors for {extra} drive joints that are not in the profile's joints")
            raise HardwareError("serial: " + "; ".join(parts))
        index = {n: i for i, n in enumerate(names)}
        bus = [index[m.joint] for p in options.ports for m in p.motors]  # bus order → joint index
        self.options = options
        self._b2j = np.array(bus, dtype=np.int64)
        direction = np.array([motors[n][1].direction for n in names], dtype=np.float64)
        offset = np.array([motors[n][1].zero_offset for n in names])
        gear = np.array([motors[n][1].gear_ratio for n in names])
        self.rotor_map = RotorMap(direction, offset, gear)
        """Joint order."""
        self._bus_map = self.rotor_map.take(self._b2j)
        super().__init__(fit_limits(limits, self.rotor_map), timing=timing)
        n = len(names)
        self._where = {n: (p.device, motors[n][1].id) for n, (p, _m) in motors.items()}
        # Commands, bus order. _stage is written by _write only; _front is what the workers read, under _cmd_lock.
        self._gather = np.zeros((5, n))
        self._stage = np.zeros((6, n))
        self._front = np.zeros((n, 6))  # rows: a motor's [mode, q, dq, tau, kp, kd], contiguous per port
        self._cmd_lock = threading.Lock()
        # Replies, joint order: _live is written by the workers under _res_lock; _snap is _read's copy.
        self._live = np.zeros((_NFIELDS, n))
        self._live[[_Q, _DQ, _TAU]] = np.nan  # no previous reading yet (frozen detection compares with it)
        self._live[_STATUS] = _TIMEOUT
        self._snap = np.zeros((_NFIELDS, n))
        self._res_lock = threading.Lock()
        self._consumed = np.zeros(n)  # _SEQ of the last reply each joint's read consumed
        self._qj, self._dqj, self._tauj = np.zeros(n), np.zeros(n), np.zeros(n)
        self._fresh, self._ok, self._mask = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
        self._codes = np.zeros(n, dtype=np.uint8)
        # Cycle generations.
        self._gen_lock = threading.Lock()
        self._gen = 0  # last requested
        self._read_gen = 0  # what the previous read waited for
        self._folded = {"crc": 0, "malformed": 0, "clamps": 0}
        self._workers: list[_PortWorker] = []
        start = 0
        for i, p in enumerate(options.ports):
            self._workers.append(_PortWorker(self, i, p, start, [index[m.joint] for m in p.motors]))
            start += len(p.motors)
        self._sync_timeout = max(len(p.motors) for p in options.ports) * options.reply_timeout_s + 0.25
        if not options.parallel_ports:  # the last port starts when all the others are done
            self._sync_timeout = sum(len(p.motors) for p in options.ports) * options.reply_timeout_s + 0.25
        # Lost ports (LostBuses): per port its joints (index arrays) and scratch, so read() allocates nothing.
        self.bus_loss = LostBuses(self.buses(), options.bus_lost_after_s, self._fault)
        self._port_joints = [np.array(w.joints, dtype=np.int64) for w in self._workers]
        self._port_scratch = [(np.zeros(len(w.joints), np.uint8), np.zeros(len(w.joints), bool),
                               np.zeros(len(w.joints), bool)) for w in self._workers]  # fmt: skip

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> GoM8010Backend:
        options = parse_options(GoM8010Options, profile.options, f"{profile.source}: options")
        with profile.naming_errors():
            return cls(profile.limits, options, timing=profile.timing)

    def buses(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        return tuple((f"serial:{p.device}", tuple(m.joint for m in p.motors)) for p in self.options.ports)

    # -- what workers call (their threads) --------------------------------------------------------------------

    def _command_rows(self, start: int, stop: int) -> list[list[float]]:
        with self._cmd_lock:
            rows: list[list[float]] = self._front[start:stop].tolist()
        return rows

    def _store(self, j: int, status: int, reply: go.GoReply | None, now: float) -> None:
        live = self._live
        with self._res_lock:
            if reply is not None:
                previous = (live[_Q, j], live[_DQ, j], live[_TAU, j])
                same = reply.mode == go.GoMode.FOC and (reply.q, reply.dq, reply.tau) == previous
                live[_Q, j], live[_DQ, j], live[_TAU, j] = reply.q, reply.dq, reply.tau
                live[_TEMP, j], live[_ERR, j], live[_MODE, j] = reply.temperature, reply.error, reply.mode
                if not same:
                    live[_SAME, j] = 0.0
                    live[_RUN, j] = live[_STAMP, j] = now
                else:
                    live[_SAME, j] += 1.0
                    limit = self.options.frozen_replies
                    # Frozen: the data last moved when the run began; until then, a repeat is still fresh.
                    live[_STAMP, j] = live[_RUN, j] if limit and live[_SAME, j] >= limit - 1 else now
            live[_STATUS, j] = status
            live[_SEQ, j] += 1

    def _store_port(self, worker: _PortWorker, status: int, first: int = 0) -> None:
        with self._res_lock:
            for j in worker.joints[first:]:
                self._live[_STATUS, j] = status
                self._live[_SEQ, j] += 1

    # -- cycles ----------------------------------------------------------------------------------------------

    def _request_locked(self) -> int:
        self._gen += 1
        for w in self._workers:
            w.request(self._gen)
        return self._gen

    def _set_front(self, mode: int) -> None:
        """Every motor gets ``mode`` with zero gains and torque (a BRAKE query, or FOC at zero torque: passive).

        The position target is the motor's last measured position, clipped into the joint limits: with kp = 0 it
        has no effect, but no frame ever carries a target beyond the limits (zero on the rotor would be the joint's
        zero_offset, which may lie outside them). Before any reply, the middle of the joint range.
        """
        with self._res_lock:
            q_rotor = self._live[_Q].copy()
        cmd = JointCommand.zeros(self.joint_names)  # (a lifecycle transition: allocating is fine here)
        self.rotor_map.state_to_joint(q_rotor, q_rotor, q_rotor, cmd.q, cmd.dq, cmd.tau)
        lim = self.limits
        np.copyto(cmd.q, 0.5 * (lim.lower + lim.upper), where=~np.isfinite(cmd.q))
        np.clip(cmd.q, lim.lower, lim.upper, out=cmd.q)
        cmd.dq[:] = cmd.tau[:] = 0.0
        self._publish(cmd, mode)

    def _sync_cycle(self) -> tuple[np.ndarray, np.ndarray]:
        """Run one cycle and wait for it. Returns (status per joint, the replies (_NFIELDS, n)); joint order."""
        with self._res_lock:
            before = self._live[_SEQ].copy()
        with self._gen_lock:
            gen = self._request_locked()
        deadline = time.monotonic() + self._sync_timeout
        for w in self._workers:
            w.wait_done(gen, deadline)
        with self._res_lock:
            snap = self._live.copy()
        status = np.where(snap[_SEQ] > before, snap[_STATUS], _TIMEOUT)
        return status, snap

    def _describe(self, bad: np.ndarray, status: np.ndarray, what: str) -> str:
        items = []
        for j in np.flatnonzero(bad):
            name = self.joint_names[j]
            device, mid = self._where[name]
            reason = _STATUS_TEXT.get(int(status[j]), what)
            items.append(f"{name} (port {device}, id {mid}): {reason}")
        return "; ".join(items)

    # -- protocol hooks --------------------------------------------------------------------------------------

    def _configure(self) -> None:
        try:
            for w in self._workers:
                w.open()
            for w in self._workers:
                w.start()
            self._set_front(go.GoMode.BRAKE)  # safe whatever mode the motors were left in
            status, _ = self._sync_cycle()
            bad = status != _OK
            if bad.any():
                raise HardwareError(
                    f"serial: no valid reply to a BRAKE query (reply timeout {self.options.reply_timeout_s * 1e3:g} "
                    f"ms) from {int(bad.sum())} motor(s): {self._describe(bad, status, 'no reply')} "
                    "(check the id, the wiring and the motor's power)"
                )
        except BaseException:
            self._shutdown()
            raise

    def _activate(self) -> None:
        self._set_front(go.GoMode.FOC)  # FOC at zero gains and torque: powered, passive
        status, snap = self._sync_cycle()
        bad = status != _OK
        wrong_mode = ~bad & (snap[_MODE] != go.GoMode.FOC)
        if bad.any() or wrong_mode.any():
            self._set_front(go.GoMode.BRAKE)
            self._sync_cycle()
            parts = []
            if bad.any():
                parts.append(self._describe(bad, status, "no reply"))
            if wrong_mode.any():
                parts.append(self._describe(wrong_mode, status, "did not enter FOC mode"))
            raise HardwareError("serial: activation failed (motors back in BRAKE): " + "; ".join(parts))

    def _write(self, cmd: JointCommand) -> None:
        self._publish(cmd, go.GoMode.FOC)
        with self._gen_lock:
            self._request_locked()

    def _publish(self, cmd: JointCommand, mode: int) -> None:
        """Joint-side ``cmd`` → rotor units in bus order (staging buffer) → the workers' command buffer."""
        b2j, gather, stage = self._b2j, self._gather, self._stage
        for row, src in enumerate((cmd.q, cmd.dq, cmd.tau, cmd.kp, cmd.kd)):
            np.take(src, b2j, out=gather[row])
        self._bus_map.command_to_rotor(gather[0], gather[1], gather[2], gather[3], gather[4], stage[1:])
        stage[_CMD_MODE] = mode
        with self._cmd_lock:
            np.copyto(self._front.T, stage)

    def _read(self, state: RobotState) -> bool:
        with self._gen_lock:
            previous = self._read_gen
            if self._gen == previous:  # nothing on the bus since the last read: ask the motors
                self._request_locked()
            # Wait for the cycle a port is running if it was requested after the last read (it carries a command
            # written since); otherwise for the newest requested one.
            targets = [w.started if w.done < w.started and w.started > previous else self._gen for w in self._workers]
            self._read_gen = min(targets)
        now = time.monotonic()
        deadline = now + self.timing.read_timeout_s
        lost = self.bus_loss.lost
        for i, (w, target) in enumerate(zip(self._workers, targets, strict=True)):
            w.wait_done(target, now if lost[i] else deadline)  # a lost port is not waited for
        snap = self._snap
        with self._res_lock:
            np.copyto(snap, self._live)
        fresh, ok, mask, codes = self._fresh, self._ok, self._mask, self._codes
        np.greater(snap[_SEQ], self._consumed, out=fresh)
        np.copyto(self._consumed, snap[_SEQ])
        np.equal(snap[_STATUS], _OK, out=ok)
        ok &= fresh
        self.rotor_map.state_to_joint(snap[_Q], snap[_DQ], snap[_TAU], self._qj, self._dqj, self._tauj)
        np.copyto(state.q, self._qj, where=ok)
        np.copyto(state.dq, self._dqj, where=ok)
        np.copyto(state.tau_est, self._tauj, where=ok)
        np.copyto(state.temperature, snap[_TEMP], where=ok)
        np.copyto(state.motor_error, snap[_ERR], where=ok, casting="unsafe")
        # Fresh data = a good reply whose readings moved (a frozen motor keeps its old stamp and goes STALE).
        np.greater(snap[_STAMP], state.joint_stamp, out=mask)
        mask &= ok
        advanced = bool(mask.any())
        np.copyto(state.joint_stamp, snap[_STAMP], where=ok)
        # Fault codes: the exchange's own status when fresh, TIMEOUT when the reply did not come in time.
        np.copyto(codes, snap[_STATUS], casting="unsafe")
        np.logical_not(fresh, out=mask)
        codes[mask] = _TIMEOUT
        np.greater(snap[_TEMP], self.options.max_temperature_c, out=mask)
        mask &= ok
        codes[mask] = JointFault.OVER_TEMPERATURE
        now = time.monotonic()
        for i, (idx, (port_codes, answered, scratch)) in enumerate(zip(self._port_joints, self._port_scratch,
                                                                       strict=True)):  # fmt: skip
            np.take(codes, idx, out=port_codes)
            np.not_equal(port_codes, _TIMEOUT, out=answered)
            np.not_equal(port_codes, _DISCONNECTED, out=scratch)
            answered &= scratch
            if self.bus_loss.update(i, bool(answered.any()), now):
                np.put(codes, idx, _DISCONNECTED)
        np.copyto(state.joint_fault, codes)
        health = self.health
        health.timeouts += int(np.count_nonzero(codes == _TIMEOUT))
        self._fold_worker_counters()
        return advanced

    def _fold_worker_counters(self) -> None:
        """Add the workers' frame counters (their own ints) to ``health`` (written by this thread only)."""
        crc = sum(w.crc_errors for w in self._workers)
        malformed = sum(w.malformed for w in self._workers)
        clamps = sum(w.codec_clamps for w in self._workers)
        folded, health = self._folded, self.health
        health.crc_errors += crc - folded["crc"]
        health.malformed_frames += malformed - folded["malformed"]
        health.clamped_commands += clamps - folded["clamps"]
        folded["crc"], folded["malformed"], folded["clamps"] = crc, malformed, clamps

    def _deactivate(self) -> None:
        # The base sent a damping command (a cycle is on its way): let it reach the motors, then BRAKE.
        with self._gen_lock:
            gen = self._gen
        deadline = time.monotonic() + self._sync_timeout
        for w in self._workers:
            w.wait_done(gen, deadline)
        self._set_front(go.GoMode.BRAKE)
        status, _ = self._sync_cycle()
        bad = status != _OK
        if bad.any():
            raise HardwareError(f"serial: BRAKE not confirmed by {self._describe(bad, status, 'no reply')}")

    def _close(self) -> None:
        self._shutdown()

    def _shutdown(self) -> None:
        for w in self._workers:
            try:
                w.stop()
            finally:
                w.close_port()

    # -- diagnostics -----------------------------------------------------------------------------------------

    def port_stats(self) -> list[PortStats]:
        """Per-port counters and cycle timing (copies)."""
        return [w.stats() for w in self._workers]

    def cycle_durations(self, port: int = 0) -> np.ndarray:
        """Durations of the recent cycles of ``port`` (up to 4096, oldest first), s."""
        w = self._workers[port]
        ring, count = w.durations, w.cycles
        if count <= len(ring):
            return ring[:count].copy()
        k = count % len(ring)
        return np.concatenate([ring[k:], ring[:k]])

    def last_cycle_window(self, port: int) -> tuple[float, float]:
        """(start, end) time.monotonic() of the last completed cycle of ``port``, s."""
        w = self._workers[port]
        return w.last_start, w.last_end

    def motor_location(self, joint: str) -> tuple[str, int]:
        """(port device, motor id) of ``joint``."""
        return self._where[joint]
