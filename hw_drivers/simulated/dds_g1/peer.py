"""The robot side, run in the peer process: G1Peer publishes LowState_ from its plant and applies every LowCmd_ it
takes from rt/lowcmd (CRC and mode_machine checked, as on the robot), with the faults and the command log."""

from __future__ import annotations

import math
import os
import random
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.hw_drivers.simulated.dds_g1.constants import (
    BAND_BODY,
    GRAVITY,
    HOLDS,
    JOINT_SPACE_LINK_INERTIA,
    SIM_MOTOR_ERROR,
    SIM_MOTOR_TEMPERATURE_C,
    SIM_MOTOR_VOLTAGE_V,
)
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.simulated.remote_input import RemoteFileWatcher, RemoteInput
from g1stack.hw_drivers.types import HardwareError


def _build_plant(
    kind: str, robot: RobotSpec, seed: int, hold: str = "fixed", release_band_after_s: float | None = None
) -> tuple[Any, str]:
    """The peer's plant driving every joint of ``robot``; ``kind`` auto | mujoco | joint_space.

    The MuJoCo G1 is :func:`~g1stack.hw_drivers.mujoco_plant.make_g1_plant` with its defaults — the model, physics
    settings (5 ms steps, ``sim.physics.PhysicsSettings``), band spring and collision rules of the sim backend —
    and ``hold``. The band hooks the torso (:data:`BAND_BODY`). The joint-space fallback has no floating base, so
    only ``hold="fixed"`` describes it.
    """
    if hold not in HOLDS:
        raise HardwareError(f"dds_g1: unknown hold {hold!r}; known: {', '.join(HOLDS)}")
    if kind in ("auto", "mujoco"):
        try:
            from g1stack.hw_drivers.mujoco_plant import BandConfig, make_g1_plant
        except ImportError:
            if kind == "mujoco" or hold != "fixed":
                raise
        else:
            band = BandConfig(body=BAND_BODY, release_after_s=release_band_after_s)
            g1 = make_g1_plant(robot.joint_names, hold=hold, variant=robot.variant, seed=seed, band=band)
            return g1, "mujoco"
    if kind not in ("auto", "joint_space"):
        raise HardwareError(f"dds_g1: unknown plant {kind!r}; known: auto, mujoco, joint_space")
    if hold != "fixed":
        raise HardwareError(f"dds_g1: hold {hold!r} needs the MuJoCo G1 (--plant mujoco); the joint-space plant "
                            "has no floating base and is always on its stand (--hold fixed)")  # fmt: skip
    from g1stack.hw_drivers.plant import JointSpacePlant

    plant = JointSpacePlant(
        robot.joint_names,
        inertia=robot.armature + JOINT_SPACE_LINK_INERTIA,
        effort=robot.effort,
        dt=0.001,
        q0=robot.default_pos,
    )
    return plant, "joint_space"


