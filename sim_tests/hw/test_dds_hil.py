"""unitree_dds against the simulated G1 peer process over loopback DDS: what the conformance suite does not cover.

Byte-level checks of what the backend publishes (an observer participant in this process subscribes rt/lowcmd),
CRC rejection in both directions, mode_machine echo and the variant check, tick-based staleness, peer death and a
new peer, the wireless-remote bytes, and the peer process's lifetime. Most pairs use the JointSpacePlant (the
peer starts in ~0.5 s instead of ~2 s and nothing here needs the MuJoCo G1); one exchange runs the MuJoCo G1.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack

import numpy as np
import pytest

from g1stack.hw_drivers.registry import unavailable_reason

if (_no_dds := unavailable_reason("unitree_dds")) is not None:
    pytest.skip(_no_dds, allow_module_level=True)

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers.base import Lifecycle
from g1stack.hw_drivers.codecs.unitree_hg import NUM_MOTOR_SLOTS, LowCmd, LowCmdCodec
from g1stack.hw_drivers.codecs.wireless_remote import (
    WirelessRemote,
    encode_wireless_remote,
    key_mask,
    parse_wireless_remote,
)
from g1stack.hw_drivers.dds.participant import DdsSession, RawReader, RawWriter, interface_config
from g1stack.hw_drivers.dds.types import LowCmd_, lowcmd_transcoder
from g1stack.hw_drivers.simulated.dds_g1 import simulated_pair
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, RobotState

ROBOT = g1_robot_spec()
KNEE, ELBOW = "left_knee_joint", "right_elbow_joint"
CYCLE_S = 0.002


@pytest.fixture
def open_pair() -> Iterator[Callable[..., SimPair]]:
    """Build pairs (closed at the end of the test, whatever happens)."""
    with ExitStack() as pairs:

        def make(**kwargs: object) -> SimPair:
            kwargs.setdefault("plant", "joint_space")
            return pairs.enter_context(simulated_pair(**kwargs))

        yield make


@pytest.fixture
def session(open_pair: Callable[..., SimPair]) -> Iterator[Callable[[SimPair], DdsSession]]:
    """A second participant in this process on a pair's domain (the same network configuration as its backend)."""
    sessions: list[DdsSession] = []

    def make(pair: SimPair) -> DdsSession:
        cfg = pair.backend.config
        s = DdsSession(cfg.domain_id, interface_config(cfg.interface, lease_s=cfg.lease_s))
        sessions.append(s)
        return s

    yield make
    for s in sessions:
        s.close()


def read_until(pair: SimPair, predicate: Callable[[RobotState], bool], timeout_s: float) -> RobotState:
    deadline = time.monotonic() + timeout_s
    while True:
        state = pair.backend.read()
        if predicate(state):
            return state
        assert time.monotonic() < deadline, f"not reached in {timeout_s} s: {pair.backend.health}"
        pair.advance(CYCLE_S)


def wait_for(predicate: Callable[[], bool], timeout_s: float, period_s: float = 0.01) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"condition not reached in {timeout_s} s"
        time.sleep(period_s)


def take_lowcmds(reader: RawReader, minimum: int, timeout_s: float = 2.0) -> list[LowCmd]:
    """Decode (CRC checked) what an observer received on rt/lowcmd."""
    codec, transcoder, out = LowCmdCodec(), lowcmd_transcoder(), []
    deadline = time.monotonic() + timeout_s
    while len(out) < minimum and time.monotonic() < deadline:
        reader.wait(0.05)
        out += [codec.decode(transcoder.from_cdr(s)).copy() for s in reader.take()]
    assert len(out) >= minimum, f"observer got {len(out)} LowCmd_ samples"
    return out


def hold(pair: SimPair, state: RobotState) -> JointCommand:
    cmd = JointCommand.zeros(pair.backend.joint_names)
    cmd.q[:] = state.q
    idx = [ROBOT.joint_index(n) for n in cmd.joint_names]
    cmd.kp[:], cmd.kd[:] = 2.0 * ROBOT.kp[idx], 2.0 * ROBOT.kd[idx]
    return cmd


# -- the exchange ----------------------------------------------------------------------------------------------------


