"""DdsG1Device: the parent-side handle of the peer process (start and stop it, its control channel, faults, the
command log and stats)."""

from __future__ import annotations

import contextlib
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

from g1stack.hw_drivers.simulated.dds_g1.constants import MODULE
from g1stack.hw_drivers.simulated.dds_g1.mirrors import RemoteCommandLog, RemoteFaultConfig, RemotePlant
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.types import HardwareError


class DdsG1Device:
    """Parent-side handle of the peer process: start/stop it, inject faults, read its command log and stats.

    Args:
        joint_names: joints the command log records (the backend's joints).
        domain_id: DDS domain of the peer (use a test-unique one: dds.participant.unique_domain_id).
        variant: G1 variant the peer simulates.
        mode_machine: what the peer reports (None: the variant's) — set another to test the variant check.
        plant: ``auto`` (MuJoCo if importable), ``mujoco`` or ``joint_space``.
        rate_hz: LowState_ rate, Hz.
        seed: seed of the fault draws and the plant noise.
        lease_s: the peer's DDS lease, s: how long the backend takes to notice a killed peer as DISCONNECTED.
        interface: ``lo`` (loopback only).
        startup_timeout_s: how long ``start`` waits for the peer to report ready, s.
        hold: ``fixed`` (the pelvis on a stand, the default), ``band`` (elastic band) or ``none`` (free).
        release_band_after_s: ``hold="band"``: release it this long after the first LowCmd_ with a gain, s.
        wait_for_lowcmd: keep the physics still (standing in the keyframe) until the first applied LowCmd_.
    """

    def __init__(
        self,
        joint_names: tuple[str, ...],
        *,
        domain_id: int,
        variant: str = "g1_29dof",
        mode_machine: int | None = None,
        plant: str = "auto",
        rate_hz: float = 500.0,
        seed: int = 0,
        lease_s: float | None = 1.0,
        interface: str = "lo",
        startup_timeout_s: float = 30.0,
        hold: str = "fixed",
        release_band_after_s: float | None = None,
        wait_for_lowcmd: bool = False,
    ) -> None:
        self.joint_names = tuple(joint_names)
        self.hold = hold
        self.release_band_after_s = release_band_after_s
        self.wait_for_lowcmd = wait_for_lowcmd
        self.domain_id = domain_id
        self.variant = variant
        self.mode_machine = mode_machine
        self.plant_kind = plant
        self.rate_hz = rate_hz
        self.seed = seed
        self.lease_s = lease_s
        self.interface = interface
        self.startup_timeout_s = startup_timeout_s
        self.faults: FaultConfig = RemoteFaultConfig(self._send_faults, seed=seed)
        """A :class:`RemoteFaultConfig`: each field assignment is sent to the peer and acknowledged."""
        self._log = RemoteCommandLog(self.joint_names, self._fetch_log)
        self.received: CommandLog = self._log
        """A :class:`RemoteCommandLog`: the peer's log, fetched on every read of a field."""
        self.plant: RemotePlant | None = None
        self.info: dict[str, Any] = {}
        """The peer's ready message: plant kind, dt, joints, mode_machine, pid."""
        self.final_stats: dict[str, int] = {}
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr: Any = None
        self._buffer = b""
        self._lock = threading.Lock()

    # -- process ---------------------------------------------------------------------------------------------

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self) -> None:
        """Start the peer process and wait until it publishes (HardwareError with its stderr if it fails)."""
        if self.alive:
            return
        cmd = [sys.executable, "-m", MODULE, "--control", "stdio", "--domain", str(self.domain_id),
               "--interface", self.interface, "--variant", self.variant, "--plant", self.plant_kind,
               "--rate", str(self.rate_hz), "--seed", str(self.seed),
               "--log-joints", ",".join(self.joint_names), "--hold", self.hold]  # fmt: skip
        if self.release_band_after_s is not None:
            cmd += ["--release-band-after", str(self.release_band_after_s)]
        if self.wait_for_lowcmd:
            cmd += ["--wait-for-lowcmd"]
        if self.mode_machine is not None:
            cmd += ["--mode-machine", str(self.mode_machine)]
        if self.lease_s is not None:
            cmd += ["--lease", str(self.lease_s)]
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the process; closed in _close_pipes
        self._buffer = b""
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr)
        try:
            ready = self._read_line(self.startup_timeout_s)
        except HardwareError as exc:
            self._terminate()
            raise HardwareError(f"dds_g1 peer did not start: {exc}{self._stderr_tail()}") from None
        self.info = ready
        self.plant = RemotePlant(self, tuple(ready["joints"]), float(ready["dt"]))
        self._log.refresh()

    def kill(self) -> None:
        """SIGKILL the peer (a robot that loses power: no goodbye, its DDS lease has to expire)."""
        with self._lock:
            if self._proc is not None and self._proc.poll() is None:
                self._proc.kill()
                self._proc.wait(timeout=5.0)
            self._close_pipes()

    def stop(self) -> None:
        """Stop the peer (after fetching its final command log); within a second, killing it if need be."""
        with self._lock:
            if self._proc is None:
                return
            if self._proc.poll() is None:
                try:
                    reply = self._request_locked({"op": "stop"}, timeout_s=0.6)
                    self._log.refresh(reply["log"])
                    self.final_stats = reply["stats"]
                except HardwareError:
                    pass
            self._terminate()

    def _terminate(self) -> None:
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            with contextlib.suppress(OSError):
                if proc.stdin is not None:  # always a pipe here
                    proc.stdin.close()  # EOF: the peer's control loop stops it
            try:
                proc.wait(timeout=0.4)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(timeout=0.3)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=2.0)
        self._close_pipes()

    def _close_pipes(self) -> None:
        proc = self._proc
        if proc is not None:
            for stream in (proc.stdin, proc.stdout):
                try:
                    if stream is not None:
                        stream.close()
                except OSError:
                    pass
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def _stderr_tail(self, limit: int = 2000) -> str:
        if self._stderr is None:
            return ""
        try:
            self._stderr.seek(0)
            text = self._stderr.read().decode(errors="replace")
        except (OSError, ValueError):
            return ""
        return f"\n--- peer stderr ---\n{text[-limit:]}" if text.strip() else ""

    # -- control channel ----------------------------------------------------------------------------------------

    def _read_line(self, timeout_s: float) -> dict[str, Any]:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        fd = proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise HardwareError(f"no reply from the peer within {timeout_s} s")
            ready, _, _ = select.select([fd], [], [], remaining)
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    raise HardwareError(f"the peer exited (status {proc.poll()})")
                self._buffer += chunk
        line, _, self._buffer = self._buffer.partition(b"\n")
        reply: dict[str, Any] = json.loads(line)
        return reply

    def _request_locked(self, request: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        proc = self._proc
        if proc is None or proc.poll() is not None or proc.stdin is None or proc.stdin.closed:
            raise HardwareError("the dds_g1 peer is not running")
        try:
            proc.stdin.write(json.dumps(request).encode() + b"\n")
            proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise HardwareError(f"the dds_g1 peer is gone: {exc}") from None
        reply = self._read_line(timeout_s)
        if not reply.get("ok"):
            raise HardwareError(f"dds_g1 peer refused {request.get('op')!r}: {reply.get('error')}")
        return reply

    def request(self, op: str, timeout_s: float = 5.0, **fields: Any) -> dict[str, Any]:
        """Send one control request to the peer and return its reply (HardwareError if it is gone or refuses)."""
        with self._lock:
            return self._request_locked({"op": op, **fields}, timeout_s)

    def _send_faults(self, fields: dict[str, Any]) -> None:
        self.request("faults", fields=fields)

    def _fetch_log(self) -> dict[str, Any] | None:
        if not self.alive:
            return None
        try:
            log: dict[str, Any] = self.request("log")["log"]
        except HardwareError:
            return None
        return log

    def stats(self) -> dict[str, int]:
        """The peer's counters (LowState_ published/dropped/…, LowCmd_ received/applied/rejected by reason)."""
        if not self.alive:
            return dict(self.final_stats)
        stats: dict[str, int] = self.request("stats")["stats"]
        return stats

    def set_wireless_remote(self, raw: bytes | bytearray) -> None:
        """Make the peer publish these 40 wireless-remote bytes in every LowState_ from now on."""
        self.request("remote", bytes=list(bytes(raw)))

    def pelvis(self) -> dict[str, Any]:
        """The simulator's pelvis (privileged): ``pos`` m, ``quat`` w,x,y,z, ``height`` m, ``tilt_deg``, ``time`` s."""
        return self.request("pelvis")

    def set_band(self, enabled: bool) -> None:
        """Attach or release the peer's elastic band (``hold="band"``; HardwareError otherwise)."""
        self.request("band", enabled=bool(enabled))
