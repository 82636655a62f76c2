"""GoM8010Bus: the simulated motors of every port on their ptys, served by one device thread (frames in,
replies out, faults, bootloader, unplug and replug)."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import os
import select
import shutil
import tempfile
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from g1stack.hw_drivers.backends.serial_gom8010 import MotorConfig
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.codecs.frames import FrameError
from g1stack.hw_drivers.plant import Plant
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.simulated.gom8010_bus.motor import SPEED_LSB, TORQUE_LSB, _Motor
from g1stack.hw_drivers.types import HardwareError

Tamper = Callable[[int, go.GoCommand, bytes], "bytes | None"]
"""``tamper(port, command, reply) -> bytes to send instead (None: send nothing)``; runs on the device thread."""

_ZERO = np.zeros(1)
_ZERO.setflags(write=False)
"""The zero command of one motor (a stopped driver), shared: plants copy what they are given."""


@dataclass(eq=False)
class _Port:
    index: int
    motors: dict[int, _Motor]
    link: str
    master: int = -1
    slave: int = -1
    pending: collections.deque[tuple[float, bytes]] = field(default_factory=collections.deque)
    """(due time.monotonic(), reply bytes), in sending order."""
    rx: bytearray = field(default_factory=bytearray)
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    """The noise of this port's replies (seeded per port by GoM8010Bus)."""