def test_exchange_with_the_mujoco_g1_and_the_bytes_on_rt_lowcmd(open_pair, session) -> None:
    pair = open_pair(joint_names=(KNEE, ELBOW), plant="auto")
    b = pair.backend
    b.configure()
    state = read_until(pair, lambda s: s.healthy, 2.0)
    assert state.has_imu and state.device_tick >= 0
    if pair.notes["plant"] == "mujoco":  # pelvis held upright on the stand
        assert state.imu_quat[0] == pytest.approx(1.0, abs=1e-3)
        assert state.imu_accel[2] == pytest.approx(9.81, abs=0.05)
    observer = session(pair).reader("rt/lowcmd", LowCmd_)
    assert observer.wait_for_match(5.0)
    b.activate()
    cmd = hold(pair, state)
    knee = b.joint_names.index(KNEE)
    q0, tick0, t0 = state.q[knee], state.device_tick, time.monotonic()
    cmd.q[knee] = q0 + 0.3
    for _ in range(round(0.5 / CYCLE_S)):
        state = pair.exchange(cmd)
    assert state.healthy
    assert state.q[knee] - q0 > 0.2  # followed the step
    # The robot's clock is in ms and advanced with the wall clock.
    elapsed_ms = (time.monotonic() - t0) * 1000.0
    assert elapsed_ms - 50 < state.device_tick - tick0 < elapsed_ms + 50

    sent = take_lowcmds(observer, minimum=1)[-1]  # keep-last-1: the newest command
    slots = {ROBOT.joint(KNEE).sdk_index, ROBOT.joint(ELBOW).sdk_index}
    assert sent.mode_machine == 5 and sent.mode_pr == 0  # echoed from LowState_, PR mode
    assert [s for s in range(NUM_MOTOR_SLOTS) if sent.mode[s] == 1] == sorted(slots)
    unused = [s for s in range(NUM_MOTOR_SLOTS) if s not in slots]
    assert not np.any(sent.kp[unused]) and not np.any(sent.kd[unused]) and not np.any(sent.q[unused])
    assert sent.q[ROBOT.joint(KNEE).sdk_index] == pytest.approx(q0 + 0.3, abs=1e-6)
    stats = pair.device.stats()
    assert stats["last_lowcmd_mode_machine"] == 5
    # The peer's reader keeps the newest sample only (as a control loop should): under load a few are superseded.
    assert stats["lowcmd_applied"] > 150 and stats["lowcmd_crc_rejected"] == 0
    assert pair.device.received.enabled.all()


def test_the_waist_locked_variant_echoes_its_own_mode_machine(open_pair) -> None:
    pair = open_pair(variant="g1_29dof_waist_locked")
    b = pair.backend
    assert b.expected_mode_machine == 6 and "waist_roll_joint" not in b.joint_names
    b.configure()
    b.activate()
    state = read_until(pair, lambda s: s.healthy, 2.0)
    for _ in range(20):
        pair.exchange(hold(pair, state))
    wait_for(lambda: pair.device.stats()["lowcmd_applied"] >= 10, 2.0)
    assert pair.device.stats()["last_lowcmd_mode_machine"] == 6


def test_activation_is_refused_when_the_robot_is_another_variant(open_pair) -> None:
    pair = open_pair(peer_mode_machine=6)  # a waist-locked robot answering a g1_29dof profile
    b = pair.backend
    b.configure()
    assert read_until(pair, lambda s: s.healthy, 2.0)  # reading is fine: that is how we know what it is
    with pytest.raises(HardwareError, match=r"reports mode_machine 6 \(G1 29-DoF waist-locked\).*refusing to activate"):
        b.activate()
    assert b.lifecycle is Lifecycle.INACTIVE
    assert pair.device.stats()["lowcmd_received"] == 0  # not a single command went out


# -- CRC both ways ---------------------------------------------------------------------------------------------------


def test_lowstate_with_a_bad_crc_is_counted_and_discarded(open_pair) -> None:
    pair = open_pair()
    b = pair.backend
    b.configure()
    good = read_until(pair, lambda s: s.healthy, 2.0).copy()
    pair.device.faults.corrupt_crc_rate = 1.0
    time.sleep(0.05)  # samples already in flight were good
    b.read()
    before = b.health.crc_errors
    for _ in range(10):
        state = b.read()
        assert not state.healthy
        assert np.all(state.joint_fault == JointFault.CRC)
    assert state.seq == b.state.seq and state.device_tick != -1
    assert b.health.crc_errors - before >= 5  # ~one per 2 ms over ≥ 10 read timeouts
    assert b.health.timeouts == 0  # samples did arrive: not a timeout
    assert pair.device.stats()["lowstate_corrupted"] >= b.health.crc_errors
    seq = state.seq
    pair.device.faults.corrupt_crc_rate = 0.0
    state = read_until(pair, lambda s: s.healthy, 1.0)
    assert state.seq > seq and state.device_tick > good.device_tick


