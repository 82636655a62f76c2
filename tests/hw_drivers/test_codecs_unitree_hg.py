"""LowCmd_/LowState_ codecs: byte-exact against the reference struct formats, CRC fill/check, slots, error paths."""

from __future__ import annotations

import struct
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers.codecs.crc import crc32_unitree
from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault, NonFiniteInput
from g1stack.hw_drivers.codecs.unitree_hg import (
    LOWCMD_CRC_OFFSET,
    LOWCMD_DTYPE,
    LOWCMD_SIZE,
    LOWSTATE_CRC_OFFSET,
    LOWSTATE_DTYPE,
    LOWSTATE_SIZE,
    NUM_MOTOR_SLOTS,
    LowCmdCodec,
    LowState,
    LowStateCodec,
)

# The reference formats, verbatim from shared/reference/g1_interface.md.
LOWCMD_FORMAT = "<2B2x" + "B3x5fI" * 35 + "5I"
LOWSTATE_FORMAT = "<2I2B2xI" + "13fh2x" + "B3x4f2hf7I" * 35 + "40B5I"
N = NUM_MOTOR_SLOTS


def f32(rng: np.random.Generator, *shape: int) -> np.ndarray:
    """Random float32-representable values (so float64 → float32 → float64 is exact)."""
    return rng.uniform(-50, 50, shape).astype(np.float32).astype(np.float64)


def u32(data: bytes | memoryview, offset: int) -> int:
    return struct.unpack_from("<I", data, offset)[0]


# -- layout -------------------------------------------------------------------------------------------------------


def test_sizes_match_the_reference_formats() -> None:
    assert LOWCMD_DTYPE.itemsize == struct.calcsize(LOWCMD_FORMAT) == LOWCMD_SIZE == 1004
    assert LOWSTATE_DTYPE.itemsize == struct.calcsize(LOWSTATE_FORMAT) == LOWSTATE_SIZE == 2092
    assert LOWCMD_CRC_OFFSET == 250 * 4
    assert LOWSTATE_CRC_OFFSET == 522 * 4


def test_all_zero_messages_carry_the_reference_crcs() -> None:
    z = np.zeros(N)
    frame = LowCmdCodec().encode(z, z, z, z, z, mode=0, mode_pr=0, mode_machine=0)
    assert bytes(frame[:1000]) == bytes(1000)
    assert u32(frame, 1000) == 0xFE172F9F
    frame = LowStateCodec().encode(LowState.zeros())
    assert bytes(frame[:2088]) == bytes(2088)
    assert u32(frame, 2088) == 0xD64BB04A


# -- LowCmd_ ------------------------------------------------------------------------------------------------------


def test_lowcmd_encode_is_byte_exact_against_struct() -> None:
    rng = np.random.default_rng(1)
    q, dq, tau, kp, kd = (f32(rng, N) for _ in range(5))
    mode = rng.integers(0, 2, N)
    frame = bytes(LowCmdCodec().encode(q, dq, tau, kp, kd, mode=mode, mode_pr=1, mode_machine=5))
    flat: list[float | int] = [1, 5]
    for i in range(N):
        flat += [int(mode[i]), q[i], dq[i], tau[i], kp[i], kd[i], 0]
    flat += [0, 0, 0, 0]
    body = struct.pack(LOWCMD_FORMAT[:-2] + "4I", *flat)  # everything but the crc word
    assert frame[:1000] == body
    assert u32(frame, 1000) == crc32_unitree(body)


def test_lowcmd_hand_placed_bytes() -> None:
    # Slot 2 only: MotorCmd_ i sits at 4 + 28·i = 60; mode byte there, q (f32) at 64, kd at 80; kp 1.0 = 0x3F800000.
    codec = LowCmdCodec(slots=[2])
    frame = codec.encode([0.5], [0.0], [0.0], [1.0], [2.0], mode=1, mode_pr=0, mode_machine=5)
    assert frame[1] == 5
    assert frame[60] == 1
    assert bytes(frame[64:68]) == struct.pack("<f", 0.5)
    assert bytes(frame[76:80]) == b"\x00\x00\x80\x3f"
    assert bytes(frame[80:84]) == struct.pack("<f", 2.0)
    assert frame[4 + 28 * 3] == 0  # the next slot untouched: disabled


