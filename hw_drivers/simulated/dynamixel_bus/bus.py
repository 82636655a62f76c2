"""DynamixelBus: the simulated servos of one bus behind a raw pseudo-terminal, one emulator thread answering the
SDK's instruction packets (Ping, Read, Write, Sync Read/Write, Reboot) with status packets, and the faults."""

from __future__ import annotations

import collections
import os
import select
import termios
import threading
import time
import tty

import numpy as np

from g1stack.hw_drivers.backends import dynamixel as dxl
from g1stack.hw_drivers.codecs import dynamixel as proto
from g1stack.hw_drivers.codecs.frames import FrameError
from g1stack.hw_drivers.plant import Plant
from g1stack.hw_drivers.simulated.dynamixel_bus.servo import (
    BAUD_CODES,
    OPERATING_MODES,
    READ_ONLY,
    SERVO_LINK_INERTIA,
    SERVO_SATURATION_RAD,
    TABLE_SIZE,
    SimServo,
)
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig


class DynamixelBus:
    """The simulated servos of one bus on one pseudo-terminal. ``port`` is the path to give PortHandler."""

    def __init__(
        self,
        servos: list[dxl.ServoConfig],
        plant: Plant,
        *,
        joint_names: tuple[str, ...],
        baudrate: int = 1_000_000,
        seed: int = 0,
        baud_check: bool = False,
    ) -> None:
        self.joint_names = tuple(joint_names)
        self.baud_check = baud_check
        """True: a servo hears only packets sent at the rate of its Baud_Rate register (the rate the host set on
        the pty, read back with termios), as a real servo hears only its own rate; False: every rate reaches it."""
        self.plant = plant
        self.faults = FaultConfig(seed=seed)
        self.received = CommandLog(self.joint_names)
        self.stats: collections.Counter[str] = collections.Counter()
        """Packets seen and sent: instructions, status, dropped, corrupted, delayed, bad_instruction, …"""
        self.last_error: Exception | None = None
        """The last exception an instruction handler raised (counted in stats["handler_errors"])."""
        self.torque_on_goals: collections.deque[tuple[str, float]] = collections.deque(maxlen=256)
        """(joint, joint-side goal) at each moment a servo's torque came on: what it started driving towards."""
        log_index = {n: i for i, n in enumerate(self.joint_names)}
        self.servos = [SimServo(s, dxl.X_SERIES_MODELS[s.model], log_index[s.joint]) for s in servos]
        for servo in self.servos:
            servo.factory_table(baudrate)
        self._by_id = {s.id: s for s in self.servos}
        n = len(self.servos)
        self._plant_idx = plant.joint_index([s.config.joint for s in self.servos])
        self._log_idx = np.array([s.log_index for s in self.servos], dtype=np.int64)
        self._slot = {s.id: k for k, s in enumerate(self.servos)}
        self._gain = np.array([s.config.direction * s.config.scale for s in self.servos])  # joint per servo rad
        self._zero = np.array([s.config.zero_offset for s in self.servos])
        self._scale = np.array([s.config.scale for s in self.servos])
        self._torque_unit = np.array([s.model.torque_per_unit for s in self.servos])
        # The firmware loop as a PD on the plant joint (joint side: servo-side gains / scale²).
        stall = np.array([s.model.stall_torque_nm for s in self.servos])
        kp_servo = stall / SERVO_SATURATION_RAD
        self.kp = kp_servo / self._scale**2
        self.kd = 2.0 * np.sqrt(kp_servo * SERVO_LINK_INERTIA) / self._scale**2
        self._block = np.zeros(n, dtype=dxl.FAST_BLOCK_DTYPE)
        # Mirrors of the control-table items the loop uses (kept in step by _mirror / _write_goals).
        self._goal = np.zeros(n, dtype=np.int64)
        self._min_tick = np.zeros(n, dtype=np.int64)
        self._max_tick = np.zeros(n, dtype=np.int64)
        self._driving = np.zeros(n, dtype=bool)
        for servo in self.servos:
            self._mirror(servo)
        self._stuck_snapshot: dict[int, bytes] = {}
        self._pending: collections.deque[tuple[float, bytes]] = collections.deque()
        self._out = bytearray()
        self._master = self._slave = self._wake_r = self._wake_w = -1
        self.port = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # -- lifecycle ---------------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self._master, self._slave = os.openpty()
        # Raw mode: a cooked tty would eat 0x03 (INTR), translate CR/NL and echo — and break every packet.
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self._wake_r, self._wake_w = os.pipe()
        self.port = os.ttyname(self._slave)  # the slave fd stays open: without it the master reads EIO
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"dynamixel-bus-sim {self.port}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop answering and release the pty, the pipe and the thread. Idempotent."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            os.write(self._wake_w, b"x")
            thread.join(timeout=2.0)
        for name in ("_master", "_slave", "_wake_r", "_wake_w"):
            fd = getattr(self, name)
            if fd >= 0:
                os.close(fd)
                setattr(self, name, -1)

    def power_cycle(self, joint: str) -> None:
        """A brown-out of one servo: it reboots with torque off and its goal at its present position.

        Not a FaultConfig field (it is Dynamixel-specific): nothing in the status packets shows it, only
        Torque_Enable reads back 0. Thread-safe enough for tests: one byte store and one log call.
        """
        servo = next(s for s in self.servos if s.config.joint == joint)
        present = servo.table[dxl.ADDR_PRESENT_POSITION : dxl.ADDR_PRESENT_POSITION + 4]
        servo.table[dxl.ADDR_GOAL_POSITION : dxl.ADDR_GOAL_POSITION + 4] = present
        servo.table[dxl.ADDR_TORQUE_ENABLE] = 0
        self._mirror(servo)
        self.received.set_enabled(np.array([servo.log_index]), False)
        self._drive(np.array([self._slot[servo.id]], dtype=np.int64))

    # -- the thread --------------------------------------------------------------------------------------------

    def _run(self) -> None:
        reader = proto.PacketReader()
        while not self._stop.is_set():
            timeout = None
            if self._pending:
                timeout = max(0.0, self._pending[0][0] - time.monotonic())
            ready, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
            if self._wake_r in ready:
                break
            if self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:  # the slave side went away: nothing to serve until it is reopened
                    time.sleep(0.001)
                    data = b""
                if data and not self.faults.bus_disconnected(0):
                    reader.feed(data)
                    while (packet := reader.next_packet()) is not None:
                        try:
                            self._handle(packet)
                        except Exception as exc:  # a bug here must not kill the bus silently: keep serving
                            self.stats["handler_errors"] += 1
                            self.last_error = exc
            self._flush()

    def _flush(self) -> None:
        if self.faults.bus_disconnected(0):  # unplugged: what was still on its way is lost
            self._pending.clear()
            self._out.clear()
            return
        now = time.monotonic()
        while self._pending and self._pending[0][0] <= now:
            self._out += self._pending.popleft()[1]
        if self._out:
            try:
                written = os.write(self._master, self._out)
            except (BlockingIOError, OSError):
                written = 0
            if written < len(self._out):
                self.stats["tx_overflow_bytes"] += len(self._out) - written
            self._out.clear()

    # -- replies and faults ------------------------------------------------------------------------------------

    def _sync_faults(self) -> None:
        """Apply the motor-error fault to the Hardware_Error_Status of each servo (before every instruction)."""
        failing = set(self.faults.motor_error_joints)
        for servo in self.servos:
            servo.table[dxl.ADDR_HARDWARE_ERROR_STATUS] = dxl.HW_ERROR_OVERLOAD if servo.config.joint in failing else 0

    def _line_baud(self) -> int | None:
        """The rate the host set on the pty (termios output speed of the slave), baud; None if not a known rate."""
        speed = termios.tcgetattr(self._slave)[5]
        return next((b for b in BAUD_CODES if getattr(termios, f"B{b}", None) == speed), None)

    def _listening(self) -> list[SimServo]:
        """The servos that hear the host now (all of them unless ``baud_check``)."""
        if not self.baud_check:
            return self.servos
        code = BAUD_CODES.get(self._line_baud() or 0)
        return [s for s in self.servos if s.u8(dxl.ADDR_BAUD_RATE) == code]

    def _rekey(self) -> None:
        """An ID register changed: the servo answers to its new ID from the next packet on."""
        self._by_id = {s.id: s for s in self.servos}
        self._slot = {s.id: k for k, s in enumerate(self.servos)}

    def _reply(self, servo: SimServo, error: int = 0, params: bytes = b"", *, reply_id: int | None = None) -> None:
        faults = self.faults
        if faults.drop():
            self.stats["dropped"] += 1
            return
        if servo.table[dxl.ADDR_HARDWARE_ERROR_STATUS]:
            error |= proto.ALERT_BIT
        corrupt = faults.corrupt()
        self.stats["corrupted"] += corrupt
        frame = proto.encode_status(servo.id if reply_id is None else reply_id, error, params, corrupt_crc=corrupt)
        self.stats["status"] += 1
        if faults.delay_s > 0 or self._pending:
            last = self._pending[-1][0] if self._pending else 0.0
            self._pending.append((max(time.monotonic() + faults.delay_s, last), frame))  # in order, like a wire
            self.stats["delayed"] += faults.delay_s > 0
        else:
            self._out += frame

    # -- instructions ------------------------------------------------------------------------------------------

    def _handle(self, packet: proto.Packet | FrameError) -> None:
        self._sync_faults()
        if isinstance(packet, FrameError):
            self.stats["bad_instruction"] += 1
            return
        self.stats["instructions"] += 1
        inst, pid = packet.instruction, packet.id
        listening = self._listening()
        heard = set(listening) if self.baud_check else None  # None: every servo hears the packet
        servo = self._by_id.get(pid)
        if servo is not None and heard is not None and servo not in heard:
            return  # sent at another rate: to this servo it is line noise
        if servo is None and pid != proto.BROADCAST_ID:
            return  # another servo's packet (not on this simulated bus)
        try:
            if inst == proto.Instruction.PING:
                for s in [servo] if servo else listening:
                    self._reply(s, 0, bytes(s.table[0:2]) + bytes([s.table[dxl.ADDR_FIRMWARE_VERSION]]))
            elif inst == proto.Instruction.READ and servo:
                address, length = proto.parse_read(packet.params)
                self._read_reply(servo, address, length)
            elif inst == proto.Instruction.WRITE:
                address, data = proto.parse_write(packet.params)
                targets = [servo] if servo else listening
                errors = self._apply_writes(address, [(s, data) for s in targets])
                if servo:
                    # The status packet leaves from the ID the Write was addressed to, even when it changed the ID
                    # (the SDK's txRxPacket waits for a status from the ID it sent to).
                    self._reply(servo, errors[0], reply_id=pid)
            elif inst == proto.Instruction.SYNC_READ and pid == proto.BROADCAST_ID:
                address, length, ids = proto.parse_sync_read(packet.params)
                self._refresh(address, length)
                for sid in ids:
                    if sid in self._by_id and (heard is None or self._by_id[sid] in heard):
                        self._read_reply(self._by_id[sid], address, length, refresh=False)
            elif inst == proto.Instruction.SYNC_WRITE and pid == proto.BROADCAST_ID:
                address, _, items = proto.parse_sync_write(packet.params)
                ours = [(self._by_id[i], d) for i, d in items if i in self._by_id]
                self._apply_writes(address, [(s, d) for s, d in ours if heard is None or s in heard])
            elif inst == proto.Instruction.REBOOT:
                for s in [servo] if servo else listening:
                    self._apply_writes(dxl.ADDR_TORQUE_ENABLE, [(s, b"\x00")])
                if servo:
                    self._reply(servo)
            elif servo:
                self._reply(servo, proto.StatusError.INSTRUCTION)
            else:
                self.stats["unsupported_broadcast"] += 1
        except FrameError:
            self.stats["bad_instruction"] += 1
            if servo:
                self._reply(servo, proto.StatusError.DATA_LENGTH)

    def _read_reply(self, servo: SimServo, address: int, length: int, *, refresh: bool = True) -> None:
        if length == 0 or address + length > TABLE_SIZE:
            self._reply(servo, proto.StatusError.ACCESS)
            return
        if refresh:
            self._refresh(address, length)
        self._reply(servo, 0, bytes(servo.table[address : address + length]))

    def _refresh(self, address: int, length: int) -> None:
        """Bring the Present values of every servo up to date from the plant, if the read touches them."""
        if address + length <= dxl.ADDR_REALTIME_TICK or address > dxl.ADDR_PRESENT_TEMPERATURE:
            return
        faults = self.faults
        if faults.stale:
            return  # a frozen firmware: Present values and the tick stay as last sent
        q, dq, tau = self.plant.read_joints(self._plant_idx)
        block = self._block
        block["tick"] = int(time.monotonic() * 1000.0) % dxl.TICK_WRAP
        ticks = np.rint(dxl.CENTRE_TICK + (q - self._zero) / self._gain / dxl.RAD_PER_TICK)
        block["position"] = ticks
        velocity = np.rint(dq / self._gain / dxl.RAD_S_PER_VELOCITY_UNIT)
        block["velocity"] = velocity
        current = np.rint(tau * self._gain / self._torque_unit)  # τ_servo = direction·scale·τ_joint
        block["current"] = np.clip(current, -32768, 32767)
        block["moving"] = np.abs(velocity) > 10
        raw = block.view(np.uint8).reshape(len(self.servos), dxl.FAST_BLOCK_LEN)
        stuck = set(faults.stuck_joints)
        for k, servo in enumerate(self.servos):
            servo.table[dxl.ADDR_REALTIME_TICK : dxl.ADDR_REALTIME_TICK + dxl.FAST_BLOCK_LEN] = raw[k].tobytes()
            if servo.config.joint in stuck:
                frozen = self._stuck_snapshot.setdefault(k, raw[k, 8:16].tobytes())
                servo.table[dxl.ADDR_PRESENT_VELOCITY : dxl.ADDR_PRESENT_POSITION + 4] = frozen
            else:
                self._stuck_snapshot.pop(k, None)

    def _apply_writes(self, address: int, items: list[tuple[SimServo, bytes]]) -> list[int]:
        """Write ``data`` at ``address`` of each servo, with the control table's rules; StatusError per item.

        Torque and goal changes are passed on to the plant (one call for the whole packet) and the command log.
        """
        if address == dxl.ADDR_GOAL_POSITION and all(len(d) == 4 for _, d in items):
            return self._write_goals(items)  # the per-cycle Sync Write, vectorised
        errors, touched = [], []
        end = address
        for servo, data in items:
            end = address + len(data)
            error = self._check_write(servo, address, bytes(data))
            errors.append(error)
            if error == proto.StatusError.NONE:
                was_on = servo.torque_on
                slot = self._slot[servo.id]
                servo.table[address:end] = data
                if address <= dxl.ADDR_ID < end:
                    self._rekey()
                self._mirror(servo)
                if servo.torque_on != was_on:
                    self.received.set_enabled(np.array([servo.log_index]), servo.torque_on)
                    if servo.torque_on:
                        k = self._slot[servo.id]
                        goal = self._gain[k] * (self._goal[k] - dxl.CENTRE_TICK) * dxl.RAD_PER_TICK + self._zero[k]
                        self.torque_on_goals.append((servo.config.joint, float(goal)))
                touched.append(slot)
        torque = address <= dxl.ADDR_TORQUE_ENABLE < end
        goal = address < dxl.ADDR_GOAL_POSITION + 4 and end > dxl.ADDR_GOAL_POSITION
        if touched and (torque or goal):
            self._drive(np.array(touched, dtype=np.int64))
        return errors

    def _write_goals(self, items: list[tuple[SimServo, bytes]]) -> list[int]:
        slots = np.array([self._slot[s.id] for s, _ in items], dtype=np.int64)
        goals = np.frombuffer(b"".join(bytes(d) for _, d in items), dtype="<i4").astype(np.int64)
        ok = (goals >= self._min_tick[slots]) & (goals <= self._max_tick[slots])
        for (servo, data), good in zip(items, ok, strict=True):
            if good:
                servo.table[dxl.ADDR_GOAL_POSITION : dxl.ADDR_GOAL_POSITION + 4] = data
        if not ok.all():
            self.stats["goal_out_of_range"] += int(np.count_nonzero(~ok))
        self._goal[slots[ok]] = goals[ok]
        if ok.any():
            self._drive(slots[ok])
        return [proto.StatusError.NONE if good else proto.StatusError.DATA_LIMIT for good in ok]

    def _mirror(self, servo: SimServo) -> None:
        """Copy the control-table items the simulated loop uses into the per-bus arrays."""
        k = self._slot[servo.id]
        self._goal[k] = servo.i32(dxl.ADDR_GOAL_POSITION)
        self._min_tick[k] = servo.i32(dxl.ADDR_MIN_POSITION_LIMIT)
        self._max_tick[k] = servo.i32(dxl.ADDR_MAX_POSITION_LIMIT)
        self._driving[k] = servo.torque_on and servo.u8(dxl.ADDR_OPERATING_MODE) == dxl.OPERATING_MODE_POSITION

    def _check_write(self, servo: SimServo, address: int, data: bytes) -> int:
        end = address + len(data)
        if not data or end > TABLE_SIZE or not READ_ONLY.isdisjoint(range(address, end)):
            return proto.StatusError.ACCESS
        if address < dxl.EEPROM_END and servo.torque_on:
            return proto.StatusError.ACCESS  # EEPROM is locked while the torque is on

        def after(item: int, size: int) -> int:  # an item's value once this write is applied
            merged = bytearray(servo.table[item : item + size])
            lo, hi = max(address, item), min(end, item + size)
            merged[lo - item : hi - item] = data[lo - address : hi - address]
            return int.from_bytes(merged, "little", signed=size == 4)

        def touches(item: int, size: int) -> bool:
            return address < item + size and end > item

        if touches(dxl.ADDR_ID, 1) and after(dxl.ADDR_ID, 1) > proto.MAX_ID:
            return proto.StatusError.DATA_RANGE
        if touches(dxl.ADDR_BAUD_RATE, 1) and after(dxl.ADDR_BAUD_RATE, 1) not in BAUD_CODES.values():
            return proto.StatusError.DATA_RANGE
        if touches(dxl.ADDR_TORQUE_ENABLE, 1) and after(dxl.ADDR_TORQUE_ENABLE, 1) not in (0, 1):
            return proto.StatusError.DATA_RANGE
        if touches(dxl.ADDR_OPERATING_MODE, 1) and after(dxl.ADDR_OPERATING_MODE, 1) not in OPERATING_MODES:
            return proto.StatusError.DATA_RANGE
        if touches(dxl.ADDR_GOAL_POSITION, 4):
            goal = after(dxl.ADDR_GOAL_POSITION, 4)
            if not servo.i32(dxl.ADDR_MIN_POSITION_LIMIT) <= goal <= servo.i32(dxl.ADDR_MAX_POSITION_LIMIT):
                self.stats["goal_out_of_range"] += 1
                return proto.StatusError.DATA_LIMIT
        return proto.StatusError.NONE

    def _drive(self, k: np.ndarray) -> None:
        """Hand servos ``k``'s loops to the plant and log their goals (joint side, with the gains the loop uses)."""
        q_goal = self._gain[k] * (self._goal[k] - dxl.CENTRE_TICK) * dxl.RAD_PER_TICK + self._zero[k]
        on = self._driving[k]
        kp, kd = np.where(on, self.kp[k], 0.0), np.where(on, self.kd[k], 0.0)
        zeros = np.zeros(len(k))
        self.plant.set_motor_command(self._plant_idx[k], q_goal, zeros, kp, kd, zeros)
        self.received.record(self._log_idx[k], q=q_goal, kp=kp, kd=kd)
