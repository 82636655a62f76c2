"""The Dynamixel backend itself: DynamixelBackend drives the servos of one bus through the SDK (configure-time
checks, torque on/off, the per-cycle Sync Write of goals and Sync Read of the present values, the slow poll)."""

from __future__ import annotations

import math
import os
import select
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_SUCCESS,
    INST_PING,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

from g1stack.hw_drivers.backends.dynamixel.config import DynamixelConfig, ServoConfig
from g1stack.hw_drivers.backends.dynamixel.control_table import (
    ADDR_GOAL_POSITION,
    ADDR_MAX_POSITION_LIMIT,
    ADDR_OPERATING_MODE,
    ADDR_PRESENT_TEMPERATURE,
    ADDR_RETURN_DELAY_TIME,
    ADDR_TORQUE_ENABLE,
    CENTRE_TICK,
    FAST_BLOCK_ADDR,
    FAST_BLOCK_DTYPE,
    FAST_BLOCK_LEN,
    MODEL_BY_NUMBER,
    MOTOR_ERROR_ALERT,
    MOTOR_ERROR_TORQUE_LOST,
    OPERATING_MODE_POSITION,
    STATUS_BLOCK_ADDR,
    STATUS_BLOCK_LEN,
    STATUS_RETURN_ALL,
    X_SERIES_MODELS,
    describe_hardware_error,
)
from g1stack.hw_drivers.backends.dynamixel.servo_map import ServoMap
from g1stack.hw_drivers.base import BackendTiming, HardwareBackend, Lifecycle
from g1stack.hw_drivers.profile import parse_options
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState

if TYPE_CHECKING:
    from g1stack.hw_drivers.profile import BackendProfile


@dataclass(eq=False)
class _Replies:
    """What one Sync Read brought back, per servo (preallocated, reused every cycle)."""

    raw: np.ndarray
    """Data bytes of each good reply. Shape: (num_servos, length), uint8."""
    got: np.ndarray
    """The servo answered with a valid packet (its data may still be refused: ``err`` or ``bad``)."""
    err: np.ndarray
    """The status error byte (bit 7 alert, bits 0–6 an error number)."""
    bad: np.ndarray
    """The reply had the wrong length."""
    crc_hint: np.ndarray
    """No valid reply, but a reply that failed its CRC named this servo."""

    @classmethod
    def allocate(cls, n: int, length: int) -> _Replies:
        return cls(np.zeros((n, length), dtype=np.uint8), np.zeros(n, dtype=bool), np.zeros(n, dtype=np.uint8),
                   np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))  # fmt: skip

    def clear(self) -> None:
        self.got[:] = False
        self.err[:] = 0
        self.bad[:] = False
        self.crc_hint[:] = False

    def usable(self) -> np.ndarray:
        """Servos whose reply carries valid data. Shape: (num_servos,), bool."""
        usable: np.ndarray = self.got & ~self.bad & ((self.err & 0x7F) == 0)
        return usable


CONFIGURE_TRIES = 3
"""Attempts per configure-time exchange, initial read at activate, and torque confirmation."""
TICK_STALE_S = 0.005
"""A reply whose Realtime_Tick has not changed for this long is stale, s (the tick advances every 1 ms)."""