def test_lowcmd_roundtrip_through_decode() -> None:
    rng = np.random.default_rng(2)
    arrays = [f32(rng, N) for _ in range(5)]
    codec = LowCmdCodec()
    frame = bytes(codec.encode(*arrays, mode=1, mode_pr=0, mode_machine=6))
    cmd = LowCmdCodec().decode(frame)
    assert (cmd.mode_pr, cmd.mode_machine) == (0, 6)
    assert np.all(cmd.mode == 1)
    for got, want in zip((cmd.q, cmd.dq, cmd.tau, cmd.kp, cmd.kd), arrays, strict=True):
        np.testing.assert_array_equal(got, want)


def test_lowcmd_slots_follow_the_robot_spec() -> None:
    spec = g1_robot_spec("g1_29dof_waist_locked")  # 27 joints; slots 13, 14 (waist roll/pitch) absent
    codec = LowCmdCodec.for_robot(spec)
    n = spec.num_joints
    q = np.arange(1, n + 1, dtype=np.float64)
    frame = codec.encode(q, 0.0, 0.0, spec.kp, spec.kd, mode=1, mode_machine=spec.mode_machine)
    full = LowCmdCodec().decode(bytes(frame))
    np.testing.assert_array_equal(full.q[spec.sdk_indices], q)
    assert full.q[13] == full.q[14] == 0.0
    assert full.mode[13] == full.mode[14] == 0
    assert full.mode[spec.joint("waist_yaw_joint").sdk_index] == 1
    np.testing.assert_allclose(full.kp[spec.sdk_indices], spec.kp, rtol=1e-6)  # float32 on the wire
    assert np.all(full.q[29:] == 0)
    back = LowCmdCodec.for_robot(spec).decode(bytes(frame))  # and gathered back into joint order
    np.testing.assert_array_equal(back.q, q)
    assert back.mode_machine == spec.mode_machine


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e39])  # 1e39 overflows float32 to inf
@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_lowcmd_refuses_non_finite_and_poisons_the_crc(bad: float) -> None:
    codec = LowCmdCodec()
    z = np.zeros(N)
    kd = z.copy()
    kd[7] = bad
    with pytest.raises(NonFiniteInput) as info:
        codec.encode(z, z, z, z, kd, mode_machine=5)
    assert info.value.fields == ("kd[7]",)
    with pytest.raises(FrameError) as crc_error:  # were the buffer sent anyway, the firmware would drop it
        LowCmdCodec().decode(bytes(codec.frame))
    assert crc_error.value.reason is FrameFault.CRC


def test_lowcmd_non_finite_names_use_the_callers_index() -> None:
    spec = g1_robot_spec()
    codec = LowCmdCodec.for_robot(spec)
    q = np.zeros(spec.num_joints)
    q[spec.joint_index("left_knee_joint")] = np.nan
    with pytest.raises(NonFiniteInput, match=r"q\[3\]"):
        codec.encode(q, 0.0, 0.0, 0.0, 0.0, mode_machine=5)


def test_lowcmd_wrong_shape_poisons_the_crc() -> None:
    codec = LowCmdCodec()
    z = np.zeros(N)
    good = bytes(codec.encode(z, z, z, z, z, mode_machine=5))
    LowCmdCodec().decode(good)
    with pytest.raises(ValueError, match="broadcast"):
        codec.encode(z, z, np.zeros(3), z, z, mode_machine=5)
    with pytest.raises(FrameError):
        LowCmdCodec().decode(bytes(codec.frame))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode_machine": 256}, "mode_machine"),
        ({"mode_machine": 5, "mode_pr": -1}, "mode_pr"),
        ({"mode_machine": 5, "mode": 300}, "mode"),
        ({"mode_machine": 5, "mode": np.full(N, 256)}, "mode"),
        ({"mode_machine": 5, "mode": np.full(N, 1.0)}, "mode"),
    ],
)
def test_lowcmd_refuses_out_of_range_modes(kwargs: dict, match: str) -> None:
    z = np.zeros(N)
    with pytest.raises(ValueError, match=match):
        LowCmdCodec().encode(z, z, z, z, z, **kwargs)


@pytest.mark.parametrize("slots", [[0, 0], [35], [-1], [[1, 2]], [0.5]])
def test_bad_slots_are_refused(slots: list) -> None:
    with pytest.raises(ValueError, match="slots"):
        LowCmdCodec(slots=slots)


