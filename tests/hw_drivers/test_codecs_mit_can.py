"""MIT mini-cheetah CAN frames and the motor range tables: vectors, hand-worked bytes, round trips, errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from g1stack.hw_drivers.codecs import mit_can as mit
from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault, NonFiniteInput

CLASSIC = mit.motor_ranges("mit-classic")
FIELDS = ("p", "v", "kp", "kd", "t")


def within(r: mit.MotorRanges, names: tuple[str, ...], fractions: tuple[float, ...]) -> list[float]:
    """For each field, the point at ``fraction`` of the way from its min to its max (clipped against rounding)."""
    out = []
    for f, x in zip(names, fractions, strict=True):
        lo, hi = getattr(r, f"{f}_min"), getattr(r, f"{f}_max")
        out.append(min(max(lo + x * (hi - lo), lo), hi))
    return out


def test_zero_command_vector() -> None:
    # protocols.md §3.1 (verified): classic ranges, all zero → 7F FF 7F F0 00 00 07 FF.
    # p: 12.5·65535/25 = 32767.5 → 32767 = 0x7FFF (rounding would give 0x8000); v: 65·4095/130 = 2047.5 → 0x7FF;
    # kp = kd = 0; t: 18·4095/36 = 2047.5 → 0x7FF. Bytes: 7F FF | 7F | F·0 | 00 | 00 | 0·7 | FF.
    encoded = mit.encode_command(CLASSIC, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert encoded.frame == bytes.fromhex("7F FF 7F F0 00 00 07 FF")
    assert encoded.clamped == ()


def test_hand_worked_extremes() -> None:
    # p max → 0xFFFF; v min → 0x000; kp max → 0xFFF; kd min → 0x000; t 0 → 0x7FF.
    # byte 2 = v >> 4 = 00; byte 3 = (v & F) << 4 | kp >> 8 = 0F; byte 4 = FF; byte 5 = 00; byte 6 = 0 | 7 = 07.
    encoded = mit.encode_command(CLASSIC, 12.5, -65.0, 500.0, 0.0, 0.0)
    assert encoded.frame == bytes.fromhex("FF FF 00 0F FF 00 07 FF")


def test_hand_worked_nibbles() -> None:
    # v = 0x123 of 4095 → v = 0x123·130/4095 − 65; kp = 0x456, kd = 0x789, t = 0xABC, p = 0x1234, decoded
    # and re-encoded: bytes 12 34 | 12 | 3·4 = 34 | 56 | 78 | 9·A = 9A | BC.
    frame = bytes.fromhex("12 34 12 34 56 78 9A BC")
    cmd = mit.decode_command(CLASSIC, frame)
    assert cmd.v == pytest.approx(0x123 * 130 / 4095 - 65)
    assert cmd.kd == pytest.approx(0x789 * 5 / 4095)
    # Re-encoding exact decoded values can land one code low (truncation of x.999…); nudge up by a tenth of a code.
    nudged = [getattr(cmd, f) + 0.1 * CLASSIC.quantum(f) for f in FIELDS]
    assert mit.encode_command(CLASSIC, *nudged).frame == frame


def test_truncation_matches_the_firmware() -> None:
    # float_to_uint truncates: a value just below a code boundary stays on the lower code.
    assert mit.float_to_uint(0.0, -12.5, 12.5, 16) == 32767
    assert mit.float_to_uint(-12.5 + 2.9999 * 25 / 65535, -12.5, 12.5, 16) == 2
    assert mit.float_to_uint(13.0, -12.5, 12.5, 16) > 0xFFFF  # it does not clamp: encode_command does


def test_clamping_is_reported() -> None:
    encoded = mit.encode_command(CLASSIC, 100.0, -100.0, 600.0, -1.0, 18.0)
    assert encoded.clamped == ("p", "v", "kp", "kd")
    assert encoded.frame == mit.encode_command(CLASSIC, 12.5, -65.0, 500.0, 0.0, 18.0).frame


@pytest.mark.parametrize("index", range(5))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_is_refused(index: int, bad: float) -> None:
    values = [0.0] * 5
    values[index] = bad
    with pytest.raises(NonFiniteInput) as info:
        mit.encode_command(CLASSIC, *values)
    assert info.value.fields == (FIELDS[index],)


def test_special_frames() -> None:
    assert bytes.fromhex("FF FF FF FF FF FF FF FC") == mit.MitSpecial.ENTER_MOTOR_MODE
    assert bytes.fromhex("FF FF FF FF FF FF FF FD") == mit.MitSpecial.EXIT_MOTOR_MODE
    assert bytes.fromhex("FF FF FF FF FF FF FF FE") == mit.MitSpecial.SET_ZERO
    assert mit.special_command(bytearray(b"\xff" * 7 + b"\xfe")) is mit.MitSpecial.SET_ZERO
    assert mit.special_command(bytes.fromhex("7F FF 7F F0 00 00 07 FF")) is None


def test_saturated_command_never_collides_with_a_special_frame() -> None:
    # All of p, v, kp, kd at max and t at code 0xFFE would put FF FF FF FF FF FF FF FE ("set zero") on the bus.
    r = CLASSIC
    t_at_ffe = mit.uint_to_float(0xFFE, r.t_min, r.t_max, 12) + 0.5 * r.quantum("t")
    encoded = mit.encode_command(r, r.p_max, r.v_max, r.kp_max, r.kd_max, t_at_ffe)
    assert mit.special_command(encoded.frame) is None
    assert encoded.frame == bytes.fromhex("FF FF FF FF FF FF FF FA")
    assert encoded.clamped == ("t",)
    # t at its own maximum (code 0xFFF) is no special frame and is left alone.
    top = mit.encode_command(r, r.p_max, r.v_max, r.kp_max, r.kd_max, r.t_max)
    assert top.frame == b"\xff" * 8
    assert top.clamped == ()


@given(
    st.sampled_from(sorted(mit.MOTOR_RANGES)),
    st.tuples(*[st.floats(0.0, 1.0)] * 5),
)
def test_roundtrip_within_one_quantum_for_every_model(name: str, fractions: tuple[float, ...]) -> None:
    r = mit.motor_ranges(name)
    values = within(r, FIELDS, fractions)
    encoded = mit.encode_command(r, *values)
    assert encoded.clamped in ((), ("t",))  # in range: only the special-frame corner may move t
    cmd = mit.decode_command(r, encoded.frame)
    for f, want in zip(FIELDS, values, strict=True):
        if f == "t" and encoded.clamped == ("t",):
            continue  # the special-frame corner moved t by up to 5 codes on purpose
        got, q = getattr(cmd, f), r.quantum(f)
        assert want - q * (1 + 1e-9) <= got <= want + q * 1e-9, (f, got, want, q)


@given(st.sampled_from(sorted(mit.MOTOR_RANGES)), st.integers(0, 15), st.tuples(*[st.floats(0.0, 1.0)] * 3))
def test_reply_roundtrip(name: str, motor_id: int, fractions: tuple[float, ...]) -> None:
    r = mit.motor_ranges(name)
    values = within(r, ("p", "v", "t"), fractions)
    reply = mit.decode_reply(r, mit.encode_reply(r, motor_id, *values, error=1 if r.err_in_id_byte else 0).frame)
    assert reply.motor_id == motor_id
    assert reply.error == (1 if r.err_in_id_byte else None)
    for f, want in zip(("p", "v", "t"), values, strict=True):
        assert abs(getattr(reply, f) - want) <= r.quantum(f) * (1 + 1e-9)


def test_reply_hand_worked() -> None:
    # id 5 | p 0x8000 | v 0x800 | t 0x800 → 05 80 00 80 08 00; p = 32768·25/65535 − 12.5 = 0.0001907…
    reply = mit.decode_reply(CLASSIC, bytes.fromhex("05 80 00 80 08 00"))
    assert reply.motor_id == 5
    assert reply.error is None
    assert reply.extra == b""
    assert reply.p == pytest.approx(32768 * 25 / 65535 - 12.5)
    assert reply.v == pytest.approx(2048 * 130 / 4095 - 65)
    assert reply.t == pytest.approx(2048 * 36 / 4095 - 18)


def test_damiao_reply_splits_error_and_id() -> None:
    frame = bytes.fromhex("15 80 00 80 08 00 1E 20")  # ERR 1 (enabled) << 4 | ID 5, then T_MOS, T_rotor
    dm = mit.decode_reply(mit.motor_ranges("dm4310"), frame)
    assert (dm.motor_id, dm.error, dm.extra) == (5, 1, b"\x1e\x20")
    ak = mit.decode_reply(mit.motor_ranges("ak10-9-v1.1"), frame)
    assert (ak.motor_id, ak.error) == (0x15, None)


@pytest.mark.parametrize("size", [0, 5, 9])
def test_reply_wrong_length(size: int) -> None:
    with pytest.raises(FrameError) as info:
        mit.decode_reply(CLASSIC, bytes(size))
    assert info.value.reason is FrameFault.LENGTH


@pytest.mark.parametrize("size", [6, 7, 9])
def test_command_wrong_length(size: int) -> None:
    with pytest.raises(FrameError, match="length"):
        mit.decode_command(CLASSIC, bytes(size))


def test_reply_encoder_validates_id_and_extra() -> None:
    with pytest.raises(ValueError, match="reply id"):
        mit.encode_reply(mit.motor_ranges("dm8009"), 16, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="extra"):
        mit.encode_reply(CLASSIC, 1, 0.0, 0.0, 0.0, extra=b"abc")
    with pytest.raises(NonFiniteInput):
        mit.encode_reply(CLASSIC, 1, math.nan, 0.0, 0.0)


# -- the range tables ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "p", "v", "t"),
    [  # protocols.md §3.1–3.2
        ("mit-classic", 12.5, 65.0, 18.0),
        ("ak80-6-v1.1", 12.5, 22.5, 12.0),
        ("ak80-6-v2", 12.5, 76.0, 12.0),
        ("ak80-9-v2", 12.5, 25.64, 18.0),
        ("ak10-9-v1.1", 12.5, 50.0, 65.0),
        ("dm4310", 12.5, 30.0, 10.0),
        ("dm4310-48v", 12.5, 50.0, 10.0),
        ("dm4340", 12.5, 10.0, 28.0),
        ("dm6006", 12.5, 45.0, 20.0),
        ("dm8006", 12.5, 45.0, 40.0),
        ("dm8009", 12.5, 45.0, 54.0),
        ("ak80-6-v1", 95.5, 45.0, 18.0),
    ],
)
def test_range_table(name: str, p: float, v: float, t: float) -> None:
    r = mit.motor_ranges(name)
    assert (r.p_min, r.p_max, r.v_min, r.v_max, r.t_min, r.t_max) == (-p, p, -v, v, -t, t)
    assert (r.kp_min, r.kp_max, r.kd_min, r.kd_max) == (0.0, 500.0, 0.0, 5.0)
    assert r.err_in_id_byte == name.startswith("dm")
    assert r.source


def test_lookup_is_forgiving_about_case_and_separators() -> None:
    assert mit.motor_ranges("AK80_6_V2") is mit.motor_ranges("ak80-6-v2")
    assert mit.motor_ranges(" DM4310_48V ") is mit.motor_ranges("dm4310-48v")


def test_unknown_model_is_a_clear_error() -> None:
    with pytest.raises(mit.UnknownMotorModel, match=r"unknown motor model 'ak99'; known: .*dm8009"):
        mit.motor_ranges("ak99")
    with pytest.raises(LookupError):
        mit.motor_ranges("")


def test_registry_refuses_duplicates_and_bad_ranges() -> None:
    with pytest.raises(ValueError, match="already registered"):
        mit.register_motor_ranges(mit.MotorRanges.symmetric("MIT_classic", 1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="t_min < t_max"):
        mit.MotorRanges.symmetric("broken", 12.5, 30.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        mit.MotorRanges.symmetric("broken", math.inf, 30.0, 1.0)
    with pytest.raises(ValueError, match="axis_direction"):
        mit.MotorRanges.symmetric("broken", 1.0, 1.0, 1.0, axis_direction=0)