class DynamixelBackend(HardwareBackend):
    """X-series servos on one Protocol 2.0 bus. See the module docstring for the command rules."""

    backend_name: ClassVar[str] = "dynamixel"

    def __init__(self, limits: JointLimits, config: DynamixelConfig, *, timing: BackendTiming | None = None) -> None:
        super().__init__(limits, timing=timing)
        by_joint = {s.joint: s for s in config.servos}
        missing = [n for n in limits.joint_names if n not in by_joint]
        extra = [s.joint for s in config.servos if s.joint not in limits.joint_names]
        if missing or extra:
            raise HardwareError(
                f"dynamixel: servos and joints differ: joints without a servo {missing}, servos for unknown joints "
                f"{extra} (every profile joint needs exactly one servo)"
            )
        self.config = config
        self.servos: tuple[ServoConfig, ...] = tuple(by_joint[n] for n in limits.joint_names)
        """The servos in joint order."""
        self.models = tuple(X_SERIES_MODELS[s.model] for s in self.servos)
        self.ids = tuple(s.id for s in self.servos)
        self.map = ServoMap.from_servos(self.servos)
        n = len(self.ids)
        self._index_of_id = {sid: i for i, sid in enumerate(self.ids)}
        self._port: PortHandler | None = None
        self._ph: PacketHandler | None = None
        self._fd: int | None = None
        """The port's file descriptor, to sleep in select() until a reply starts (None: let the SDK spin)."""
        # Goal ticks allowed per servo: the joint limits mapped to ticks and rounded inwards (so a decoded goal is
        # never beyond a limit), intersected with the servo's own position limits at configure().
        t_lo, t_hi = self.map.ticks(limits.lower), self.map.ticks(limits.upper)
        self._tick_min = np.ceil(np.minimum(t_lo, t_hi) - 1e-9).astype(np.int64)
        self._tick_max = np.floor(np.maximum(t_lo, t_hi) + 1e-9).astype(np.int64)
        # Preallocated cycle buffers.
        self._fast = _Replies.allocate(n, FAST_BLOCK_LEN)
        self._block = self._fast.raw.view(FAST_BLOCK_DTYPE).reshape(n)
        self._status = _Replies.allocate(n, STATUS_BLOCK_LEN)
        self._temp = _Replies.allocate(n, 1)
        self._fresh = np.zeros(n, dtype=bool)
        self._q, self._dq, self._tau = np.zeros(n), np.zeros(n), np.zeros(n)
        self._target, self._goal_f = np.zeros(n), np.zeros(n)
        self._goal_ticks = np.full(n, CENTRE_TICK, dtype=np.int64)
        self._goal_bytes = np.zeros(n, dtype="<i4")
        self._tick = np.zeros(n, dtype=np.int64)
        self._last_tick = np.full(n, -1, dtype=np.int64)
        self._tick_changed_at = np.full(n, -np.inf)
        self._torque_on = np.zeros(n, dtype=bool)
        self._want_on = np.zeros(n, dtype=bool)
        self._track = np.zeros(n, dtype=bool)
        self._alert = np.zeros(n, dtype=bool)
        self._alert_before = np.zeros(n, dtype=bool)
        self._hw_error = np.zeros(n, dtype=np.uint32)
        """Hardware_Error_Status per servo, as last polled while its alert bit was set."""
        self._torque_lost = np.zeros(n, dtype=bool)
        self._next_poll = -math.inf
        self._poll_now = False
        self._timeout_ms = self.timing.read_timeout_s * 1000.0
        self._fast_read: GroupSyncRead | None = None
        self._status_read: GroupSyncRead | None = None
        self._temp_read: GroupSyncRead | None = None
        self._goal_write: GroupSyncWrite | None = None
        self._torque_write: GroupSyncWrite | None = None

    @classmethod
    def from_profile(cls, profile: BackendProfile) -> DynamixelBackend:
        config = parse_options(DynamixelConfig, profile.options, f"{profile.source}: options")
        return cls(profile.limits, config, timing=profile.timing)

    # -- SDK helpers ---------------------------------------------------------------------------------------------

    def _name(self, i: int) -> str:
        return f"servo id {self.ids[i]} ({self.joint_names[i]})"

    def _describe(self, comm: int, error: int = 0) -> str:
        assert self._ph is not None
        text = self._ph.getTxRxResult(comm) if comm != COMM_SUCCESS else ""
        if error:
            text = (text + " " + self._ph.getRxPacketError(error)).strip()
        return text

    def _exchange(self, i: int, send: Callable[[], int]) -> tuple[list[int], int, int]:
        """One instruction to servo ``i`` and its status packet, retried on a lost or corrupted reply (not on an
        error status): (packet, comm result, error byte). Configure-time only, where a lost packet must not fail.
        """
        for _ in range(CONFIGURE_TRIES - 1):
            rx, comm, error = self._exchange_once(i, send)
            if comm == COMM_SUCCESS:
                return rx, comm, error
        return self._exchange_once(i, send)

    def _exchange_once(self, i: int, send: Callable[[], int]) -> tuple[list[int], int, int]:
        """One instruction to servo ``i`` and its status packet: (packet, comm result, error byte).

        ``send`` is an SDK transmit call (txPacket / readTx / writeTxOnly). The reply is read with the SDK's
        rxPacket after sleeping in select() until it starts, rather than with the *TxRx helpers, whose busy wait
        would hold the CPU (and, against an in-process simulated bus, the GIL) for the whole round trip.
        """
        port, ph, sid = self._port, self._ph, self.ids[i]
        assert port is not None and ph is not None
        try:
            comm = send()
            if comm != COMM_SUCCESS:
                return [], comm, 0
            port.setPacketTimeout(11 + 16)  # the SDK's own allowance: wire time + 2 × 16 ms latency + 2 ms
            deadline = time.monotonic() + port.packet_timeout / 1000.0
            while True:
                if self._fd is not None and not port.ser.in_waiting:
                    select.select([self._fd], [], [], max(0.0, deadline - time.monotonic()))
                rx, comm = ph.rxPacket(port, False)
                if comm != COMM_SUCCESS or rx[4] == sid:
                    return rx, comm, rx[8] if comm == COMM_SUCCESS else 0
        finally:
            port.is_using = False

    def _ping(self, i: int) -> tuple[int, int, int]:
        """(model number, comm result, error byte) — the SDK's ping, without its busy wait."""
        ph = self._ph
        assert ph is not None
        packet = [0xFF, 0xFF, 0xFD, 0x00, self.ids[i], 3, 0, INST_PING, 0, 0]
        rx, comm, error = self._exchange(i, lambda: ph.txPacket(self._port, packet))
        return (rx[9] | rx[10] << 8 if comm == COMM_SUCCESS and len(rx) >= 11 else 0), comm, error

    def _read_item(self, i: int, address: int, length: int) -> bytes:
        """One servo's bytes at ``address`` (Read, with reply); HardwareError naming the servo on failure."""
        ph = self._ph
        assert ph is not None
        rx, comm, error = self._exchange(i, lambda: ph.readTx(self._port, self.ids[i], address, length))
        data = rx[9 : 9 + length]
        if comm != COMM_SUCCESS or error & 0x7F or len(data) != length:
            raise HardwareError(
                f"dynamixel: {self._name(i)}: reading address {address} failed: {self._describe(comm, error)}"
            )
        return bytes(data)

    def _write_item(self, i: int, address: int, data: bytes) -> None:
        ph = self._ph
        assert ph is not None
        _, comm, error = self._exchange(
            i, lambda: ph.writeTxOnly(self._port, self.ids[i], address, len(data), list(data))
        )
        if comm != COMM_SUCCESS or error & 0x7F:
            raise HardwareError(
                f"dynamixel: {self._name(i)}: writing address {address} failed: {self._describe(comm, error)}"
            )

    def _collect(self, group: GroupSyncRead, length: int, out: _Replies, *, count: bool) -> None:
        """Send ``group``'s Sync Read and gather the status packets into ``out``.

        One deadline, ``read_timeout_s``, covers all replies. CRC failures and malformed replies are counted in
        ``health`` when ``count``.
        """
        port, ph = self._port, self._ph
        assert port is not None and ph is not None
        out.clear()
        got, err, bad, hint, raw = out.got, out.err, out.bad, out.crc_hint, out.raw
        health, index_of, n = self.health, self._index_of_id, len(self.ids)
        expected_len = length + 4  # INST + ERR + data + CRC
        received = 0
        try:
            comm = group.txPacket()
            if comm != COMM_SUCCESS:
                raise HardwareError(f"dynamixel: Sync Read not sent: {ph.getTxRxResult(comm)}")
            port.setPacketTimeoutMillis(self._timeout_ms)  # the SDK's own estimate allows 34 ms of USB latency
            deadline = time.monotonic() + self.timing.read_timeout_s
            fd, ser = self._fd, port.ser
            for _ in range(4 * n):  # bounded even if a babbling device keeps sending
                if received == n:
                    break
                # rxPacket polls a timeout=0 port in a busy loop; sleep in select() until a reply has started
                # instead, so the wait leaves the CPU to the rest of the process (and to the emulator thread).
                if fd is not None and not ser.in_waiting:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
                        break  # the deadline passed with nothing pending: the rest time out
                rx, comm = ph.rxPacket(port, False)
                if comm == COMM_SUCCESS:
                    i = index_of.get(rx[4])
                    if i is None or got[i]:
                        if count:
                            health.malformed_frames += 1  # a servo that is not ours, or a second reply
                        continue
                    got[i] = True
                    received += 1
                    err[i] = rx[8]
                    if err[i] & 0x7F:
                        continue  # an error number: the servo refused the instruction and sent no data
                    if (rx[5] | rx[6] << 8) != expected_len or len(rx) < 9 + length:
                        bad[i] = True
                        continue
                    raw[i, :] = rx[9 : 9 + length]
                elif comm == COMM_RX_CORRUPT:
                    complete = len(rx) >= 11 and len(rx) == (rx[5] | rx[6] << 8) + 7
                    if count:
                        if complete:
                            health.crc_errors += 1
                        else:
                            health.malformed_frames += 1
                    if not complete:
                        break  # a truncated reply ends at the deadline: nothing more is coming in time
                    i = index_of.get(rx[4])  # not covered by a valid CRC, so only a hint of whose reply it was
                    if i is not None and not got[i]:
                        hint[i] = True
                else:
                    break  # COMM_RX_TIMEOUT: the deadline passed with nothing pending
        finally:
            port.is_using = False  # the SDK leaves the port "busy" if a call raised

    def _tx(self, group: GroupSyncWrite, what: str) -> None:
        port = self._port
        assert port is not None
        try:
            comm = group.txPacket()
        finally:
            port.is_using = False
        if comm != COMM_SUCCESS:
            assert self._ph is not None  # opened with the port
            raise HardwareError(f"dynamixel: {what} Sync Write failed: {self._ph.getTxRxResult(comm)}")

    # -- lifecycle hooks -----------------------------------------------------------------------------------------

    def _configure(self) -> None:
        cfg = self.config
        if not os.path.exists(cfg.device):
            raise HardwareError(
                f"dynamixel: port {cfg.device} does not exist (adapter unplugged? see ls /dev/serial/by-id/)"
            )
        port = PortHandler(cfg.device)
        try:
            opened = port.setBaudRate(cfg.baudrate)  # opens the port (pyserial) at that rate
        except Exception as exc:
            raise HardwareError(f"dynamixel: cannot open {cfg.device}: {exc}") from None
        if not opened:  # only for a rate outside SDK_BAUD_RATES, which DynamixelConfig already refuses
            raise HardwareError(f"dynamixel: {cfg.device}: baud rate {cfg.baudrate} refused by the SDK")
        self._port, self._ph = port, PacketHandler(2.0)
        try:
            self._fd = port.ser.fileno()
        except Exception:  # a port without a pollable descriptor: the SDK's own busy wait still works
            self._fd = None
        try:
            self._check_servos()
            self._make_groups()
        except BaseException:
            self._close()
            raise

    def _check_servos(self) -> None:
        """Ping every servo, check its model, put it in position mode with torque off, check its limits."""
        cfg = self.config
        problems = []
        for i, model in enumerate(self.models):
            number, comm, error = self._ping(i)
            if comm != COMM_SUCCESS:
                problems.append(f"{self._name(i)} does not answer a ping ({self._describe(comm, error)})")
            elif number != model.model_number:
                found = MODEL_BY_NUMBER.get(number)
                found_name = found.name if found else "not in X_SERIES_MODELS"
                problems.append(
                    f"{self._name(i)} is model {number} ({found_name}), the profile says {model.name} "
                    f"({model.model_number})"
                )
        if problems:
            raise HardwareError(
                f"dynamixel: on {cfg.device} at {cfg.baudrate} baud: " + "; ".join(problems)
                + " (check ids, baud rate, power and the profile)"
            )  # fmt: skip
        delays = np.zeros(len(self.ids))
        for i in range(len(self.ids)):
            status = self._read_item(i, STATUS_BLOCK_ADDR, STATUS_BLOCK_LEN)
            torque, return_level, hw_error = status[0], status[4], status[6]
            if return_level != STATUS_RETURN_ALL:
                raise HardwareError(
                    f"dynamixel: {self._name(i)} has Status_Return_Level {return_level}; this backend needs 2 "
                    f"(a status packet for every instruction)"
                )
            if hw_error:
                raise HardwareError(
                    f"dynamixel: {self._name(i)} reports Hardware_Error_Status {hw_error:#04x} "
                    f"({describe_hardware_error(hw_error)}); it has shut down: fix the cause and reboot it"
                )
            if torque:
                self._write_item(i, ADDR_TORQUE_ENABLE, b"\x00")  # EEPROM (operating mode) is locked while on
            if self._read_item(i, ADDR_OPERATING_MODE, 1)[0] != OPERATING_MODE_POSITION:
                self._write_item(i, ADDR_OPERATING_MODE, bytes([OPERATING_MODE_POSITION]))
            limits = np.frombuffer(self._read_item(i, ADDR_MAX_POSITION_LIMIT, 8), dtype="<i4")
            max_tick, min_tick = int(limits[0]), int(limits[1])
            if self._tick_min[i] < min_tick or self._tick_max[i] > max_tick:
                raise HardwareError(
                    f"dynamixel: {self._name(i)}: the joint range [{self.limits.lower[i]:.4g}, "
                    f"{self.limits.upper[i]:.4g}] maps to ticks [{self._tick_min[i]}, {self._tick_max[i]}], outside "
                    f"the servo's Min/Max_Position_Limit [{min_tick}, {max_tick}]: fix zero_offset/direction or the "
                    f"joint limits"
                )
            delays[i] = self._read_item(i, ADDR_RETURN_DELAY_TIME, 1)[0] * 2e-6
        # Every cycle's Sync Read must fit in read_timeout_s: each reply is 11 + 16 bytes of 10 bits on the wire,
        # after its servo's Return_Delay_Time, one after the other.
        wire_s = len(self.ids) * (11 + FAST_BLOCK_LEN) * 10.0 / cfg.baudrate + float(delays.sum())
        needed = wire_s + cfg.latency_budget_s
        if self.timing.read_timeout_s < needed:
            raise HardwareError(
                f"dynamixel: timing.read_timeout_s {self.timing.read_timeout_s * 1e3:.2f} ms is shorter than the "
                f"{needed * 1e3:.2f} ms the replies of {len(self.ids)} servos need at {cfg.baudrate} baud "
                f"(Return_Delay_Time {delays.sum() * 1e3:.2f} ms in total, latency budget "
                f"{cfg.latency_budget_s * 1e3:.2f} ms): raise the baud rate, set Return_Delay_Time to 0, or raise "
                f"read_timeout_s"
            )
        self._torque_on[:] = False

    def _make_groups(self) -> None:
        port, ph = self._port, self._ph
        self._fast_read = GroupSyncRead(port, ph, FAST_BLOCK_ADDR, FAST_BLOCK_LEN)
        self._status_read = GroupSyncRead(port, ph, STATUS_BLOCK_ADDR, STATUS_BLOCK_LEN)
        self._temp_read = GroupSyncRead(port, ph, ADDR_PRESENT_TEMPERATURE, 1)
        self._goal_write = GroupSyncWrite(port, ph, ADDR_GOAL_POSITION, 4)
        self._torque_write = GroupSyncWrite(port, ph, ADDR_TORQUE_ENABLE, 1)
        for sid in self.ids:
            for group in (self._fast_read, self._status_read, self._temp_read):
                group.addParam(sid)
            self._goal_write.addParam(sid, [0, 8, 0, 0])
            self._torque_write.addParam(sid, [0])

    def _activate(self) -> None:
        # Hold where every servo is before any torque: goal = present position (clamped into the limits).
        self._poll_now = True
        before = self.state.joint_stamp.copy()
        for _ in range(CONFIGURE_TRIES):  # a lost reply must not fail activation: every joint once, in 3 tries
            self._read(self.state)
            silent = [self.joint_names[i] for i in np.flatnonzero(self.state.joint_stamp == before)]
            if not silent:
                break
        if silent:
            raise HardwareError(f"dynamixel: activate: no fresh position from {silent}; torque left off")
        on = np.ones(len(self.ids), dtype=bool)
        try:
            self._send_goals(self.state.q, on)
            for _ in range(CONFIGURE_TRIES):  # Sync Write has no reply: confirm, and repeat if a packet was lost
                self._send_torque(on)
                off = self._confirm_torque(on)
                if not off:
                    break
            if off:
                raise HardwareError(f"dynamixel: activate: torque did not turn on for {off}")
        except BaseException:
            try:
                self._send_torque(np.zeros(len(self.ids), dtype=bool))
            except Exception as exc:
                self._fault(f"torque off after a failed activate: {exc!r}")
            raise
        self._torque_lost[:] = False

    def _deactivate(self) -> None:
        off = np.zeros(len(self.ids), dtype=bool)
        still_on: list[str] = []
        for _ in range(CONFIGURE_TRIES):  # Sync Write has no reply: confirm, and repeat if a packet was lost
            self._send_torque(off)
            still_on = self._confirm_torque(off)
            if not still_on:
                break
        self._torque_lost[:] = False
        if still_on:
            raise HardwareError(f"dynamixel: deactivate: could not confirm torque off for {still_on}")

    def _close(self) -> None:
        port, self._port = self._port, None
        if port is not None and port.is_open:
            try:
                port.closePort()
            except Exception as exc:
                self._fault(f"closing {self.config.device}: {exc!r}")

    # -- writing ---------------------------------------------------------------------------------------------------

    def _send_goals(self, q: np.ndarray, which: np.ndarray) -> None:
        """Sync-write Goal_Position = q for servos ``which`` (others keep their last goal). q is joint-side."""
        ticks = self.map.ticks(q, out=self._goal_f)
        np.rint(ticks, out=ticks)
        np.clip(ticks, self._tick_min, self._tick_max, out=ticks)
        np.copyto(self._goal_ticks, ticks, where=which, casting="unsafe")
        self._goal_bytes[:] = self._goal_ticks
        raw = self._goal_bytes.tobytes()
        group = self._goal_write
        assert group is not None  # made at configure()
        for i, sid in enumerate(self.ids):
            group.changeParam(sid, raw[4 * i : 4 * i + 4])
        self._tx(group, "Goal_Position")

    def _send_torque(self, on: np.ndarray) -> None:
        """Sync-write Torque_Enable = on[i] to every servo."""
        group = self._torque_write
        assert group is not None  # made at configure()
        for i, sid in enumerate(self.ids):
            group.changeParam(sid, [int(on[i])])
        self._tx(group, "Torque_Enable")
        self._torque_on[:] = on

    def _confirm_torque(self, wanted: np.ndarray) -> list[str]:
        """Read Torque_Enable back; the joints whose servo did not answer or disagrees with ``wanted``."""
        self._collect(self._status_read, STATUS_BLOCK_LEN, self._status, count=False)
        ok = self._status.usable() & ((self._status.raw[:, 0] != 0) == wanted)
        return [self.joint_names[i] for i in np.flatnonzero(~ok)]

    def _write(self, cmd: JointCommand) -> None:
        kp, kd, track, want_on = cmd.kp, cmd.kd, self._track, self._want_on
        np.greater(kp, 0.0, out=track)
        np.greater(kd, 0.0, out=want_on)
        want_on |= track  # passive (kp == kd == 0) → torque off
        want_on &= ~self._torque_lost  # a servo that rebooted stays off until deactivate() + activate()
        # Driven joints track q; holding joints (kp == 0 < kd) follow the measured position.
        target = self._target
        np.clip(self.state.q, self.limits.lower, self.limits.upper, out=target)
        np.copyto(target, cmd.q, where=track)
        # Order matters for safety: torque off before goals change, torque on only after goals are set.
        if np.any(self._torque_on & ~want_on):
            self._send_torque(self._torque_on & want_on)
        self._send_goals(target, want_on)
        if np.any(want_on & ~self._torque_on):
            self._send_torque(want_on)

    # -- reading ---------------------------------------------------------------------------------------------------

    def _read(self, state: RobotState) -> bool:
        replies = self._fast
        self._collect(self._fast_read, FAST_BLOCK_LEN, replies, count=True)
        now = time.monotonic()
        got, fresh, health = replies.got, self._fresh, self.health
        np.copyto(fresh, replies.usable())
        refused = got & ~fresh
        # Realtime_Tick must advance: a tick unchanged for TICK_STALE_S means the firmware repeats itself.
        tick = self._tick
        tick[:] = self._block["tick"]
        changed = fresh & (tick != self._last_tick)
        self._tick_changed_at[changed] = now
        np.copyto(self._last_tick, tick, where=fresh)
        fresh &= (now - self._tick_changed_at) <= TICK_STALE_S
        if fresh.any():
            block, m = self._block, self.map
            np.copyto(state.q, m.position(block["position"], out=self._q), where=fresh)
            np.copyto(state.dq, m.velocity(block["velocity"], out=self._dq), where=fresh)
            np.copyto(state.tau_est, m.torque(block["current"], out=self._tau), where=fresh)
            state.joint_stamp[fresh] = now
            state.joint_fault[fresh] = JointFault.OK
        # Joints without a good reply this cycle (stale-tick joints are left to the template's STALE rule).
        missing = ~got
        if missing.any():
            crc = missing & replies.crc_hint
            health.timeouts += int(np.count_nonzero(missing)) - int(np.count_nonzero(crc))
            state.joint_fault[missing] = JointFault.TIMEOUT
            state.joint_fault[crc] = JointFault.CRC
        if refused.any():
            health.malformed_frames += int(np.count_nonzero(refused))
            state.joint_fault[refused] = JointFault.MALFORMED
        # The alert bit makes MOTOR_ERROR at once; a poll then fills in which Hardware_Error_Status bits.
        alert = self._alert
        np.not_equal(replies.err & 0x80, 0, out=alert)
        alert &= got
        self._hw_error[got & ~alert] = 0  # no alert: Hardware_Error_Status is clear (it only clears by reboot)
        if np.any(alert & ~self._alert_before):
            self._poll_now = True  # a new alert: learn its Hardware_Error_Status bits in this same cycle
        self._alert_before[got] = alert[got]
        if fresh.any() and (self._poll_now or now >= self._next_poll):
            self._poll(state, now)
        motor_error = state.motor_error
        motor_error[got] = 0
        motor_error[alert] = self._hw_error[alert] | MOTOR_ERROR_ALERT
        motor_error[self._torque_lost] |= MOTOR_ERROR_TORQUE_LOST
        hot = fresh & (state.temperature >= self.config.max_temperature_c)
        state.joint_fault[hot] = JointFault.OVER_TEMPERATURE
        return bool(fresh.any())

    def _poll(self, state: RobotState, now: float) -> None:
        """Torque_Enable + Hardware_Error_Status, then Present_Temperature; failures here are not counted."""
        self._poll_now = False
        self._next_poll = now + self.config.slow_poll_s
        status = self._status
        self._collect(self._status_read, STATUS_BLOCK_LEN, status, count=False)
        ok = status.usable()
        np.copyto(self._hw_error, status.raw[:, 6], where=ok & self._alert, casting="unsafe")
        if self.lifecycle is Lifecycle.ACTIVE:
            lost = ok & self._torque_on & (status.raw[:, 0] == 0)
            self._torque_lost |= lost
            self._torque_on &= ~lost  # what the servo really has: no later torque write turns it back on
        self._collect(self._temp_read, 1, self._temp, count=False)
        np.copyto(state.temperature, self._temp.raw[:, 0], where=self._temp.usable())
