"""The frozen-encoder trigger on every backend: each simulated device's ``stuck_joints`` fault (valid frames, an
in-range value that never changes) read through the real backend code, fed to the loop monitors at 500 Hz with a
command that asks the joint to move — the trigger fires naming the joint, and not before the fault."""

from __future__ import annotations

import numpy as np
import pytest

from g1stack.deploy.monitors import LoopMonitors
from g1stack.deploy.safety import SafetyConfig, Trigger
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.selftest import moderate_gains
from g1stack.hw_drivers.types import JointCommand

BACKENDS = ("sim", pytest.param("unitree_dds", marks=pytest.mark.dds), "can", "serial", "dynamixel", "composite")
CYCLE_S = 0.002
TICKS = 25


@pytest.mark.parametrize("name", BACKENDS)
def test_a_stuck_encoder_trips_the_frozen_encoder_trigger(name: str) -> None:
    pair = registry.simulated_pair(name)
    try:
        backend = pair.backend
        backend.configure()
        backend.activate()
        names = backend.joint_names
        monitors = LoopMonitors(SafetyConfig(frozen_encoder_ticks=TICKS), names, CYCLE_S)

        def exchange(cmd: JointCommand):
            backend.write(cmd)
            pair.advance(CYCLE_S)
            state = backend.read()
            verdict = monitors.check(state, now=state.timestamp)
            monitors.note_command(cmd)
            return state, verdict

        damping = JointCommand.damping(names, 0.5)
        for _ in range(500):
            state, _ = exchange(damping)
            if state.healthy:
                break
        assert state.healthy
        hold = JointCommand.zeros(names)
        hold.q[:] = state.q
        hold.kp[:], hold.kd[:] = moderate_gains(names)
        lim = backend.limits
        joint = len(names) - 1
        # Commanded 0.2 rad away from where it is, before the fault: the joint moves, nothing fires.
        move = hold.copy()
        move.q[joint] = np.clip(state.q[joint] + 0.2, lim.lower[joint] + 0.01, lim.upper[joint] - 0.01)
        for _ in range(3 * TICKS):
            _, verdict = exchange(move)
            assert verdict.ok, (name, verdict)
        pair.device.faults.stuck_joints = (names[joint],)
        away = move.copy()
        away.q[joint] = np.clip(state.q[joint] - 0.2, lim.lower[joint] + 0.01, lim.upper[joint] - 0.01)
        fired = None
        for k in range(20 * TICKS):
            _, verdict = exchange(away)
            if not verdict.ok:
                fired = k
                break
        assert fired is not None, f"{name}: the stuck encoder was never noticed"
        assert verdict.trigger is Trigger.FROZEN_ENCODER and verdict.joint == names[joint], verdict
        assert fired < 10 * TICKS  # within ~10× N fresh states (devices refresh at their own rate)
    finally:
        pair.close()
