"""The serial (GO-M8010-6 on RS-485) backend against its simulated motors on raw ptys, with a numpy plant.

Byte-exact frames for hand-worked commands, the joint ↔ rotor mapping (hand-worked and property-based), configure
and activation errors, every fault path (timeout, CRC, malformed, frozen, unplugged, echo), parallel ports.
"""

from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers import registry
from g1stack.hw_drivers.backends.serial_gom8010 import (
    GoM8010Backend,
    GoM8010Options,
    MotorConfig,
    PortConfig,
    RotorMap,
)
from g1stack.hw_drivers.base import BackendTiming, Lifecycle
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.codecs.crc import crc16_kermit
from g1stack.hw_drivers.plant import JointSpacePlant
from g1stack.hw_drivers.profile import load_profile, parse_options
from g1stack.hw_drivers.simulated.gom8010_bus import default_port_split, pair_for_motors
from g1stack.hw_drivers.simulated.gom8010_bus.motor import _Motor
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError, JointCommand, JointFault, JointLimits, RobotState

ROBOT = g1_robot_spec()
CONFIGS = Path(__file__).resolve().parents[2] / "configs"
REFERENCE_COMMAND = bytes.fromhex("FE EE 13 80 00 51 00 5F 14 00 00 80 00 19 00 EF 4C")
R = go.GEAR_RATIO
KNEE, ELBOW, WRIST = "left_knee_joint", "left_elbow_joint", "right_wrist_roll_joint"


def g1_plant(names: tuple[str, ...]) -> JointSpacePlant:
    return JointSpacePlant(names, effort=np.array([ROBOT.joint(n).effort for n in names]))


@pytest.fixture(autouse=True)
def no_threads_left_behind() -> Iterator[None]:
    yield
    alive = [t.name for t in threading.enumerate() if t.name.startswith("gom8010")]
    assert alive == [], f"threads left running: {alive}"


@pytest.fixture
def make_pair() -> Iterator[Callable[..., SimPair]]:
    """``make_pair(ports_of_motor_configs, **pair_for_motors kwargs)``: a pair on a JointSpacePlant, closed after."""
    pairs: list[SimPair] = []

    def make(motor_ports: list[list[MotorConfig]], **kwargs: object) -> SimPair:
        names = tuple(m.joint for p in motor_ports for m in p)
        kwargs.setdefault("plant", g1_plant(names))
        kwargs.setdefault("record_raw", 256)
        pair = pair_for_motors(motor_ports, **kwargs)
        pairs.append(pair)
        return pair

    yield make
    for pair in pairs:
        pair.close()
        assert pair.device.errors == []


def motors(*joints: str, **fields: object) -> list[MotorConfig]:
    return [MotorConfig(joint=j, id=k, **fields) for k, j in enumerate(joints)]


def read_until(backend: GoM8010Backend, done: Callable[[RobotState], bool], timeout: float = 2.0) -> RobotState:
    """Read until ``done(state)``; every read waits for the bus, so this is paced by the exchanges, not a sleep."""
    deadline = time.monotonic() + timeout
    while True:
        state = backend.read()
        if done(state):
            return state
        assert time.monotonic() < deadline, f"not reached in {timeout} s: faults {state.joint_fault}, {backend.health}"


def hold_command(backend: GoM8010Backend, kp: float = 20.0, kd: float = 1.0) -> JointCommand:
    cmd = JointCommand.zeros(backend.joint_names)
    cmd.q[:] = backend.read().q
    cmd.kp[:], cmd.kd[:] = kp, kd
    return cmd


# -- options -------------------------------------------------------------------------------------------------


def _port(device: str, joint: str) -> dict:
    return {"device": device, "motors": [{"joint": joint, "id": 0}]}


def _raw_options(**over: object) -> dict:
    raw = {"ports": [{"device": "/dev/ttyUSB0", "motors": [{"joint": KNEE, "id": 0}, {"joint": ELBOW, "id": 1}]}]}
    raw.update(over)
    return raw


def test_options_parse_with_defaults() -> None:
    opts = parse_options(GoM8010Options, _raw_options(), "test")
    port = opts.ports[0]
    assert port.baudrate == 4_000_000
    assert port.motors[0] == MotorConfig(joint=KNEE, id=0, direction=1, zero_offset=0.0, gear_ratio=6.33)
    assert opts.reply_timeout_s == 0.002