def _rpy_from_quat(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX intrinsic), rad, of a unit quaternion (w, x, y, z)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class G1Peer:
    """The robot side: runs in the peer process (``main``). Not used in the parent."""

    def __init__(
        self,
        *,
        domain_id: int,
        interface: str,
        variant: str,
        mode_machine: int | None,
        log_joints: tuple[str, ...],
        plant: str,
        rate_hz: float,
        seed: int,
        lease_s: float | None,
        hold: str = "fixed",
        release_band_after_s: float | None = None,
        remote_file: str | None = None,
        report: Callable[[str], None] | None = None,
        wait_for_lowcmd: bool = False,
    ) -> None:
        from g1stack.hw_drivers.codecs.unitree_hg import LowCmdCodec, LowState, LowStateCodec
        from g1stack.hw_drivers.dds.participant import (
            ROBOT_COMMAND_READER_QOS,
            STATE_WRITER_QOS,
            DdsSession,
            interface_config,
        )
        from g1stack.hw_drivers.dds.types import LowCmd_, LowState_, lowcmd_transcoder, lowstate_transcoder
        from g1stack.hw_drivers.plant import PlantRunner

        self.robot = robot = g1_robot_spec(variant)
        self.mode_machine = robot.mode_machine if mode_machine is None else mode_machine
        self.period = 1.0 / rate_hz
        self.hold = hold
        if release_band_after_s is not None and hold != "band":
            raise HardwareError(f"dds_g1: release_band_after_s needs hold 'band', not {hold!r}")
        self.report = report or (lambda text: print(f"dds_g1: {text}", file=sys.stderr, flush=True))
        self.plant, self.plant_kind = _build_plant(plant, robot, seed, hold, release_band_after_s)
        self._band_reported = release_band_after_s is None
        self.wait_for_lowcmd = wait_for_lowcmd
        """Keep the physics still (the robot in its standing keyframe, LowState_ flowing) until the first applied
        LowCmd_: the in-process sim backend's physics starts with its controller too."""
        self._plant_idx = self.plant.joint_index(robot.joint_names)
        self.runner = PlantRunner(self.plant)
        self.faults = FaultConfig(seed=seed)
        self.log = CommandLog(log_joints)
        self._log_pos = np.array([robot.joint_index(n) for n in log_joints], dtype=np.int64)
        self._log_idx = np.arange(len(log_joints))
        self._zeros = np.zeros(robot.num_joints)
        self.stats: dict[str, int] = dict.fromkeys(
            ("lowstate_published", "lowstate_dropped", "lowstate_corrupted", "lowstate_repeated", "lowcmd_received",
             "lowcmd_applied", "lowcmd_crc_rejected", "lowcmd_malformed", "lowcmd_mode_machine_rejected",
             "lowcmd_mode_pr_rejected", "lowcmd_ignored_disconnected"), 0)  # fmt: skip
        self.stats["last_lowcmd_mode_machine"] = -1
        self.remote = RemoteInput()
        self._remote_watcher = (
            RemoteFileWatcher(remote_file, self.remote, on_error=self.report) if remote_file is not None else None
        )
        self._motor_mode = np.zeros(robot.num_joints, dtype=np.uint8)
        self._stuck: dict[int, tuple[float, float]] = {}
        self._stop = threading.Event()
        self._last_cmd_time = float("-inf")
        self._lock = threading.RLock()  # command processing vs. queries from the control thread

        self._state_codec = LowStateCodec(robot.sdk_indices)
        self._state = LowState.zeros(robot.num_joints)
        self._state.mode_machine = self.mode_machine
        self._state.version[:] = (1, 0)
        self._state.imu_temperature = 35
        self._state.temperature[:] = SIM_MOTOR_TEMPERATURE_C
        self._state.vol[:] = SIM_MOTOR_VOLTAGE_V
        self._state_cdr = lowstate_transcoder()
        self._cmd_codec = LowCmdCodec(robot.sdk_indices)
        self._cmd_cdr = lowcmd_transcoder()

        self.session = DdsSession(domain_id, interface_config(interface, lease_s=lease_s))
        self.writer = self.session.writer("rt/lowstate", LowState_, STATE_WRITER_QOS)
        self.reader = self.session.reader("rt/lowcmd", LowCmd_, ROBOT_COMMAND_READER_QOS)
        self._last_sent: bytes | None = None
        self._t0 = time.monotonic()

    # -- threads -----------------------------------------------------------------------------------------------

    def run(self, control: Callable[[G1Peer], None] | None, parent_pid: int | None) -> None:
        """Publish until stopped; ``control`` (if given) runs on its own thread and may call ``stop``."""
        if not self.wait_for_lowcmd:
            self.runner.start()
        if self._remote_watcher is not None:
            self._remote_watcher.start()
        receiver = threading.Thread(target=self._receive_loop, name="dds-g1-lowcmd", daemon=True)
        receiver.start()
        if control is not None:
            threading.Thread(target=control, args=(self,), name="dds-g1-control", daemon=True).start()
        try:
            self._publish_loop(parent_pid)
        finally:
            self._stop.set()
            self.reader.wake()
            receiver.join(timeout=1.0)
            if self._remote_watcher is not None:
                self._remote_watcher.stop()
            self.runner.stop()
            self.session.close()

    def stop(self) -> None:
        self._stop.set()

    def drain(self, quiet_s: float = 0.02, timeout_s: float = 0.3) -> None:
        """Wait until no LowCmd_ arrived for ``quiet_s`` (commands in flight are applied and logged)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and time.monotonic() - self._last_cmd_time < quiet_s:
            time.sleep(0.005)

    def _publish_loop(self, parent_pid: int | None) -> None:
        next_t = time.monotonic()
        next_parent_check = next_t
        while not self._stop.is_set():
            now = time.monotonic()
            if parent_pid is not None and now >= next_parent_check:
                next_parent_check = now + 0.2
                if os.getppid() != parent_pid:
                    return  # the parent died: we were re-parented
            self._publish_once()
            if not self._band_reported and self.plant.band_released_at is not None:
                self._band_reported = True
                self.report(f"band released at t = {self.plant.band_released_at:.2f} s (simulated)")
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -self.period:
                next_t = time.monotonic()  # fell behind (scheduler hiccup): re-base rather than burst

    def set_band(self, enabled: bool) -> None:
        """Attach or release the elastic band (``hold="band"`` only; HardwareError otherwise)."""
        if self.plant_kind != "mujoco" or self.hold != "band":
            raise HardwareError(f"there is no band to {'attach' if enabled else 'release'}: the robot is held "
                                f"{self.hold!r} (start with --hold band)")  # fmt: skip
        self.plant.set_band(enabled)
        self._band_reported = True
        self.report(f"band {'attached' if enabled else 'released'} at t = {self.plant.time:.2f} s")

    def pelvis(self) -> dict[str, Any]:
        """The simulator's pelvis (privileged, for tests and the console): position m, quaternion, height, tilt °."""
        if not hasattr(self.plant, "pelvis_pose"):
            return {"pos": None, "quat": None, "height": None, "tilt_deg": None}
        pos, quat = self.plant.pelvis_pose()
        x, y = float(quat[1]), float(quat[2])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
        return {"pos": pos.tolist(), "quat": quat.tolist(), "height": float(pos[2]), "tilt_deg": tilt}

    def _publish_once(self) -> None:
        faults, stats = self.faults, self.stats
        if faults.drop():  # disconnected counts as always dropped
            stats["lowstate_dropped"] += 1
            return
        if faults.stale and self._last_sent is not None:
            sample = self._last_sent  # the frozen firmware repeats itself, tick included
            stats["lowstate_repeated"] += 1
        else:
            sample = self._encode_state()
            self._last_sent = sample
        if faults.corrupt():
            corrupted = bytearray(sample)
            corrupted[-4] ^= 0xFF  # the crc word is the last one of the CDR payload
            sample = bytes(corrupted)
            stats["lowstate_corrupted"] += 1
        if faults.delay_s > 0:
            self._stop.wait(faults.delay_s)  # held back: the stream slows to one sample per period + delay
        self.writer.write(sample)
        stats["lowstate_published"] += 1

    def _encode_state(self) -> bytes:
        st, robot = self._state, self.robot
        q, dq, tau = self.plant.read_joints(self._plant_idx)
        stuck = {robot.joint_index(n) for n in self.faults.stuck_joints if n in robot.joint_names}
        for i in list(self._stuck):
            if i not in stuck:
                del self._stuck[i]
        for i in stuck:
            held = self._stuck.setdefault(i, (float(q[i]), float(dq[i])))
            q[i], dq[i] = held
        st.q[:], st.dq[:], st.tau_est[:] = q, dq, tau
        st.motor_mode[:] = self._motor_mode
        st.motorstate[:] = 0
        for name in self.faults.motor_error_joints:
            if name in robot.joint_names:
                st.motorstate[robot.joint_index(name)] = SIM_MOTOR_ERROR
        quat, gyro, accel = self.plant.read_imu()
        if self.wait_for_lowcmd:
            # Held still: the specific force of a body at rest is gravity's reaction, +g along world up in the body
            # frame (the keyframe's first instant has no contact force yet, and its accelerometer would read 0).
            w, x, y, z = (float(v) for v in quat)
            accel = GRAVITY * np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])
        st.quaternion[:], st.gyroscope[:], st.accelerometer[:] = quat, gyro, accel
        st.rpy[:] = _rpy_from_quat(*(float(v) for v in quat))
        st.wireless_remote[:] = np.frombuffer(self.remote.raw, dtype=np.uint8)
        st.tick = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
        frame = self._state_codec.encode(st)
        return bytes(self._state_cdr.to_cdr(frame))

    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            self.reader.wait(0.1)
            self.process_pending()

    def process_pending(self) -> None:
        """Take and apply every LowCmd_ waiting in the reader (receive thread, and before answering a query, so
        that a log read reflects every command that reached this process before the question did)."""
        from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault

        stats, plant, idx, pos = self.stats, self.plant, self._plant_idx, self._log_pos
        with self._lock:
            for sample in self.reader.take(16):
                self._last_cmd_time = time.monotonic()
                stats["lowcmd_received"] += 1
                if self.faults.disconnected:  # unplugged: nothing reaches the motors
                    stats["lowcmd_ignored_disconnected"] += 1
                    continue
                try:
                    cmd = self._cmd_codec.decode(self._cmd_cdr.from_cdr(sample))
                except FrameError as exc:
                    stats["lowcmd_crc_rejected" if exc.reason is FrameFault.CRC else "lowcmd_malformed"] += 1
                    continue
                stats["last_lowcmd_mode_machine"] = cmd.mode_machine
                if cmd.mode_machine != self.mode_machine:
                    stats["lowcmd_mode_machine_rejected"] += 1
                    continue
                if cmd.mode_pr != 0:
                    stats["lowcmd_mode_pr_rejected"] += 1  # AB mode is not simulated
                    continue
                on = cmd.mode == 1
                zeros = self._zeros
                plant.set_motor_command(
                    idx, np.where(on, cmd.q, zeros), np.where(on, cmd.dq, zeros), np.where(on, cmd.kp, zeros),
                    np.where(on, cmd.kd, zeros), np.where(on, cmd.tau, zeros),
                )  # fmt: skip
                self._motor_mode[:] = cmd.mode
                self.log.record(self._log_idx, q=cmd.q[pos], dq=cmd.dq[pos], kp=cmd.kp[pos], kd=cmd.kd[pos],
                                tau=cmd.tau[pos])  # fmt: skip
                on_log = on[pos]
                self.log.set_enabled(np.flatnonzero(on_log), True)
                self.log.set_enabled(np.flatnonzero(~on_log), False)
                stats["lowcmd_applied"] += 1
                if self.wait_for_lowcmd:
                    self.wait_for_lowcmd = False
                    self.runner.start()
                    self.report("first LowCmd_ applied: the physics runs")

    # -- control requests --------------------------------------------------------------------------------------

    def handle(self, request: dict[str, Any]) -> dict[str, Any]:
        """Answer one control request (see DdsG1Device)."""
        op = request.get("op")
        if op == "ping":
            return {"ok": True}
        if op == "faults":
            for name, value in request["fields"].items():
                if name == "seed":
                    self.faults._rng = random.Random(value)
                setattr(self.faults, name, tuple(value) if isinstance(value, list) else value)
            return {"ok": True}
        if op == "log":
            self.process_pending()
            return {"ok": True, "log": self.log_snapshot()}
        if op == "stats":
            self.process_pending()
            with self._lock:
                return {"ok": True, "stats": dict(self.stats)}
        if op == "remote":
            raw = request["bytes"]
            if len(raw) != 40:
                return {"ok": False, "error": f"wireless_remote is 40 bytes, got {len(raw)}"}
            self.remote.set_raw(bytes(raw))
            return {"ok": True}
        if op == "pelvis":
            return {"ok": True, **self.pelvis(), "time": self.plant.time}
        if op == "band":
            self.set_band(bool(request["enabled"]))
            return {"ok": True}
        if op == "plant":
            q, dq, tau = self.plant.read_joints(np.asarray(request["idx"], dtype=np.int64))
            quat, gyro, accel = self.plant.read_imu()
            return {"ok": True, "q": q.tolist(), "dq": dq.tolist(), "tau": tau.tolist(),
                    "quat": list(map(float, quat)), "gyro": list(map(float, gyro)), "accel": list(map(float, accel)),
                    "time": self.plant.time}  # fmt: skip
        if op == "stop":
            self.drain()
            self.process_pending()
            with self._lock:
                reply = {"ok": True, "log": self.log_snapshot(), "stats": dict(self.stats)}
            self.stop()
            return reply
        return {"ok": False, "error": f"unknown op {op!r}"}

    def log_snapshot(self) -> dict[str, Any]:
        log = self.log
        with log._lock:
            return {
                "count": log.count,
                "non_finite": log.non_finite,
                "enabled": log.enabled.tolist(),
                **{kind: {k: v.tolist() for k, v in getattr(log, kind).items()} for kind in ("last", "min", "max")},
            }
