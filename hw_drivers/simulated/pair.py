"""SimPair: a backend wired to its simulated device and plant, as the conformance suite and selftest use it."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.plant import Plant
from g1stack.hw_drivers.simulated.faults import CommandLog, FaultConfig
from g1stack.hw_drivers.types import JointCommand, JointFault, RobotState

CYCLE_S = 0.002
"""One exchange, s (the 500 Hz command rate of the G1)."""


class SimulatedDevice(Protocol):
    """What every simulated device exposes to tests."""

    faults: FaultConfig
    """Flip fields at any time to inject faults into the replies."""
    received: CommandLog
    """Decoded joint-side commands that reached the device."""

    def start(self) -> None: ...

    def stop(self) -> None:
        """Stop answering and release ports/threads/processes. Idempotent."""
        ...


@dataclass(eq=False)
class SimPair:
    """A backend (not yet configured) plus the simulated device it talks to and the plant behind that."""

    backend: HardwareBackend
    device: SimulatedDevice
    plant: Plant | None
    """The plant when it lives in this process (lock-step); None when the device owns it elsewhere."""
    lock_step: bool = True
    """True: ``advance`` steps the plant. False: the device runs in real time and ``advance`` waits."""
    settle_s: float = 0.0005
    """Sleep after stepping, s, so device threads can answer."""
    notes: dict[str, object] = field(default_factory=dict)

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass (lock-step: step the plant; real time: sleep)."""
        if self.lock_step and self.plant is not None:
            self.plant.step(max(1, round(seconds / self.plant.dt)))
            if self.settle_s:
                time.sleep(self.settle_s)
        else:
            time.sleep(seconds)

    def exchange(self, cmd: JointCommand, seconds: float = CYCLE_S) -> RobotState:
        """One cycle: write ``cmd``, let ``seconds`` pass, read the state."""
        self.backend.write(cmd)
        self.advance(seconds)
        return self.backend.read()

    def exchange_until(
        self, cmd: JointCommand, predicate: Callable[[RobotState], bool], timeout_s: float, seconds: float = CYCLE_S
    ) -> RobotState:
        """Exchange ``cmd`` every ``seconds`` until ``predicate(state)``; AssertionError after ``timeout_s``.

        The error names the last state's per-joint faults and the backend's health counters.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            state = self.exchange(cmd, seconds)
            if predicate(state):
                return state
            if time.monotonic() > deadline:
                faults = {n: JointFault(int(f)).name for n, f in zip(state.joint_names, state.joint_fault, strict=True)}
                raise AssertionError(f"condition not reached in {timeout_s} s; healthy={state.healthy}, "
                                     f"faults={faults}, health={self.backend.health}")  # fmt: skip

    def close(self) -> None:
        try:
            self.backend.close()
        finally:
            self.device.stop()

    def __enter__(self) -> SimPair:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