@pytest.mark.parametrize(
    ("ports", "message"),
    [
        ([{"device": "/dev/a", "motors": [{"joint": f"j{i}", "id": i % 15} for i in range(16)]}], "16 motors"),
        ([{"device": "/dev/a", "motors": [{"joint": "a", "id": 3}, {"joint": "b", "id": 3}]}], "id 3 is used by"),
        ([{"device": "/dev/a", "motors": [{"joint": "a", "id": 15}]}], "id must be 0..14"),
        ([{"device": "/dev/a", "motors": [{"joint": "a", "id": -1}]}], "id must be 0..14"),
        ([{"device": "/dev/a", "motors": [{"joint": "a", "id": 0, "direction": 0}]}], "direction must be 1 or -1"),
        ([{"device": "/dev/a", "motors": [{"joint": "a", "id": 0, "gear_ratio": 0.0}]}], "gear_ratio: must be > 0"),
        ([{"device": "/dev/a", "motors": []}], "0 motors"),
        ([_port("/dev/a", "a"), _port("/dev/b", "a")], "'a' is on both /dev/a and /dev/b"),
        ([_port("/dev/a", "a"), _port("/dev/a", "b")], r"\['/dev/a'\] listed twice"),
        ([{"device": "/dev/a", "motors": [{"joint": "a", "id": 0, "offset": 1.0}]}], r"unknown key\(s\) \['offset'\]"),
    ],
)  # fmt: skip
def test_bad_options_are_refused_with_a_clear_message(ports: list, message: str) -> None:
    with pytest.raises(HardwareError, match=message):
        parse_options(GoM8010Options, {"ports": ports}, "profile.yaml: options")


def test_every_joint_needs_exactly_one_motor() -> None:
    opts = parse_options(GoM8010Options, _raw_options(), "test")
    with pytest.raises(HardwareError, match=r"joints \['left_wrist_roll_joint'\] have no motor"):
        GoM8010Backend(JointLimits.from_robot_spec(ROBOT, (KNEE, ELBOW, "left_wrist_roll_joint")), opts)
    with pytest.raises(HardwareError, match=r"motors for \['left_elbow_joint'\] drive joints that are not"):
        GoM8010Backend(JointLimits.from_robot_spec(ROBOT, (KNEE,)), opts)


def test_limits_are_fitted_to_what_the_codec_carries() -> None:
    opts = parse_options(GoM8010Options, _raw_options(), "test")
    limits = JointLimits.from_robot_spec(ROBOT, (KNEE, ELBOW), kp_max=5000.0, kd_max=10.0)
    backend = GoM8010Backend(limits, opts)
    # kp ≤ 25.599 rotor = 25.599·6.33² = 1025.7 N·m/rad joint side; kd 10 and the G1 efforts/speeds fit already.
    assert backend.limits.kp_max == pytest.approx([25.599 * R * R] * 2, rel=1e-8)
    assert np.all(backend.limits.kp_max * (1 / R**2) <= go.K_LIMIT)
    assert backend.limits.kd_max.tolist() == [10.0, 10.0]
    assert backend.limits.effort.tolist() == [139.0, 25.0]
    assert backend.limits.lower.tolist() == list(limits.lower)


def test_the_example_profile_builds_the_backend() -> None:
    profile = load_profile(CONFIGS / "hw" / "serial_g1.yaml")
    backend = registry.open_backend(profile)
    assert isinstance(backend, GoM8010Backend)
    assert backend.joint_names == ROBOT.joint_names
    assert [len(p.motors) for p in backend.options.ports] == [15, 14]
    assert backend.motor_location("right_knee_joint") == ("/dev/ttyUSB0", 9)
    assert backend.rotor_map.direction[ROBOT.joint_index("right_knee_joint")] == -1
    if not os.path.exists("/dev/ttyUSB0"):
        with pytest.raises(HardwareError, match="port /dev/ttyUSB0 does not exist"):
            backend.configure()
        assert backend.lifecycle is Lifecycle.UNCONFIGURED
    backend.close()


def test_default_split_puts_legs_and_waist_on_one_port_and_arms_on_the_other() -> None:
    legs, arms = default_port_split(ROBOT.joint_names)
    assert len(legs) == 15 and len(arms) == 14
    assert legs[-3:] == ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]
    assert all("shoulder" in n or "elbow" in n or "wrist" in n for n in arms)


# -- joint ↔ rotor -------------------------------------------------------------------------------------------


