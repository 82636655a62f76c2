"""MIT mini-cheetah CAN protocol (and the CubeMars AK / Damiao DM variants): 8-byte commands, 6–8-byte replies.

Source: shared/reference/protocols.md §3 (bgkatz/motorcontrol ``can.c``/``math_ops.c``; the variants' host
libraries dfki-ric-underactuated-lab/mini-cheetah-tmotor-python-can ``canmotorlib.py`` and
cmjang/DM_Control_Python ``DM_CAN.py``). Big-endian bit packing, MSB first:

    command  byte 0–1 p[15:0] | 2 v[11:4] | 3 v[3:0]·kp[11:8] | 4 kp[7:0] | 5 kd[11:4] | 6 kd[3:0]·t[11:8] | 7 t[7:0]
    reply    byte 0 id | 1–2 p[15:0] | 3 v[11:4] | 4 v[3:0]·t[11:8] | 5 t[7:0] | 6–7 model-specific extras

Each field is a linear map of [min, max] onto 0 … 2^bits − 1 (p 16 bits, the rest 12), with the firmware's
operation order and its truncating float → int; ``float_to_uint`` does not clamp, so ``encode_command`` clamps
first. The ranges are per motor model (``MotorRanges``, looked up by name in ``MOTOR_RANGES``) and must equal the
motor's own (flash or register) values: a mismatch silently rescales every command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from g1stack.contract.errors import G1StackError
from g1stack.hw_drivers.codecs.frames import Encoded, FrameError, FrameFault, NonFiniteInput

PROTOCOL = "MIT CAN"
P_BITS = 16
V_BITS = 12
KP_BITS = 12
KD_BITS = 12
T_BITS = 12
COMMAND_SIZE = 8
REPLY_MIN_SIZE = 6
"""id + p16 + v12 + t12; AK10-9 V1.1 and Damiao append 2 bytes (temperature, error), taken as ``extra``."""
REPLY_MAX_SIZE = 8


class MitSpecial(bytes, Enum):
    """Special 8-byte frames; the motor answers each with a normal reply."""

    ENTER_MOTOR_MODE = b"\xff" * 7 + b"\xfc"
    """Damiao: enable."""
    EXIT_MOTOR_MODE = b"\xff" * 7 + b"\xfd"
    """Back to the menu / Damiao: disable."""
    SET_ZERO = b"\xff" * 7 + b"\xfe"
    """Current position becomes zero."""


# A command whose bytes equal a special frame would be executed as that frame (e.g. a saturated command taken for
# "set zero"). It needs p, v, kp, kd all at their maximum code and t at 0xFFC…0xFFE; 0xFFB is Damiao's "clear error".
_RESERVED_T = range(0xFFB, 0xFFF)
_T_INSTEAD = 0xFFA


class UnknownMotorModel(G1StackError, LookupError):
    """No ``MotorRanges`` registered under that name; the message lists the known ones."""


@dataclass(frozen=True)
class MotorRanges:
    """The [min, max] of each field for one motor model / firmware. Units: rad, rad/s, N·m/rad, N·m·s/rad, N·m."""

    name: str
    """Registry key, lower case, e.g. ``"ak80-6-v2"``."""
    p_min: float
    p_max: float
    v_min: float
    v_max: float
    kp_min: float
    kp_max: float
    kd_min: float
    kd_max: float
    t_min: float
    """Torque range, command and reply alike (bgkatz firmware: ±I_MAX·KT·GR from its flash configuration)."""
    t_max: float
    err_in_id_byte: bool = False
    """Damiao: reply byte 0 is ERR << 4 | ID (4-bit id); otherwise byte 0 is the whole id."""
    axis_direction: int = 1
    """Sign the vendor host library applies to p, v, t (informational: the codec never applies it; a bus map's
    joint sign is the place for it)."""
    source: str = ""
    """Where the figures come from."""

    def __post_init__(self) -> None:
        for field in ("p", "v", "kp", "kd", "t"):
            lo, hi = getattr(self, f"{field}_min"), getattr(self, f"{field}_max")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"motor ranges {self.name!r}: need finite {field}_min < {field}_max, got {lo}, {hi}")
        if self.axis_direction not in (1, -1):
            raise ValueError(f"motor ranges {self.name!r}: axis_direction must be ±1, got {self.axis_direction}")

    @classmethod
    def symmetric(
        cls,
        name: str,
        p: float,
        v: float,
        t: float,
        *,
        kp_max: float = 500.0,
        kd_max: float = 5.0,
        err_in_id_byte: bool = False,
        axis_direction: int = 1,
        source: str = "",
    ) -> MotorRanges:
        """Ranges ±p, ±v, ±t with kp ∈ [0, kp_max], kd ∈ [0, kd_max], the shape every listed model has."""
        return cls(name, -p, p, -v, v, 0.0, kp_max, 0.0, kd_max, -t, t, err_in_id_byte, axis_direction, source)

    def quantum(self, field: str) -> float:
        """One code step of ``field`` (``"p"``, ``"v"``, ``"kp"``, ``"kd"`` or ``"t"``) in its unit."""
        bits = {"p": P_BITS, "v": V_BITS, "kp": KP_BITS, "kd": KD_BITS, "t": T_BITS}[field]
        span: float = getattr(self, f"{field}_max") - getattr(self, f"{field}_min")
        return span / ((1 << bits) - 1)


_CANMOTORLIB = "canmotorlib.py (dfki-ric-underactuated-lab/mini-cheetah-tmotor-python-can), protocols.md §3.2"
_DM_CAN = "DM_CAN.py Limit_Param (cmjang/DM_Control_Python), protocols.md §3.2"

MOTOR_RANGES: dict[str, MotorRanges] = {}
"""Name → ranges of every known model. Add your own with ``register_motor_ranges``."""


def register_motor_ranges(ranges: MotorRanges) -> MotorRanges:
    """Add ``ranges`` under ``ranges.name`` (normalised); ValueError if the name is taken."""
    key = _normalise(ranges.name)
    if key in MOTOR_RANGES:
        raise ValueError(f"motor ranges {key!r} are already registered")
    MOTOR_RANGES[key] = ranges
    return ranges


def motor_ranges(name: str) -> MotorRanges:
    """The ranges registered as ``name`` (case-insensitive, ``_`` ≡ ``-``); ``UnknownMotorModel`` otherwise."""
    try:
        return MOTOR_RANGES[_normalise(name)]
    except KeyError:
        raise UnknownMotorModel(f"unknown motor model {name!r}; known: {', '.join(sorted(MOTOR_RANGES))}") from None


def _normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-")


for _r in (
    MotorRanges.symmetric(
        "mit-classic", 12.5, 65.0, 18.0, source="bgkatz/motorcontrol classic values, protocols.md §3.1"
    ),
    MotorRanges.symmetric("ak80-6-v1", 95.5, 45.0, 18.0, axis_direction=-1, source=_CANMOTORLIB),
    MotorRanges.symmetric("ak80-6-v1.1", 12.5, 22.5, 12.0, axis_direction=-1, source=_CANMOTORLIB),
    MotorRanges.symmetric("ak80-6-v2", 12.5, 76.0, 12.0, source=_CANMOTORLIB),
    MotorRanges.symmetric("ak80-9-v2", 12.5, 25.64, 18.0, source=_CANMOTORLIB),
    MotorRanges.symmetric("ak10-9-v1.1", 12.5, 50.0, 65.0, axis_direction=-1, source=_CANMOTORLIB),
    MotorRanges.symmetric("dm4310", 12.5, 30.0, 10.0, err_in_id_byte=True, source=_DM_CAN + " (24 V)"),
    MotorRanges.symmetric("dm4310-48v", 12.5, 50.0, 10.0, err_in_id_byte=True, source=_DM_CAN + " (48 V)"),
    MotorRanges.symmetric("dm4340", 12.5, 10.0, 28.0, err_in_id_byte=True, source=_DM_CAN),
    MotorRanges.symmetric("dm6006", 12.5, 45.0, 20.0, err_in_id_byte=True, source=_DM_CAN),
    MotorRanges.symmetric("dm8006", 12.5, 45.0, 40.0, err_in_id_byte=True, source=_DM_CAN),
    MotorRanges.symmetric("dm8009", 12.5, 45.0, 54.0, err_in_id_byte=True, source=_DM_CAN),
):
    register_motor_ranges(_r)
del _r


# -- conversions (bgkatz math_ops.c, same operation order) --------------------------------------------------------


def float_to_uint(x: float, x_min: float, x_max: float, bits: int) -> int:
    """int((x − min)·(2^bits − 1)/(max − min)): truncates, does NOT clamp (clamp ``x`` to [min, max] first)."""
    return int((x - x_min) * ((1 << bits) - 1) / (x_max - x_min))


def uint_to_float(x_int: int, x_min: float, x_max: float, bits: int) -> float:
    """x_int·(max − min)/(2^bits − 1) + min."""
    return x_int * (x_max - x_min) / ((1 << bits) - 1) + x_min


def _quantise(x: float, lo: float, hi: float, bits: int) -> int:
    top = (1 << bits) - 1
    # x is already in [lo, hi]; rounding in the product could still land a hair outside the code range.
    return min(max(float_to_uint(x, lo, hi, bits), 0), top)


def _fit(
    names: tuple[str, ...], values: tuple[float, ...], bounds: tuple[tuple[float, float], ...]
) -> tuple[list[float], list[str]]:
    """Clamp each value to its bounds; NaN/±inf raise. Returns (fitted values, names clamped)."""
    bad = tuple(n for n, v in zip(names, values, strict=True) if not math.isfinite(v))
    if bad:
        raise NonFiniteInput(PROTOCOL, bad)
    fitted, clamped = [], []
    for n, v, (lo, hi) in zip(names, values, bounds, strict=True):
        if v < lo or v > hi:
            clamped.append(n)
            v = lo if v < lo else hi
        fitted.append(v)
    return fitted, clamped


# -- command ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MitCommand:
    """A decoded command (simulated-motor side): p rad, v rad/s, kp N·m/rad, kd N·m·s/rad, t N·m."""

    p: float
    v: float
    kp: float
    kd: float
    t: float


def encode_command(ranges: MotorRanges, p: float, v: float, kp: float, kd: float, t: float) -> Encoded:
    """The 8-byte command for target p rad, v rad/s, gains kp N·m/rad and kd N·m·s/rad, feed-forward t N·m.

    Values outside ``ranges`` are clamped (named in ``Encoded.clamped``); NaN/±inf raise ``NonFiniteInput``. In the
    one corner where the result would equal a special frame (all of p, v, kp, kd at their maximum and t within 4
    codes of it) t is lowered to code 0xFFA and reported as clamped.
    """
    r = ranges
    (p, v, kp, kd, t), clamped = _fit(
        ("p", "v", "kp", "kd", "t"),
        (p, v, kp, kd, t),
        ((r.p_min, r.p_max), (r.v_min, r.v_max), (r.kp_min, r.kp_max), (r.kd_min, r.kd_max), (r.t_min, r.t_max)),
    )
    p_i = _quantise(p, r.p_min, r.p_max, P_BITS)
    v_i = _quantise(v, r.v_min, r.v_max, V_BITS)
    kp_i = _quantise(kp, r.kp_min, r.kp_max, KP_BITS)
    kd_i = _quantise(kd, r.kd_min, r.kd_max, KD_BITS)
    t_i = _quantise(t, r.t_min, r.t_max, T_BITS)
    if p_i == 0xFFFF and v_i == kp_i == kd_i == 0xFFF and t_i in _RESERVED_T:
        t_i = _T_INSTEAD
        if "t" not in clamped:
            clamped.append("t")
    frame = bytes(
        (
            p_i >> 8,
            p_i & 0xFF,
            v_i >> 4,
            (v_i & 0xF) << 4 | kp_i >> 8,
            kp_i & 0xFF,
            kd_i >> 4,
            (kd_i & 0xF) << 4 | t_i >> 8,
            t_i & 0xFF,
        )
    )
    return Encoded(frame, tuple(clamped))


def special_command(frame: bytes | bytearray | memoryview) -> MitSpecial | None:
    """The special frame ``frame`` is, or None for an ordinary command."""
    try:
        return MitSpecial(bytes(frame))
    except ValueError:
        return None


def decode_command(ranges: MotorRanges, frame: bytes | bytearray | memoryview) -> MitCommand:
    """Unpack an 8-byte command (check ``special_command`` first: special frames decode as numbers too)."""
    d = bytes(frame)
    if len(d) != COMMAND_SIZE:
        raise FrameError(PROTOCOL, FrameFault.LENGTH, f"a command is {COMMAND_SIZE} bytes, got {len(d)}")
    r = ranges
    return MitCommand(
        p=uint_to_float(d[0] << 8 | d[1], r.p_min, r.p_max, P_BITS),
        v=uint_to_float(d[2] << 4 | d[3] >> 4, r.v_min, r.v_max, V_BITS),
        kp=uint_to_float((d[3] & 0xF) << 8 | d[4], r.kp_min, r.kp_max, KP_BITS),
        kd=uint_to_float(d[5] << 4 | d[6] >> 4, r.kd_min, r.kd_max, KD_BITS),
        t=uint_to_float((d[6] & 0xF) << 8 | d[7], r.t_min, r.t_max, T_BITS),
    )


# -- reply --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MitReply:
    """A decoded reply: position rad, velocity rad/s, torque N·m."""

    motor_id: int
    p: float
    v: float
    t: float
    error: int | None
    """Damiao ERR nibble (``err_in_id_byte`` models), else None."""
    extra: bytes
    """Bytes 6–7 when present (AK10-9 V1.1, Damiao: temperature and error; layout vendor-specific)."""


def encode_reply(
    ranges: MotorRanges, motor_id: int, p: float, v: float, t: float, *, error: int = 0, extra: bytes = b""
) -> Encoded:
    """A reply frame (simulated-motor side): 6 bytes plus ``extra`` (at most 2). Clamps like ``encode_command``."""
    r = ranges
    id_limit = 0xF if r.err_in_id_byte else 0xFF
    if not 0 <= motor_id <= id_limit:
        raise ValueError(f"{PROTOCOL}: reply id must be 0..{id_limit} for {r.name}, got {motor_id}")
    if r.err_in_id_byte and not 0 <= error <= 0xF:
        raise ValueError(f"{PROTOCOL}: Damiao error nibble must be 0..15, got {error}")
    if len(extra) > REPLY_MAX_SIZE - REPLY_MIN_SIZE:
        raise ValueError(f"{PROTOCOL}: at most {REPLY_MAX_SIZE - REPLY_MIN_SIZE} extra reply bytes")
    (p, v, t), clamped = _fit(("p", "v", "t"), (p, v, t), ((r.p_min, r.p_max), (r.v_min, r.v_max), (r.t_min, r.t_max)))
    p_i = _quantise(p, r.p_min, r.p_max, P_BITS)
    v_i = _quantise(v, r.v_min, r.v_max, V_BITS)
    t_i = _quantise(t, r.t_min, r.t_max, T_BITS)
    head = error << 4 | motor_id if r.err_in_id_byte else motor_id
    frame = bytes((head, p_i >> 8, p_i & 0xFF, v_i >> 4, (v_i & 0xF) << 4 | t_i >> 8, t_i & 0xFF)) + bytes(extra)
    return Encoded(frame, tuple(clamped))


def decode_reply(ranges: MotorRanges, frame: bytes | bytearray | memoryview) -> MitReply:
    """Unpack a 6–8-byte reply; ``FrameError`` (LENGTH) otherwise. CAN's own CRC has already checked the bits."""
    d = bytes(frame)
    if not REPLY_MIN_SIZE <= len(d) <= REPLY_MAX_SIZE:
        raise FrameError(
            PROTOCOL, FrameFault.LENGTH, f"a reply is {REPLY_MIN_SIZE}–{REPLY_MAX_SIZE} bytes, got {len(d)}"
        )
    r = ranges
    if r.err_in_id_byte:
        motor_id, error = d[0] & 0x0F, d[0] >> 4
    else:
        motor_id, error = d[0], None
    return MitReply(
        motor_id=motor_id,
        p=uint_to_float(d[1] << 8 | d[2], r.p_min, r.p_max, P_BITS),
        v=uint_to_float(d[3] << 4 | d[4] >> 4, r.v_min, r.v_max, V_BITS),
        t=uint_to_float((d[4] & 0xF) << 8 | d[5], r.t_min, r.t_max, T_BITS),
        error=error,
        extra=d[REPLY_MIN_SIZE:],
    )