def test_lowcmd_with_a_bad_crc_or_another_mode_machine_is_ignored_by_the_robot(open_pair, session) -> None:
    pair = open_pair()
    b = pair.backend
    b.configure()  # reads only: the test publishes the commands itself
    q0 = read_until(pair, lambda s: s.healthy, 2.0).q[ROBOT.joint_index(KNEE)]
    writer: RawWriter = session(pair).writer("rt/lowcmd", LowCmd_)
    assert writer.wait_for_match(5.0)
    codec, transcoder, n = LowCmdCodec.for_robot(ROBOT), lowcmd_transcoder(), ROBOT.num_joints
    q, kp, kd, z = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    knee = ROBOT.joint_index(KNEE)
    q[knee], kp[knee], kd[knee] = q0 + 0.5, 100.0, 2.0
    mode = np.zeros(n, dtype=np.uint8)
    mode[knee] = 1

    def send(mode_machine: int, corrupt: bool, seconds: float = 0.1) -> None:
        frame = bytearray(codec.encode(q, z, z, kp, kd, mode=mode, mode_pr=0, mode_machine=mode_machine))
        if corrupt:
            frame[1000] ^= 0x01  # the crc word
        sample = bytes(transcoder.to_cdr(frame))
        for _ in range(round(seconds / CYCLE_S)):
            writer.write(sample)
            time.sleep(CYCLE_S)

    def knee_q() -> float:
        state = b.read()
        assert state.healthy
        return state.q[b.joint_names.index(KNEE)]

    # 50 frames each; the simulated robot takes the newest sample when it polls, so on a loaded machine it may see
    # only a few of them: what matters is that every one it sees is rejected, and none reaches the motor.
    send(mode_machine=5, corrupt=True)
    wait_for(lambda: pair.device.stats()["lowcmd_crc_rejected"] >= 3, 3.0)
    send(mode_machine=6, corrupt=False)
    wait_for(lambda: pair.device.stats()["lowcmd_mode_machine_rejected"] >= 3, 3.0)
    stats = pair.device.stats()
    assert stats["lowcmd_applied"] == 0 and pair.device.received.count == 0
    assert knee_q() == pytest.approx(q0, abs=1e-6)  # nothing reached the motor
    send(mode_machine=5, corrupt=False, seconds=0.3)  # the same command, well-formed: it is obeyed
    assert pair.device.stats()["lowcmd_applied"] > 0
    assert knee_q() - q0 > 0.2


# -- staleness, death, a new peer ------------------------------------------------------------------------------------


def test_a_tick_that_stops_advancing_is_stale_not_fresh(open_pair) -> None:
    pair = open_pair()
    b = pair.backend
    b.configure()
    b.activate()
    state = read_until(pair, lambda s: s.healthy, 2.0)
    cmd = hold(pair, state)
    pair.device.faults.stale = True
    time.sleep(0.02)
    pair.exchange(cmd)  # consume whatever was fresh before the freeze
    seq, tick, stamp = b.state.seq, b.state.device_tick, b.state.joint_stamp.copy()
    stale_reads = b.health.stale_reads
    t0 = time.monotonic()
    while time.monotonic() - t0 < b.timing.stale_after_s + 0.05:
        state = pair.exchange(cmd)
        assert state.seq == seq and state.device_tick == tick
        assert np.array_equal(state.joint_stamp, stamp)  # a repeated state does not renew the stamps
    assert np.all(state.joint_fault == JointFault.STALE)
    assert b.health.stale_reads - stale_reads > 10 and b.health.timeouts == 0  # samples kept arriving
    assert pair.device.stats()["lowstate_repeated"] > 10
    pair.device.faults.stale = False
    state = read_until(pair, lambda s: s.healthy, 0.5)
    assert state.seq > seq and state.device_tick > tick