def test_rotor_map_by_hand() -> None:
    # A motor mounted reversed (s = −1) with its rotor zero at q₀ = 0.5 rad, gear 6.33; joint command q 0.25,
    # dq 1.5, tau −3, kp 20, kd 1:
    #   q_r = −6.33·(0.25 − 0.5) = 1.5825      dq_r = −6.33·1.5 = −9.495      tau_r = −(−3)/6.33 = 0.47393
    #   kp_r = 20/6.33² = 0.49914              kd_r = 1/6.33² = 0.024957
    m = RotorMap(np.array([-1.0]), np.array([0.5]), np.array([6.33]))
    out = np.zeros((5, 1))
    m.command_to_rotor(np.array([0.25]), np.array([1.5]), np.array([-3.0]), np.array([20.0]), np.array([1.0]), out)
    assert out[:, 0] == pytest.approx([1.5825, -9.495, 3.0 / 6.33, 20.0 / 6.33**2, 1.0 / 6.33**2])
    # Reply: rotor q 1.5825, dq −9.495, tau 0.47393 → joint 0.25, 1.5, −3 (τ = s·r·τ_r).
    q, dq, tau = np.zeros(1), np.zeros(1), np.zeros(1)
    m.state_to_joint(out[0], out[1], out[2], q, dq, tau)
    assert (q[0], dq[0], tau[0]) == pytest.approx((0.25, 1.5, -3.0))


def test_rotor_map_matches_the_codec_for_a_plain_motor() -> None:
    m = RotorMap(np.ones(1), np.zeros(1), np.full(1, R))
    out = np.zeros((5, 1))
    m.command_to_rotor(
        np.array([1.0]), np.array([2.0]), np.array([6.33]), np.array([40.0689]), np.array([4.00689]), out
    )
    assert out[:, 0] == pytest.approx(go.joint_to_rotor(1.0, 2.0, 6.33, 40.0689, 4.00689))


_mount = st.tuples(st.sampled_from([1, -1]), st.floats(-1.0, 1.0), st.floats(1.0, 50.0))


@settings(max_examples=200, deadline=None)
@given(
    _mount,
    st.floats(-3.0, 3.0),
    st.floats(-30.0, 30.0),
    st.floats(-150.0, 150.0),
    st.floats(0.0, 500.0),
    st.floats(0.0, 50.0),
)
def test_command_round_trip_backend_to_motor(mount, q: float, dq: float, tau: float, kp: float, kd: float) -> None:
    """Backend mapping → codec bytes → the simulated motor's own (scalar) mapping: the motor sees the joint
    command within one quantum of each field, scaled to the joint side (positions ÷ r, torque × r, gains × r²)."""
    s, q0, r = mount
    rotor = np.zeros((5, 1))
    RotorMap(np.array([s], float), np.array([q0]), np.array([r])).command_to_rotor(
        np.array([q]), np.array([dq]), np.array([tau]), np.array([kp]), np.array([kd]), rotor
    )
    q_r, dq_r, tau_r, kp_r, kd_r = rotor[:, 0]
    encoded = go.encode_command(4, go.GoMode.FOC, q=q_r, dq=dq_r, tau=tau_r, kp=kp_r, kd=kd_r)
    assume(encoded.clamped == ())  # beyond the codec's bounds the backend's fitted limits clamp first
    motor = _Motor(MotorConfig(joint="j", id=4, direction=s, zero_offset=q0, gear_ratio=r), np.zeros(1, int), 0)
    got = motor.command_to_joint(go.decode_command(encoded.frame))
    f32 = 2**-23  # the SDK's float32 command fields
    for g, want, rotor_value, quantum, scale in (
        (got[0] - q0, q - q0, q_r, go.SDK_TWO_PI / 32768, 1 / r),
        (got[1], dq, dq_r, go.SDK_TWO_PI / 256, 1 / r),
        (got[2], tau, tau_r, 1 / 256, r),
        (got[3], kp, kp_r, go.K_SCALE / 32768, r * r),
        (got[4], kd, kd_r, go.K_SCALE / 32768, r * r),
    ):
        assert abs(g - want) <= (quantum + abs(rotor_value) * f32) * scale + 1e-12
        assert abs(g) <= abs(want) * (1 + f32) + 1e-12  # truncation toward zero never grows a magnitude
        assert g == 0.0 or math.copysign(1, g) == math.copysign(1, want)