def test_lowcmd_encode_reuses_its_buffer() -> None:
    codec = LowCmdCodec.for_robot(g1_robot_spec())
    q = np.zeros(29)
    first = codec.encode(q, q, q, q, q, mode_machine=5)
    for _ in range(50):  # warm up
        codec.encode(q, q, q, q, q, mode_machine=5)
    tracemalloc.start()
    try:
        for _ in range(200):
            again = codec.encode(q, q, q, q, q, mode_machine=5)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert again is first  # the same read-only view every call
    assert first.readonly
    # Only the CRC's two 1 kB temporaries live at once; nothing proportional to the iteration count.
    assert peak < 8 * 1024


# -- LowState_ ----------------------------------------------------------------------------------------------------


def random_lowstate_fields(rng: np.random.Generator) -> dict:
    return {
        "version": rng.integers(0, 2**32, 2),
        "mode_pr": 0,
        "mode_machine": 5,
        "tick": int(rng.integers(0, 2**32)),
        "imu": f32(rng, 13),
        "imu_temperature": int(rng.integers(-40, 100)),
        "mode": rng.integers(0, 256, N),
        "motor_f": f32(rng, N, 4),
        "temperature": rng.integers(-300, 300, (N, 2)),
        "vol": f32(rng, N),
        "sensor": rng.integers(0, 2**32, (N, 2)),
        "motorstate": rng.integers(0, 2**32, N),
        "remote": rng.integers(0, 256, 40),
    }


def pack_lowstate_with_struct(v: dict) -> bytes:
    flat: list[float | int] = [*v["version"], v["mode_pr"], v["mode_machine"], v["tick"]]
    flat += [*v["imu"], v["imu_temperature"]]
    for i in range(N):
        flat += [v["mode"][i], *v["motor_f"][i], *v["temperature"][i], v["vol"][i], *v["sensor"][i]]
        flat += [v["motorstate"][i], 0, 0, 0, 0]
    flat += [*v["remote"], 0, 0, 0, 0]
    body = struct.pack(LOWSTATE_FORMAT[:-2] + "4I", *(int(x) if isinstance(x, np.integer) else x for x in flat))
    return body + struct.pack("<I", crc32_unitree(body))


def test_lowstate_decode_is_byte_exact_against_struct() -> None:
    v = random_lowstate_fields(np.random.default_rng(3))
    s = LowStateCodec().decode(pack_lowstate_with_struct(v))
    np.testing.assert_array_equal(s.version, v["version"])
    assert (s.mode_pr, s.mode_machine, s.tick, s.imu_temperature) == (0, 5, v["tick"], v["imu_temperature"])
    np.testing.assert_array_equal(s.quaternion, v["imu"][0:4])
    np.testing.assert_array_equal(s.gyroscope, v["imu"][4:7])
    np.testing.assert_array_equal(s.accelerometer, v["imu"][7:10])
    np.testing.assert_array_equal(s.rpy, v["imu"][10:13])
    np.testing.assert_array_equal(s.motor_mode, v["mode"])
    for col, arr in enumerate((s.q, s.dq, s.ddq, s.tau_est)):
        np.testing.assert_array_equal(arr, v["motor_f"][:, col])
    np.testing.assert_array_equal(s.temperature, v["temperature"])
    np.testing.assert_array_equal(s.vol, v["vol"])
    np.testing.assert_array_equal(s.motorstate, v["motorstate"])
    np.testing.assert_array_equal(s.wireless_remote, v["remote"])


def test_lowstate_encode_is_byte_exact_against_struct() -> None:
    v = random_lowstate_fields(np.random.default_rng(4))
    v["sensor"][:] = 0  # not carried by LowState (zero on encode)
    state = LowState.zeros()
    state.version[:] = v["version"]
    state.mode_pr, state.mode_machine, state.tick = v["mode_pr"], v["mode_machine"], v["tick"]
    state.quaternion[:], state.gyroscope[:] = v["imu"][0:4], v["imu"][4:7]
    state.accelerometer[:], state.rpy[:] = v["imu"][7:10], v["imu"][10:13]
    state.imu_temperature = v["imu_temperature"]
    state.motor_mode[:] = v["mode"]
    state.q[:], state.dq[:], state.ddq[:], state.tau_est[:] = v["motor_f"].T
    state.temperature[:], state.vol[:], state.motorstate[:] = v["temperature"], v["vol"], v["motorstate"]
    state.wireless_remote[:] = v["remote"]
    assert bytes(LowStateCodec().encode(state)) == pack_lowstate_with_struct(v)