class GoM8010Bus:
    """Simulated GO-M8010-6 motors on one pty per port (see the module docstring).

    One device thread serves every port (``select`` over the masters): the motors of different ports answer
    concurrently as far as the GIL allows, and one thread instead of one per port halves the GIL hand-offs of an
    exchange (measured: the 29-joint cycle ~20 % faster, its p99 ~2× lower than with a thread per port).

    Args:
        plant: the physics; every motor's joint must be one of its joints.
        ports: the motors of each port, in any order.
        joint_names: the joints of ``received`` (default: the motors' joints, port by port).
        echo_tx: echo every received byte back before answering (a half-duplex adapter hearing itself).
        noise_lsb: standard deviation of the speed and torque readings' noise, in quanta of their fields.
        temperature_c: the temperature the motors report, °C.
        motor_error_code: the MError a joint in ``faults.motor_error_joints`` reports (GoMotorError).
        seed: seed of the fault draws and the noise.
        record_raw: keep the last ``record_raw`` raw frames received/sent in ``raw_rx`` / ``raw_tx``
            as (port, bytes) (0: keep none).
        wire_baud: model the wire time at this baud rate (None: a reply leaves as soon as its command is decoded):
            each reply leaves (17 + 16) bytes × 10 bits / baud after its command arrived (82.5 µs at 4 Mbaud), the
            half-duplex exchange the real port needs; the ports run side by side, as separate cables do.
    """

    def __init__(
        self,
        plant: Plant,
        ports: Sequence[Sequence[MotorConfig]],
        joint_names: tuple[str, ...] | None = None,
        *,
        echo_tx: bool = False,
        noise_lsb: float = 2.0,
        temperature_c: int = 35,
        motor_error_code: int = go.GoMotorError.OVERCURRENT,
        seed: int = 0,
        record_raw: int = 0,
        wire_baud: float | None = None,
    ) -> None:
        motors = [m for p in ports for m in p]
        if wire_baud is not None and not wire_baud > 0:
            raise HardwareError(f"gom8010 bus: wire_baud must be > 0, got {wire_baud!r}")
        self.wire_s = 0.0 if wire_baud is None else (go.COMMAND_SIZE + go.REPLY_SIZE) * 10 / float(wire_baud)
        """Modelled wire time of one exchange, s (0: not modelled)."""
        names = tuple(joint_names) if joint_names is not None else tuple(m.joint for m in motors)
        log_index = {n: i for i, n in enumerate(names)}
        missing = [m.joint for m in motors if m.joint not in log_index]
        if missing:
            raise HardwareError(f"gom8010 bus: motors for {missing} are not in joint_names")
        self.plant = plant
        self.joint_names = names
        self.faults = FaultConfig(seed=seed)
        self.received = CommandLog(names)
        self.echo_tx = echo_tx
        self.noise_lsb = float(noise_lsb)
        self.temperature_c = int(temperature_c)
        self.motor_error_code = int(motor_error_code)
        self.tamper: Tamper | None = None
        self.no_bootloader_joints: set[str] = set()
        """Joints whose motor never enters the bootloader (mode 7 acts as BRAKE); see the module docstring."""
        self.raw_rx: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=max(record_raw, 1))
        self.raw_tx: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=max(record_raw, 1))
        self._record_raw = record_raw > 0
        self.bad_frames = 0
        """Received bytes that did not form a valid command frame (resynchronised past)."""
        self.errors: list[str] = []
        """Exceptions raised while handling a frame (the thread carries on); empty in a healthy run."""
        self._ports: list[_Port] = []
        self._thread: threading.Thread | None = None
        self._control_queue: collections.deque[tuple[str, int, threading.Event]] = collections.deque()
        self._stopped = False
        self._dir = tempfile.mkdtemp(prefix="g1stack-gom8010-")
        self._wake_r, self._wake_w = os.pipe()
        try:
            for i, port_motors in enumerate(ports):
                table = {}
                for m in port_motors:
                    if m.id in table:
                        raise HardwareError(f"gom8010 bus: port {i} has id {m.id} twice")
                    table[m.id] = _Motor(m, plant.joint_index([m.joint]), log_index[m.joint])
                port = _Port(i, table, os.path.join(self._dir, f"ttyGO{i}"), rng=np.random.default_rng([seed, i]))
                self._ports.append(port)
                self._open_pty(port)
        except BaseException:
            self.stop()
            raise

    @property
    def paths(self) -> tuple[str, ...]:
        """The path of each port for the backend (a symlink to the pty's slave, stable across replug)."""
        return tuple(p.link for p in self._ports)

    def motor_ids(self, port: int = 0) -> dict[int, str]:
        """The id → joint of each motor of ``port`` now (a set-id changes it), in id order."""
        return {i: m.cfg.joint for i, m in sorted(self._ports[port].motors.items())}

    def in_bootloader(self, port: int = 0) -> list[int]:
        """The ids of the motors of ``port`` in their bootloader, in id order."""
        return sorted(i for i, m in self._ports[port].motors.items() if m.boot)

    # -- lifecycle -----------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None or self._stopped:
            return
        self._thread = threading.Thread(target=self._run, name="gom8010-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread, close every fd, remove the links. Idempotent."""
        if self._stopped:
            return
        self._stopped = True
        if self._thread is not None:
            if self._thread.is_alive():
                self._control("stop", -1)
            self._thread.join(timeout=2.0)
            self._thread = None
        for port in self._ports:
            self._close_pty(port)
        os.close(self._wake_r)
        os.close(self._wake_w)
        shutil.rmtree(self._dir, ignore_errors=True)

    def unplug(self, port: int) -> None:
        """The adapter of ``port`` is pulled out: its pty and link disappear (the backend's port fails)."""
        self._control("unplug", port)

    def replug(self, port: int) -> None:
        """A new pty appears behind the same link (the adapter is back)."""
        self._control("replug", port)

    def _control(self, action: str, port: int) -> None:
        done = threading.Event()
        self._control_queue.append((action, port, done))
        if self._thread is None:  # not started: act on this thread
            self._handle_control()
            return
        os.write(self._wake_w, b"x")
        if not done.wait(2.0):
            raise HardwareError(f"gom8010 bus: the device thread did not {action} within 2 s")

    # -- ptys ----------------------------------------------------------------------------------------------

    def _open_pty(self, port: _Port) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # otherwise the line discipline eats 0x03, CR and NL
        os.set_blocking(master, False)  # a full buffer (nobody reading) drops bytes instead of hanging the thread
        port.master, port.slave = master, slave  # the slave stays open here so the master never reads EIO
        tmp = port.link + ".new"
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, port.link)

    def _close_pty(self, port: _Port) -> None:
        for fd in (port.master, port.slave):
            if fd >= 0:
                os.close(fd)
        port.master = port.slave = -1
        port.pending.clear()
        port.rx.clear()
        if os.path.lexists(port.link):
            os.unlink(port.link)

    def _handle_control(self) -> bool:
        """Run queued control actions; True when told to stop."""
        stop = False
        while self._control_queue:
            action, index, done = self._control_queue.popleft()
            if action == "stop":
                stop = True
            else:
                port = self._ports[index]
                if action == "unplug" and port.master >= 0:
                    self._close_pty(port)
                elif action == "replug" and port.master < 0:
                    self._open_pty(port)
            done.set()
        return stop

    # -- device thread -------------------------------------------------------------------------------------

    def _run(self) -> None:
        ports, wake = self._ports, self._wake_r
        while True:
            timeout = None
            for port in ports:
                if port.pending:
                    due = max(0.0, port.pending[0][0] - time.monotonic())
                    timeout = due if timeout is None else min(timeout, due)
            fds = [wake]
            fds.extend(p.master for p in ports if p.master >= 0)
            readable, _, _ = select.select(fds, [], [], timeout)
            if wake in readable:
                os.read(wake, 64)
                if self._handle_control():
                    return
            for port in ports:
                if port.master >= 0 and port.master in readable:
                    try:
                        data = os.read(port.master, 4096)
                    except OSError:
                        data = b""
                    if data:
                        try:
                            self._on_bytes(port, data)
                        except Exception as exc:  # a broken tamper hook or plant: keep serving, keep the cause
                            self.errors.append(f"port {port.index}: {exc!r}")
                if port.pending:
                    self._send_due(port)

    def _write(self, port: _Port, data: bytes) -> None:
        with contextlib.suppress(OSError):  # nobody reading (buffer full) or the pty gone: lost, as on a wire
            os.write(port.master, data)

    def _send_due(self, port: _Port) -> None:
        now = time.monotonic()
        while port.pending and port.pending[0][0] <= now and port.master >= 0:
            _due, frame = port.pending.popleft()
            self._write(port, frame)

    def _on_bytes(self, port: _Port, data: bytes) -> None:
        if self.echo_tx:
            self._write(port, data)  # the adapter's receiver hears its own transmitter
        if self.faults.bus_disconnected(port.index):
            port.rx.clear()  # the cable is cut: nothing reaches the motors
            return
        rx = port.rx
        rx += data
        decode: Callable[[bytes], go.GoCommand | go.GoBootFrame]
        while True:
            start = rx.find(go.COMMAND_HEAD)
            boot_at = rx.find(go.BOOT_HEAD)
            if boot_at >= 0 and (start < 0 or boot_at < start):  # a bootloader frame comes first
                start, size, decode = boot_at, go.BOOT_FRAME_SIZE, go.decode_boot_frame
            elif start >= 0:
                size, decode = go.COMMAND_SIZE, go.decode_command
            else:
                if rx:
                    self.bad_frames += 1
                # keep a trailing 0xFE: it may be the first byte of the next header
                del rx[: len(rx) - 1 if rx.endswith(b"\xfe") else len(rx)]
                return
            if start:
                self.bad_frames += 1
                del rx[:start]
            if len(rx) < size:
                return
            frame = bytes(rx[:size])
            try:
                decoded = decode(frame)
            except FrameError:
                self.bad_frames += 1
                del rx[:1]  # resynchronise on the next header
                continue
            del rx[:size]
            if self._record_raw:
                self.raw_rx.append((port.index, frame))
            if isinstance(decoded, go.GoBootFrame):
                self._on_boot_frame(port, decoded, frame)
            else:
                self._on_command(port, decoded)

    def _on_command(self, port: _Port, cmd: go.GoCommand) -> None:
        if cmd.motor_id == go.BROADCAST_ID:
            for each in port.motors.values():
                if not each.boot:
                    self._apply(each, cmd)
            return
        motor = port.motors.get(cmd.motor_id)
        if motor is None or motor.boot:
            return  # no motor with this id on the bus, or it is in its bootloader: silence
        if self._apply(motor, cmd):
            return  # it went into its bootloader: no reply
        faults = self.faults
        if faults.drop():
            return
        if faults.stale and motor.last_reply:
            frame = motor.last_reply
        else:
            frame = self._reply(port, motor)
            motor.last_reply = frame
        if faults.corrupt():
            frame = frame[:14] + bytes((frame[14] ^ 0xFF, frame[15]))
        if self.tamper is not None:
            tampered = self.tamper(port.index, cmd, frame)
            if tampered is None:
                return
            frame = tampered
        if self._record_raw:
            self.raw_tx.append((port.index, frame))
        delay = faults.delay_s + self.wire_s
        if delay > 0.0 or port.pending:
            port.pending.append((time.monotonic() + delay, frame))
        else:
            self._write(port, frame)

    def _on_boot_frame(self, port: _Port, boot: go.GoBootFrame, frame: bytes) -> None:
        """A bootloader frame: served only by motors in their bootloader (see the module docstring)."""
        if boot.op is not go.BootOp.CHANGE_ID:
            leaving = port.motors.get(boot.motor_id)
            if leaving is not None and leaving.boot:
                leaving.boot = False
                leaving.mode = go.GoMode.BRAKE
            return
        new_id = boot.new_id
        assert new_id is not None  # the codec sets it for CHANGE_ID
        if boot.motor_id == go.BROADCAST_ID:
            targets = [m for m in port.motors.values() if m.boot]
        else:
            addressed = port.motors.get(boot.motor_id)
            targets = [addressed] if addressed is not None and addressed.boot else []
        if not targets:
            return  # nobody with that id in its bootloader: no echo
        others = [i for i, m in port.motors.items() if m not in targets]
        if len(targets) > 1 or new_id in others:
            self.errors.append(
                f"port {port.index}: {frame.hex(' ')} would give id {new_id} to several motors (not modelled)"
            )
            return
        (motor,) = targets
        del port.motors[motor.cfg.id]
        motor.cfg = dataclasses.replace(motor.cfg, id=new_id)
        port.motors[new_id] = motor
        if self._record_raw:
            self.raw_tx.append((port.index, frame))
        self._write(port, frame)  # the echo

    def _apply(self, motor: _Motor, cmd: go.GoCommand) -> bool:
        """What the motor's driver does with a command (joint side into the plant); True if it is in its bootloader
        now."""
        if cmd.mode == go.ENTER_BOOT_MODE and motor.cfg.joint not in self.no_bootloader_joints:
            motor.boot = True
        motor.mode = go.GoMode.BRAKE if cmd.mode == go.ENTER_BOOT_MODE else cmd.mode
        if cmd.mode == go.GoMode.FOC:
            joint = np.array(motor.command_to_joint(cmd))  # q, dq, tau, kp, kd: one (1,) view each below
            q, dq, tau, kp, kd = joint[0:1], joint[1:2], joint[2:3], joint[3:4], joint[4:5]
            self.plant.set_motor_command(motor.plant_idx, q, dq, kp, kd, tau)
            self.received.record(motor.log_sel, q=q, dq=dq, kp=kp, kd=kd, tau=tau)
            if motor.enabled is not True:
                self.received.set_enabled(motor.log_sel, True)
                motor.enabled = True
        else:  # BRAKE (or CALIBRATE, not simulated; or the bootloader): the driver stops; no torque
            zero = _ZERO
            self.plant.set_motor_command(motor.plant_idx, zero, zero, zero, zero, zero)
            if motor.enabled is not False:
                self.received.set_enabled(motor.log_sel, False)
                motor.enabled = False
        return motor.boot

    def _reply(self, port: _Port, motor: _Motor) -> bytes:
        q_a, dq_a, tau_a = self.plant.read_joints(motor.plant_idx)
        q, dq, tau = float(q_a[0]), float(dq_a[0]), float(tau_a[0])
        stuck = motor.cfg.joint in self.faults.stuck_joints
        if stuck:  # the encoder froze: position and speed stay where they were; the current sensor still works
            if motor.stuck is None:
                motor.stuck = (q, dq)
            q, dq = motor.stuck
        else:
            motor.stuck = None
        q_r, dq_r, tau_r = motor.state_to_rotor(q, dq, tau)
        if self.noise_lsb > 0.0:
            n_dq, n_tau = port.rng.normal(0.0, self.noise_lsb, 2).tolist()
            if not stuck:
                dq_r += n_dq * SPEED_LSB
            tau_r += n_tau * TORQUE_LSB
        error = self.motor_error_code if motor.cfg.joint in self.faults.motor_error_joints else 0
        return go.encode_reply(
            motor.cfg.id, motor.mode, tau=tau_r, dq=dq_r, q=q_r, temperature=self.temperature_c, error=error
        ).frame