@settings(max_examples=200, deadline=None)
@given(_mount, st.floats(-3.0, 3.0), st.floats(-30.0, 30.0), st.floats(-150.0, 150.0))
def test_reply_round_trip_motor_to_backend(mount, q: float, dq: float, tau: float) -> None:
    s, q0, r = mount
    motor = _Motor(MotorConfig(joint="j", id=2, direction=s, zero_offset=q0, gear_ratio=r), np.zeros(1, int), 0)
    q_r, dq_r, tau_r = motor.state_to_rotor(q, dq, tau)
    encoded = go.encode_reply(2, go.GoMode.FOC, tau=tau_r, dq=dq_r, q=q_r, temperature=30)
    assume(encoded.clamped == ())
    reply = go.decode_reply(encoded.frame)
    out = np.zeros((3, 1))
    RotorMap(np.array([s], float), np.array([q0]), np.array([r])).state_to_joint(
        np.array([reply.q]), np.array([reply.dq]), np.array([reply.tau]), out[0], out[1], out[2]
    )
    assert abs(out[0, 0] - q) <= go.SDK_TWO_PI / 32768 / r + 1e-12
    assert abs(out[1, 0] - dq) <= go.SDK_TWO_PI / 256 / r + 1e-12
    assert abs(out[2, 0] - tau) <= r / 256 + 1e-12


# -- byte-exact exchanges ------------------------------------------------------------------------------------


def test_reference_vector_on_the_wire(make_pair) -> None:
    # protocols.md §2: id 3, FOC, rotor q 1, dq 2, τ 0.5, kp 0.1, kd 0.02 → FE EE 13 80 00 51 00 5F 14 00 00 80 00 19
    # 00 EF 4C. A plain motor (s = +1, q₀ = 0, r = 6.33) gets those from the joint-side command q = 1/6.33,
    # dq = 2/6.33, τ = 0.5·6.33, kp = 0.1·6.33², kd = 0.02·6.33².
    joints = ("left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", KNEE)
    pair = make_pair([motors(*joints)])
    b = pair.backend
    b.configure()
    b.activate()
    cmd = JointCommand.zeros(b.joint_names)
    k = b.joint_names.index(KNEE)
    cmd.q[k], cmd.dq[k], cmd.tau[k], cmd.kp[k], cmd.kd[k] = 1 / R, 2 / R, 0.5 * R, 0.1 * R * R, 0.02 * R * R
    result = b.write(cmd)
    b.read()
    assert not result.clamped
    sent = [frame for _port, frame in pair.device.raw_rx if frame[2] & 0x0F == 3]
    assert sent[-1] == REFERENCE_COMMAND
    b.close()


def test_hand_worked_exchange_with_a_reversed_offset_motor(make_pair) -> None:
    # Motor id 7, mounted reversed (s = −1), rotor zero at q₀ = 0.5 rad, gear 6.33. Joint command q 0.25, dq 1.5,
    # τ −3, kp 20, kd 1 (rotor values in test_rotor_map_by_hand), through the SDK's float32 fields:
    #   2      mode  = 7 | FOC << 4                          = 0x17
    #   3–4    0.473934·256 = 121.33 → 121                   = 0x0079     → 79 00
    #   5–6    −9.495/6.2832·256 = −386.86 → −386 (to zero)  = 0xFE7E     → 7E FE
    #   7–10   1.5825/6.2832·32768 = 8253.02 → 8253          = 0x0000203D → 3D 20 00 00
    #   11–12  0.499140·1280 = 638.90 → 638                  = 0x027E     → 7E 02
    #   13–14  0.0249570·1280 = 31.94 → 31                   = 0x001F     → 1F 00
    #   15–16  CRC-16/KERMIT of bytes 0–14                   = 0xBBDC     → DC BB
    expected = bytes.fromhex("FE EE 17 79 00 7E FE 3D 20 00 00 7E 02 1F 00 DC BB")
    assert expected[15:] == crc16_kermit(expected[:15]).to_bytes(2, "little")
    ports = [[MotorConfig(joint=KNEE, id=7, direction=-1, zero_offset=0.5)]]
    pair = make_pair(ports)
    # The reply, by hand: FD EE | 0x17 | torque 0x0100 (1 N·m) | speed 0x0100 (6.2832 rad/s) | pos 0x00008000
    # (6.2832 rad) | 40 °C | MError 1 (overheat) | CRC. Joint side: τ = −6.33·1 = −6.33 N·m, dq = −6.2832/6.33,
    # q = 0.5 − 6.2832/6.33 = −0.49260 rad.
    body = bytes.fromhex("FD EE 17 00 01 00 01 00 80 00 00 28 01 00")
    reply = body + struct.pack("<H", crc16_kermit(body))
    b = pair.backend
    b.configure()
    b.activate()
    cmd = JointCommand.zeros(b.joint_names)
    cmd.q[0], cmd.dq[0], cmd.tau[0], cmd.kp[0], cmd.kd[0] = 0.25, 1.5, -3.0, 20.0, 1.0
    pair.device.tamper = lambda _port, command, frame: reply if command.mode == go.GoMode.FOC else frame
    b.write(cmd)
    state = b.read()
    assert pair.device.raw_rx[-1] == (0, expected)
    assert state.q[0] == pytest.approx(0.5 - 6.2832 / 6.33, abs=1e-12)
    assert state.dq[0] == pytest.approx(-6.2832 / 6.33, abs=1e-12)
    assert state.tau_est[0] == pytest.approx(-6.33, abs=1e-12)
    assert state.temperature[0] == 40.0
    assert state.motor_error[0] == go.GoMotorError.OVERHEAT
    assert state.joint_fault[0] == JointFault.MOTOR_ERROR
    # What the motor made of the frame, joint side: within a quantum of the command.
    last = pair.device.received.last
    assert last["q"][0] == pytest.approx(0.25, abs=go.SDK_TWO_PI / 32768 / R)
    assert last["kp"][0] == pytest.approx(638 / 1280 * R * R)
    b.close()