def test_lowstate_hand_placed_offsets() -> None:
    # tick at 12; IMU at 16 (quaternion w first); motor i at 72 + 56·i (q at +4, motorstate at +36); remote at 2032.
    state = LowState.zeros()
    state.tick = 0x01020304
    state.quaternion[0] = 1.0
    state.q[1] = -2.0
    state.motorstate[1] = 0xDEADBEEF
    state.wireless_remote[0] = 0x55
    frame = LowStateCodec().encode(state)
    assert bytes(frame[12:16]) == b"\x04\x03\x02\x01"
    assert bytes(frame[16:20]) == b"\x00\x00\x80\x3f"
    assert bytes(frame[72 + 56 + 4 : 72 + 56 + 8]) == b"\x00\x00\x00\xc0"
    assert u32(frame, 72 + 56 + 36) == 0xDEADBEEF
    assert frame[2032] == 0x55


@pytest.mark.parametrize("variant", ["g1_29dof", "g1_29dof_waist_locked"])  # slots 0…28 (a slice) / with a gap
def test_lowstate_decode_maps_slots_to_joint_order(variant: str) -> None:
    spec = g1_robot_spec(variant)
    v = random_lowstate_fields(np.random.default_rng(5))
    s = LowStateCodec.for_robot(spec).decode(pack_lowstate_with_struct(v))
    assert s.q.shape == (spec.num_joints,)
    assert s.temperature.shape == (spec.num_joints, 2)
    np.testing.assert_array_equal(s.temperature, v["temperature"][spec.sdk_indices])
    np.testing.assert_array_equal(s.q, v["motor_f"][spec.sdk_indices, 0])
    np.testing.assert_array_equal(s.motorstate, v["motorstate"][spec.sdk_indices])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.floats(-1e6, 1e6, width=32), min_size=29, max_size=29))
def test_lowstate_roundtrip_in_joint_order(tick: int, q: list[float]) -> None:
    spec = g1_robot_spec()
    state = LowState.zeros(29)
    state.tick, state.mode_machine = tick, 5
    state.q[:] = q
    decoded = LowStateCodec.for_robot(spec).decode(bytes(LowStateCodec.for_robot(spec).encode(state)))
    assert decoded.tick == tick
    np.testing.assert_array_equal(decoded.q, state.q)


def test_lowstate_passes_nan_through() -> None:
    state = LowState.zeros()
    state.q[4] = np.nan
    assert np.isnan(LowStateCodec().decode(bytes(LowStateCodec().encode(state))).q[4])


def test_lowstate_decode_reuses_its_output() -> None:
    codec = LowStateCodec()
    frame = bytes(LowStateCodec().encode(LowState.zeros()))
    first = codec.decode(frame)
    kept = first.copy()
    first.q[0] = 9.0
    assert codec.decode(frame) is first
    assert first.q[0] == 0.0
    kept.q[1] = 1.0
    assert first.q[1] == 0.0


@pytest.mark.parametrize("size", [0, 2088, 2091, 2093])
def test_lowstate_wrong_length(size: int) -> None:
    with pytest.raises(FrameError) as info:
        LowStateCodec().decode(bytes(size))
    assert info.value.reason is FrameFault.LENGTH
    assert "2092" in str(info.value)


@pytest.mark.parametrize("position", [0, 100, 2087, 2088, 2091])
def test_lowstate_any_flipped_bit_fails_the_crc(position: int) -> None:
    frame = bytearray(LowStateCodec().encode(LowState.zeros()))
    frame[position] ^= 0x10
    with pytest.raises(FrameError) as info:
        LowStateCodec().decode(frame)
    assert info.value.reason is FrameFault.CRC
    assert info.value.protocol == "LowState_"


def test_crc_check_can_be_turned_off_for_peers_without_one() -> None:
    frame = bytearray(LowStateCodec().encode(LowState.zeros()))
    frame[2088:] = bytes(4)
    assert LowStateCodec(check_crc=False).decode(frame).tick == 0


def test_lowcmd_wrong_length() -> None:
    with pytest.raises(FrameError) as info:
        LowCmdCodec().decode(bytes(1000))
    assert info.value.reason is FrameFault.LENGTH
