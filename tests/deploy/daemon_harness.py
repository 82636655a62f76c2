"""Driving a whole Daemon in a test: one on a test backend (no simulator, nothing built from the hardware config),
polling waits, the damp chord on a simulated robot's remote.

Shared by tests/deploy/test_kernels.py and the real-time daemon tests in sim_tests/deploy/ (and the scripts they run
in a subprocess: ``from tests.deploy.daemon_harness import make_daemon``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from g1stack.deploy.config import (
    ControlConfig,
    DeployConfig,
    HardwareConfig,
    LoopConfig,
    PolicyConfig,
    RunConfig,
    StandConfig,
    StartupConfig,
    TelemetryConfig,
)
from g1stack.deploy.daemon import Daemon
from g1stack.deploy.state_machine import Mode
from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.codecs.wireless_remote import WirelessRemote, encode_wireless_remote, key_mask


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``predicate`` every 5 ms until it holds; AssertionError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.005)


def wait_for_run(daemon: Daemon, timeout: float = 10.0) -> None:
    """Poll every 50 ms until ``daemon`` is in RUN; AssertionError showing its events after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while daemon.mode is not Mode.RUN:
        assert time.monotonic() < deadline, daemon.events
        time.sleep(0.05)


def damp_by_remote(daemon: Daemon, set_wireless_remote: Callable[[bytes], object]) -> None:
    """L2+B on the robot's remote (its raw bytes handed to the simulated robot's ``set_wireless_remote``): DAMP
    within 3 s, or AssertionError."""
    raw = encode_wireless_remote(WirelessRemote(keys=key_mask("L2", "B"), lx=0.0, rx=0.0, ry=0.0, l2=1.0, ly=0.0))
    set_wireless_remote(raw)
    deadline = time.monotonic() + 3.0
    while daemon.mode is not Mode.DAMP:
        assert time.monotonic() < deadline, "the remote chord did not reach the daemon"
        time.sleep(0.02)


def make_daemon(folder: Path, backend: HardwareBackend, **loop: object) -> Daemon:
    """The standing policy straight to RUN on ``backend``; socket and session under ``folder`` (keep it short: the
    socket path must stay < 108 bytes). ``loop``: LoopConfig fields."""
    config = DeployConfig(
        hardware=HardwareConfig(simulated="sim"),  # not built: the test's backend is driven instead
        policy=PolicyConfig(builtin="standing"),
        loop=LoopConfig(**loop),  # type: ignore[arg-type]
        stand=StandConfig(duration_s=0.1),
        run=RunConfig(blend_s=0.1),
        control=ControlConfig(socket=str(folder / "d.sock")),
        telemetry=TelemetryConfig(session_root=str(folder)),
        startup=StartupConfig(state="run"),
    )
    return Daemon(config, session_dir=folder / "session", backend=backend, console_log=False)