def test_inactive_reads_query_in_brake_and_activation_enables(make_pair) -> None:
    pair = make_pair([motors(KNEE, ELBOW)])
    b, dev = pair.backend, pair.device
    b.configure()
    b.read()
    modes = {frame[2] >> 4 for _p, frame in dev.raw_rx}
    assert modes == {go.GoMode.BRAKE}
    assert dev.received.count == 0 and not dev.received.enabled.any()
    b.activate()
    assert dev.received.enabled.all()
    assert dev.raw_rx[-1][1][2] >> 4 == go.GoMode.FOC
    b.close()
    # Deactivation: a damping command (kd 2 joint side → 2/6.33² rotor), then BRAKE to every motor.
    last_two = [frame for _p, frame in list(dev.raw_rx)[-4:]]
    assert [f[2] >> 4 for f in last_two] == [go.GoMode.FOC, go.GoMode.FOC, go.GoMode.BRAKE, go.GoMode.BRAKE]
    assert go.decode_command(last_two[0]).kd == pytest.approx(2.0 / R**2, abs=go.K_SCALE / 32768)
    assert not dev.received.enabled.any()


def test_no_frame_targets_a_position_beyond_the_limits(make_pair) -> None:
    # The knee's rotor zero sits at −0.5 rad, below its lower limit (−0.087): a zero rotor target would ask for a
    # joint angle out of range. Activation and deactivation target the measured position, clipped to the limits.
    pair = make_pair([[MotorConfig(joint=KNEE, id=0, zero_offset=-0.5), MotorConfig(joint=ELBOW, id=1)]])
    b = pair.backend
    b.configure()
    b.activate()
    b.read()
    b.close()
    lim = b.limits
    assert pair.device.received.count >= 2
    assert pair.device.received.within({"q": lim.lower}, {"q": lim.upper}) == []


def test_writes_faster_than_the_bus_coalesce_to_the_newest(make_pair) -> None:
    pair = make_pair([motors(KNEE)])
    b = pair.backend
    b.configure()
    b.activate()
    cmd = hold_command(b)
    count = pair.device.received.count
    for i in range(50):
        cmd.q[0] = 0.01 * i
        b.write(cmd)
    # A read waits for the cycle in flight only (it carries a command written since the last read); the one after
    # it gets the cycle with the newest command.
    b.read()
    b.read()
    assert pair.device.received.last["q"][0] == pytest.approx(0.49, abs=1e-4)
    assert b.health.writes == 50
    assert pair.device.received.count - count < 50  # the worker skipped the commands it had no time to send
    b.close()


# -- configure and activate errors ---------------------------------------------------------------------------


def test_a_missing_port_is_named_at_configure(tmp_path: Path) -> None:
    path = str(tmp_path / "ttyUSB7")
    opts = GoM8010Options(ports=(PortConfig(device=path, motors=tuple(motors(KNEE))),))
    backend = GoM8010Backend(JointLimits.from_robot_spec(ROBOT, (KNEE,)), opts)
    with pytest.raises(HardwareError, match=f"port {path} does not exist"):
        backend.configure()
    assert backend.lifecycle is Lifecycle.UNCONFIGURED
    backend.close()