def test_peer_death_reads_timeout_then_disconnected_and_a_new_peer_is_picked_up(open_pair) -> None:
    pair = open_pair(lease_s=0.5)
    b = pair.backend
    b.configure()
    b.activate()
    cmd = hold(pair, read_until(pair, lambda s: s.healthy, 2.0))
    assert b.lowstate_publishers == 1 and b.lowcmd_subscribers == 1
    pair.device.kill()  # no goodbye: DDS only learns it when the peer's 0.5 s lease expires
    t0 = time.monotonic()
    state = read_until(pair, lambda s: bool(np.all(s.joint_fault == JointFault.TIMEOUT)), 0.2)
    assert not state.healthy and b.health.timeouts > 0
    state = read_until(pair, lambda s: bool(np.all(s.joint_fault == JointFault.DISCONNECTED)), 3.0)
    assert time.monotonic() - t0 > 0.3  # … not before the lease ran out
    assert b.lowstate_publishers == 0
    assert b.write(cmd).sent  # publishing with nobody listening neither fails nor blocks
    pair.device.start()  # the robot comes back (a new process, its tick restarts)
    state = read_until(pair, lambda s: s.healthy, 10.0)
    wait_for(lambda: b.lowcmd_subscribers == 1, 5.0)  # each direction's discovery matches on its own time
    for _ in range(20):
        pair.exchange(cmd)
    wait_for(lambda: pair.device.stats()["lowcmd_applied"] > 0, 2.0)


# -- the remote, the peer's lifetime ---------------------------------------------------------------------------------


def test_wireless_remote_bytes_reach_the_state(open_pair) -> None:
    pair = open_pair()
    b = pair.backend
    b.configure()
    remote = WirelessRemote(keys=key_mask("L2", "R2"), lx=0.25, rx=-0.5, ry=0.75, l2=1.0, ly=-1.0, head=b"\x55\x51")
    raw = encode_wireless_remote(remote)
    pair.device.set_wireless_remote(raw)
    state = read_until(pair, lambda s: s.healthy and bytes(s.wireless_remote) == raw, 1.0)
    parsed = parse_wireless_remote(state.wireless_remote)
    assert parsed.is_pressed("L2", "R2") and not parsed.is_pressed("A")
    assert (parsed.lx, parsed.rx, parsed.ry, parsed.l2, parsed.ly) == (0.25, -0.5, 0.75, 1.0, -1.0)


def test_fault_fields_are_forwarded_and_the_log_is_mirrored_read_only(open_pair) -> None:
    pair = open_pair()
    faults = pair.device.faults
    faults.stuck_joints = [KNEE]  # a list is accepted and stored as a tuple, like FaultConfig's field
    assert faults.stuck_joints == (KNEE,)
    faults.drop_rate = 1.0
    dropped = pair.device.stats()["lowstate_dropped"]
    wait_for(lambda: pair.device.stats()["lowstate_dropped"] > dropped + 10, 1.0)
    faults.drop_rate = 0.0
    with pytest.raises(HardwareError, match="records its commands"):
        pair.device.received.record(np.array([0]), q=np.zeros(1))
    assert pair.device.received.count == 0 and not pair.device.received.enabled.any()


def _gone(pid: int) -> bool:
    """The process has exited (a zombie counts: it runs no code)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_close_ends_the_peer_within_a_second(open_pair) -> None:
    pair = open_pair()
    pair.backend.configure()
    pid = pair.device.pid
    assert pid is not None and not _gone(pid)
    t0 = time.monotonic()
    pair.close()
    assert time.monotonic() - t0 < 1.0
    assert _gone(pid) and not pair.device.alive
    assert pair.device.final_stats["lowstate_published"] > 0
    pair.close()  # idempotent


def test_the_peer_exits_when_its_parent_dies() -> None:
    script = textwrap.dedent(
        """
        import os
        from g1stack.hw_drivers.dds.participant import unique_domain_id
        from g1stack.hw_drivers.simulated.dds_g1 import DdsG1Device
        device = DdsG1Device(("left_knee_joint",), domain_id=unique_domain_id(), plant="joint_space")
        device.start()
        print(device.pid, flush=True)
        os._exit(0)  # die without stopping the peer
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True)
    pid = int(out.stdout.strip())
    wait_for(lambda: _gone(pid), 3.0)


def test_a_plant_object_cannot_cross_the_process_boundary() -> None:
    with pytest.raises(HardwareError, match="pass plant as a name"):
        simulated_pair(plant=object())