def test_a_motor_that_does_not_answer_is_named_at_configure(make_pair) -> None:
    pair = make_pair([motors(KNEE, ELBOW)])
    # The backend is told of a third motor, id 9 on the same port, that is not on the bus.
    port = pair.device.paths[0]
    opts = GoM8010Options(
        ports=(PortConfig(device=port, motors=(*motors(KNEE, ELBOW), MotorConfig(joint=WRIST, id=9))),),
        reply_timeout_s=0.01,
    )
    backend = GoM8010Backend(JointLimits.from_robot_spec(ROBOT, (KNEE, ELBOW, WRIST)), opts)
    with pytest.raises(HardwareError, match=rf"right_wrist_roll_joint \(port {port}, id 9\): no reply in time"):
        backend.configure()
    assert not [t for t in threading.enumerate() if t.name.startswith("gom8010-port")]
    # The port was released: the pair's own backend can open it (exclusive) and configure.
    pair.backend.configure()
    pair.backend.close()


def test_a_motor_refusing_foc_fails_activation_and_everything_is_braked(make_pair) -> None:
    pair = make_pair([motors(KNEE, ELBOW)])
    b, dev = pair.backend, pair.device
    b.configure()
    # The elbow's motor (id 1) does not answer FOC commands.
    dev.tamper = lambda _port, command, frame: None if command.motor_id == 1 and command.mode == 1 else frame
    with pytest.raises(HardwareError, match=r"activation failed .*left_elbow_joint \(port .*, id 1\): no reply"):
        b.activate()
    assert b.lifecycle is Lifecycle.INACTIVE
    assert not dev.received.enabled.any()  # the knee, which did enter FOC, was sent back to BRAKE
    b.close()


def test_a_port_is_opened_exclusively(make_pair) -> None:
    pair = make_pair([motors(KNEE)])
    pair.backend.configure()
    other = GoM8010Backend(pair.backend.limits, pair.backend.options)
    with pytest.raises(HardwareError, match="cannot open port"):
        other.configure()
    other.close()
    pair.backend.close()


# -- faults ------------------------------------------------------------------------------------------------


def _active_pair(make_pair, *joints: str, **kwargs: object) -> SimPair:
    pair = make_pair([motors(*joints)], **kwargs)
    pair.backend.configure()
    pair.backend.activate()
    return pair


def test_dropped_replies_are_timeouts_and_recover(make_pair) -> None:
    pair = _active_pair(make_pair, KNEE, ELBOW, reply_timeout_s=0.005, timing=BackendTiming(read_timeout_s=0.02))
    b = pair.backend
    cmd = hold_command(b)
    pair.device.faults.drop_rate = 1.0
    b.write(cmd)
    state = read_until(b, lambda s: np.all(s.joint_fault == JointFault.TIMEOUT))
    assert not state.healthy
    assert b.health.timeouts >= 2
    assert b.port_stats()[0].timeouts >= 1
    pair.device.faults.drop_rate = 0.0
    read_until(b, lambda s: s.healthy)
    assert pair.device.received.within(
        {"q": b.limits.lower, "kp": np.zeros(2)}, {"q": b.limits.upper, "kp": b.limits.kp_max}
    ) == []  # fmt: skip
    b.close()


def test_corrupted_crc_is_counted_and_recovers(make_pair) -> None:
    pair = _active_pair(make_pair, KNEE, ELBOW)
    b = pair.backend
    pair.device.faults.corrupt_crc_rate = 1.0
    state = read_until(b, lambda s: np.all(s.joint_fault == JointFault.CRC))
    assert not state.healthy and b.health.crc_errors >= 2
    assert b.port_stats()[0].crc_errors == b.health.crc_errors
    pair.device.faults.corrupt_crc_rate = 0.0
    read_until(b, lambda s: s.healthy)
    b.close()


@pytest.mark.parametrize(
    ("tamper", "why"),
    [
        (lambda frame: frame[:10], "a reply cut short"),
        (lambda frame: b"\xfd\xef" + frame[2:], "a wrong header"),
        (lambda frame: b"\x55\xaa\x00" + frame[:12], "junk, then a partial reply"),
    ],
)
def test_malformed_replies(make_pair, tamper: Callable[[bytes], bytes], why: str) -> None:
    pair = _active_pair(make_pair, KNEE, ELBOW, reply_timeout_s=0.005)
    b = pair.backend
    # Only the knee's motor (id 0) is affected; the elbow stays healthy.
    pair.device.tamper = lambda _port, command, frame: tamper(frame) if command.motor_id == 0 else frame
    state = read_until(b, lambda s: s.joint_fault[0] == JointFault.MALFORMED)
    assert state.joint_fault[1] == JointFault.OK, why
    assert b.health.malformed_frames >= 1
    pair.device.tamper = None
    read_until(b, lambda s: s.healthy)
    b.close()


def test_junk_before_a_valid_reply_is_counted_but_the_reply_is_used(make_pair) -> None:
    pair = _active_pair(make_pair, KNEE)
    b = pair.backend
    b.read()  # consumes the activation cycle's replies; the next read asks the motors again
    pair.device.tamper = lambda _port, _command, frame: b"\x00\x13" + frame
    before = b.health.malformed_frames
    state = b.read()
    assert state.healthy
    assert b.health.malformed_frames == before + 1
    b.close()


def test_frozen_replies_turn_stale(make_pair) -> None:
    timing = BackendTiming(read_timeout_s=0.05, stale_after_s=0.05)
    pair = _active_pair(make_pair, KNEE, ELBOW, timing=timing)
    b = pair.backend
    b.write(hold_command(b))
    read_until(b, lambda s: s.healthy)
    pair.device.faults.stale = True
    t0 = time.monotonic()
    state = read_until(b, lambda s: np.all(s.joint_fault == JointFault.STALE))
    # The readings stopped changing at t0; STALE once 8 identical replies came and stale_after_s passed.
    assert time.monotonic() - t0 < timing.stale_after_s + 0.5
    assert not state.healthy and b.health.stale_reads >= 1
    pair.device.faults.stale = False
    read_until(b, lambda s: s.healthy)
    b.close()


def test_a_stuck_encoder_is_reported_as_the_motor_sends_it(make_pair) -> None:
    # A frozen encoder with a live current sensor: the bus cannot tell it from a still joint, so the backend reports
    # the frozen position (the deploy safety layer sees the tracking error); the frozen-reply check stays quiet.
    pair = _active_pair(make_pair, KNEE, ELBOW)
    b = pair.backend
    cmd = hold_command(b, kp=40.0, kd=2.0)
    pair.device.faults.stuck_joints = (ELBOW,)
    b.write(cmd)
    pair.advance(0.002)
    frozen = b.read().q[1]
    cmd.q[1] += 0.3
    for _ in range(40):  # 80 ms, beyond stale_after_s: the plant's elbow moves, its reading does not
        b.write(cmd)
        pair.advance(0.002)
        state = b.read()
    assert pair.plant.q[1] - frozen > 0.1
    assert state.q[1] == frozen
    assert state.healthy
    b.close()


def test_identical_replies_in_brake_are_not_frozen(make_pair) -> None:
    pair = make_pair([motors(KNEE)], noise_lsb=0.0, timing=BackendTiming(read_timeout_s=0.05, stale_after_s=0.02))
    b = pair.backend
    b.configure()  # inactive: BRAKE queries; a passive motor at rest repeats itself, and that is fine
    first = b.read().joint_stamp[0]
    time.sleep(0.03)
    state = b.read()
    assert state.healthy and state.joint_stamp[0] > first
    b.close()


def test_motor_error_and_temperature(make_pair) -> None:
    pair = _active_pair(make_pair, KNEE, ELBOW)
    b, dev = pair.backend, pair.device
    state = b.read()
    assert state.temperature.tolist() == [35.0, 35.0]
    dev.faults.motor_error_joints = (ELBOW,)
    state = read_until(b, lambda s: s.motor_error[1] != 0)
    assert state.motor_error.tolist() == [0, go.GoMotorError.OVERCURRENT]
    assert state.joint_fault.tolist() == [JointFault.OK, JointFault.MOTOR_ERROR]
    dev.faults.motor_error_joints = ()
    dev.temperature_c = 95
    state = read_until(b, lambda s: s.joint_fault[0] == JointFault.OVER_TEMPERATURE)
    assert state.motor_error.tolist() == [0, 0]
    b.close()


def test_unplugged_adapter_is_disconnected_then_reopened(make_pair) -> None:
    pair = make_pair([motors(KNEE), motors(ELBOW)], reopen_interval_s=0.05)
    b, dev = pair.backend, pair.device
    b.configure()
    b.activate()
    cmd = hold_command(b)
    dev.unplug(1)
    b.write(cmd)
    state = read_until(b, lambda s: s.joint_fault[1] == JointFault.DISCONNECTED)
    assert state.joint_fault[0] == JointFault.OK  # the other port carries on
    assert not b.port_stats()[1].connected
    dev.replug(1)
    read_until(b, lambda s: s.healthy)
    stats = b.port_stats()[1]
    assert stats.connected and stats.reconnects == 1
    b.close()


def test_echoed_commands_are_skipped(make_pair) -> None:
    pair = _active_pair(make_pair, KNEE, ELBOW, echo_tx=True)
    b = pair.backend
    b.write(hold_command(b))
    state = b.read()
    assert state.healthy
    stats = b.port_stats()[0]
    assert stats.echoes_skipped >= 2 and stats.malformed_frames == 0
    b.close()


def test_an_echo_without_a_reply_is_a_timeout_not_a_reply(make_pair) -> None:
    pair = _active_pair(make_pair, KNEE, echo_tx=True, reply_timeout_s=0.005)
    b = pair.backend
    pair.device.faults.drop_rate = 1.0
    state = read_until(b, lambda s: s.joint_fault[0] == JointFault.TIMEOUT)
    stats = b.port_stats()[0]
    assert stats.echoes_skipped >= 1 and stats.malformed_frames == 0 and stats.crc_errors == 0
    assert not state.healthy
    b.close()


def test_a_late_reply_from_another_motor_is_not_taken(make_pair) -> None:
    # Every reply comes 8 ms late with a 5 ms reply timeout: each one arrives while the backend waits for another
    # motor, which must not take it for its own. The joints sit at distinct angles, so a mix-up would show.
    joints = (KNEE, ELBOW, WRIST, "left_shoulder_pitch_joint")
    pair = _active_pair(make_pair, *joints, reply_timeout_s=0.005)
    b, plant = pair.backend, pair.plant
    plant.q[:] = [0.4, 0.8, 1.2, -0.6]
    b.read()  # the activation cycle's replies
    pair.device.faults.delay_s = 0.008
    timeouts = 0
    for _ in range(4):
        state = b.read()
        ok = state.joint_fault == JointFault.OK
        # A reply that made it in time (a scheduling hiccup can stretch the wait) is the motor's own.
        np.testing.assert_allclose(state.q[ok], plant.q[ok], atol=1e-3)
        timeouts += int(np.count_nonzero(state.joint_fault == JointFault.TIMEOUT))
    assert timeouts >= 8
    assert b.port_stats()[0].stray_replies >= 1
    b.close()


def test_codec_clamps_are_counted(make_pair) -> None:
    # The fitted limits keep every command inside the codec's bounds; hand the protocol hook a command beyond
    # them directly (as a bug upstream would) and the codec's clamp report is counted.
    pair = _active_pair(make_pair, KNEE)
    b = pair.backend
    cmd = JointCommand.zeros(b.joint_names)
    cmd.kp[0] = 2000.0  # 2000/6.33² = 49.9 > 25.599 rotor
    before = b.health.clamped_commands
    b._write(cmd)
    b.read()
    assert b.port_stats()[0].codec_clamps == 1
    assert b.health.clamped_commands == before + 1
    assert pair.device.received.last["kp"][0] == pytest.approx(32766 / 1280 * R * R)
    b.close()


# -- parallel ports ------------------------------------------------------------------------------------------


def test_ports_run_their_exchanges_concurrently(make_pair) -> None:
    # Two ports of 4 motors whose replies each take 3 ms (faults.delay_s): one cycle costs ≥ 12 ms per port, so run
    # one port after the other it would take ≥ 24 ms. Assert only the structure: the two ports' cycles overlap in
    # time, and the pair is done well before the sum of the two.
    first = ("left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", KNEE)
    second = ("left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", ELBOW)
    pair = make_pair([motors(*first), motors(*second)], timing=BackendTiming(read_timeout_s=0.2))
    b = pair.backend
    b.configure()
    b.activate()
    pair.device.faults.delay_s = 0.003
    for _ in range(5):
        b.read()
        (s0, e0), (s1, e1) = b.last_cycle_window(0), b.last_cycle_window(1)
        assert s0 < e1 and s1 < e0, "the two ports' cycles did not overlap"
        assert max(e0, e1) - min(s0, s1) < 0.8 * ((e0 - s0) + (e1 - s1))
    b.close()
