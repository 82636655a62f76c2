"""The ``unitree_hg`` messages of the G1 low-level interface as Cyclone DDS types, and their wire bytes.

Two representations of one message, and why both exist:

- **C layout** (``g1stack.hw_drivers.codecs.unitree_hg``): the little-endian C struct with 4-byte alignment that the
  Unitree SDK keeps in memory and hashes for the CRC (``crc32_core((uint32_t*)&msg, sizeof(msg)/4 - 1)``).
  LowCmd_ is 1004 bytes, LowState_ 2092 bytes.
- **CDR** (what DDS carries): the XCDR1 little-endian serialisation of the IDL struct below, a 4-byte encapsulation
  header then the payload. CDR aligns each primitive on its own size *relative to the payload start* and knows no
  struct padding, so it differs from the C layout wherever a ``u8`` follows a narrower-than-struct boundary: in
  LowCmd_ the first ``motor_cmd[0].mode`` sits at payload offset 2 (C: 4); in LowState_ ``motor_state[0].mode``
  follows the IMU's ``i16 temperature`` at 70 (C: 72). Payloads are 1000 and 2088 bytes.

The CRC is computed over the C layout (that is what the firmware checks), and the bytes sent are CDR. So the hot path
is: fill the C struct with the codec (vectorised numpy, CRC included) → :class:`CdrTranscoder` gathers the C bytes into
CDR order with one precomputed index (``numpy.take``, a few µs) → hand the bytes to the DDS writer. The reverse on
receipt. The index is derived from the codec's numpy dtype by the CDR alignment rule (:func:`cdr_gather_index`), and
the tests check it byte for byte against cyclonedds' own serialiser of the IdlStruct types below, which is the
reference (and the slow path: ~0.2 ms per LowCmd_ and more for LowState_ in pure Python, too slow for 500 Hz).

The IdlStruct types carry the type names and field order of Unitree's IDL (``unitree_hg.msg.dds_.LowCmd_``…; final
extensibility, sequential member ids), which is what lets them match the robot's topics. Source of every field:
shared/reference/g1_interface.md, "Low-level DDS interface".
"""

# No `from __future__ import annotations` here: cyclonedds reads the field annotations at runtime and resolves
# string annotations by name lookup, which fails for the `types.` prefix.

import typing
from dataclasses import dataclass, field
from typing import Annotated

import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
import numpy as np
from cyclonedds.idl import IdlStruct

from g1stack.hw_drivers.codecs.crc import crc32_unitree
from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault
from g1stack.hw_drivers.codecs.unitree_hg import (
    LOWCMD_CRC_OFFSET,
    LOWCMD_DTYPE,
    LOWSTATE_CRC_OFFSET,
    LOWSTATE_DTYPE,
    NUM_MOTOR_SLOTS,
)

TYPE_PREFIX = "unitree_hg.msg.dds_."
"""Module of the Unitree IDL types; full type names are this + the struct name."""

CDR_LE_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation header of an XCDR1 little-endian sample (what cyclonedds 0.10 writes for these final types)."""
# XCDR2 (header 00 07) is refused: its arrays of structs carry extra length headers (LowState_ is 2100 bytes in it),
# and Cyclone 0.10 on the robot writes XCDR1 for these final types.
_ACCEPTED_HEADERS = (CDR_LE_HEADER[:2],)

# -- the IDL structs ----------------------------------------------------------------------------------------------

# An IDL array field is typed ``Annotated[typing.Sequence[T], types.array(T, n)]``: the very object cyclonedds'
# shorthand ``types.array[T, n]`` returns (it compares equal), spelled so that mypy reads it as a sequence of T without
# cyclonedds' mypy plugin. One alias per array shape the messages use.
_Float32x3 = Annotated[typing.Sequence[types.float32], types.array(types.float32, 3)]
_Float32x4 = Annotated[typing.Sequence[types.float32], types.array(types.float32, 4)]
_Int16x2 = Annotated[typing.Sequence[types.int16], types.array(types.int16, 2)]
_Uint32x2 = Annotated[typing.Sequence[types.uint32], types.array(types.uint32, 2)]
_Uint32x4 = Annotated[typing.Sequence[types.uint32], types.array(types.uint32, 4)]
_Uint8x40 = Annotated[typing.Sequence[types.uint8], types.array(types.uint8, 40)]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorCmd_(IdlStruct, typename=TYPE_PREFIX + "MotorCmd_"):
    """One motor slot of LowCmd_: τ = tau + kp·(q − q_m) + kd·(dq − dq_m), computed by the motor driver."""

    mode: types.uint8 = 0
    """1 = enable, 0 = disable (passive)."""
    q: types.float32 = 0.0
    """Position target, rad."""
    dq: types.float32 = 0.0
    """Velocity target, rad/s."""
    tau: types.float32 = 0.0
    """Feed-forward torque, N·m."""
    kp: types.float32 = 0.0
    """Position gain, N·m/rad."""
    kd: types.float32 = 0.0
    """Velocity gain, N·m·s/rad."""
    reserve: types.uint32 = 0


_MotorCmdxSlots = Annotated[typing.Sequence[MotorCmd_], types.array(MotorCmd_, NUM_MOTOR_SLOTS)]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorState_(IdlStruct, typename=TYPE_PREFIX + "MotorState_"):
    """One motor slot of LowState_."""

    mode: types.uint8 = 0
    q: types.float32 = 0.0
    """Joint position, rad."""
    dq: types.float32 = 0.0
    """Joint velocity, rad/s."""
    ddq: types.float32 = 0.0
    """Joint acceleration, rad/s²."""
    tau_est: types.float32 = 0.0
    """Estimated torque, N·m."""
    temperature: _Int16x2 = field(default_factory=lambda: [0] * 2)
    """Motor temperatures, °C."""
    vol: types.float32 = 0.0
    """Supply voltage, V."""
    sensor: _Uint32x2 = field(default_factory=lambda: [0] * 2)
    motorstate: types.uint32 = 0
    """Error bits, 0 = healthy."""
    reserve: _Uint32x4 = field(default_factory=lambda: [0] * 4)


_MotorStatexSlots = Annotated[typing.Sequence[MotorState_], types.array(MotorState_, NUM_MOTOR_SLOTS)]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IMUState_(IdlStruct, typename=TYPE_PREFIX + "IMUState_"):
    """The pelvis IMU."""

    quaternion: _Float32x4 = field(default_factory=lambda: [0.0] * 4)
    """Orientation w, x, y, z, body → world (all zero by default, like the SDK's zero-initialised struct)."""
    gyroscope: _Float32x3 = field(default_factory=lambda: [0.0] * 3)
    """Angular velocity, rad/s, body frame."""
    accelerometer: _Float32x3 = field(default_factory=lambda: [0.0] * 3)
    """Specific force, m/s², body frame."""
    rpy: _Float32x3 = field(default_factory=lambda: [0.0] * 3)
    """Roll, pitch, yaw, rad."""
    temperature: types.int16 = 0
    """°C."""


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowCmd_(IdlStruct, typename=TYPE_PREFIX + "LowCmd_"):
    """PC → robot on ``rt/lowcmd``."""

    mode_pr: types.uint8 = 0
    """0 = PR (serial pitch/roll for ankles and waist), 1 = AB (raw parallel motors)."""
    mode_machine: types.uint8 = 0
    """Robot type, echoed from LowState_ (5 = 29-DoF rev 1.0); a wrong value makes the robot ignore the command."""
    motor_cmd: _MotorCmdxSlots = field(default_factory=lambda: [MotorCmd_() for _ in range(NUM_MOTOR_SLOTS)])
    reserve: _Uint32x4 = field(default_factory=lambda: [0] * 4)
    crc: types.uint32 = 0
    """CRC-32 of the C layout (see :func:`lowcmd_crc`)."""


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowState_(IdlStruct, typename=TYPE_PREFIX + "LowState_"):
    """Robot → PC on ``rt/lowstate``."""

    version: _Uint32x2 = field(default_factory=lambda: [0] * 2)
    mode_pr: types.uint8 = 0
    mode_machine: types.uint8 = 0
    tick: types.uint32 = 0
    """Robot clock, ms."""
    imu_state: IMUState_ = field(default_factory=IMUState_)
    motor_state: _MotorStatexSlots = field(default_factory=lambda: [MotorState_() for _ in range(NUM_MOTOR_SLOTS)])
    wireless_remote: _Uint8x40 = field(default_factory=lambda: [0] * 40)
    """The handheld remote, raw (parse with codecs.wireless_remote)."""
    reserve: _Uint32x4 = field(default_factory=lambda: [0] * 4)
    crc: types.uint32 = 0


# -- C layout ↔ CDR -----------------------------------------------------------------------------------------------


def _leaves(dtype: np.dtype, base: int, out: list[tuple[int, int]]) -> None:
    """Append (C byte offset, size) of every primitive of ``dtype`` at ``base``, in declaration (= CDR) order."""
    names, fields = dtype.names, dtype.fields  # both set for a structured dtype, both None otherwise
    if names is not None and fields is not None:
        for name in names:
            sub, offset = fields[name][:2]
            _leaves(sub, base + offset, out)
    elif dtype.subdtype is not None:
        item, shape = dtype.subdtype
        for k in range(int(np.prod(shape))):
            _leaves(item, base + k * item.itemsize, out)
    else:
        out.append((base, dtype.itemsize))


def cdr_gather_index(c_dtype: np.dtype) -> np.ndarray:
    """For each CDR payload byte, the C-layout byte it comes from (−1 for CDR alignment padding).

    CDR (XCDR1, little-endian) rule: each primitive is aligned on its own size, counted from the payload start;
    structs and arrays add no alignment of their own. Valid for structs of 1/2/4-byte primitives (as unitree_hg).
    Shape: (cdr_payload_size,), int64.
    """
    leaves: list[tuple[int, int]] = []
    _leaves(c_dtype, 0, leaves)
    index: list[int] = []
    for c_offset, size in leaves:
        if size not in (1, 2, 4):
            raise ValueError(f"cdr_gather_index handles 1/2/4-byte primitives, got {size} bytes")
        index.extend([-1] * (-len(index) % size))
        index.extend(range(c_offset, c_offset + size))
    index.extend([-1] * (-len(index) % 4))  # DDS pads the serialised sample to a multiple of 4
    return np.array(index, dtype=np.int64)


class CdrTranscoder:
    """Converts one message type between its C layout and its CDR sample bytes, on preallocated buffers.

    ``to_cdr(c_frame)`` returns a read-only view of the transcoder's own CDR buffer (header + payload), valid until
    the next call; ``from_cdr(sample)`` returns a view of its C buffer. C padding bytes stay zero (they are hashed
    by the CRC, and the SDK's zero-initialised structs have zeros there). Not thread-safe: one per thread.
    """

    def __init__(self, c_dtype: np.dtype, name: str) -> None:
        self.name = name
        self.c_size = c_dtype.itemsize
        gather = cdr_gather_index(c_dtype)
        self.payload_size = int(gather.size)
        self.sample_size = 4 + self.payload_size
        """Bytes of a serialised sample: header + payload."""
        data = gather >= 0
        if np.unique(gather[data]).size != int(data.sum()):
            raise ValueError(f"{name}: two CDR bytes map to one C byte (overlapping fields in the dtype?)")
        # Both directions are one np.take into a preallocated buffer, from a source with one zero byte appended:
        # padding on the other side reads that zero.
        self._to_cdr_index = np.where(data, gather, self.c_size)
        inverse = np.full(self.c_size, self.payload_size, dtype=np.int64)
        inverse[gather[data]] = np.flatnonzero(data)
        self._to_c_index = inverse
        self._c_src = np.zeros(self.c_size + 1, dtype=np.uint8)
        self._cdr_src = np.zeros(self.payload_size + 1, dtype=np.uint8)
        self._c = bytearray(self.c_size)
        self._c_u8 = np.frombuffer(self._c, dtype=np.uint8)
        self._c_view = memoryview(self._c).toreadonly()
        self._cdr = bytearray(self.sample_size)
        self._cdr[:4] = CDR_LE_HEADER
        self._payload_u8 = np.frombuffer(self._cdr, dtype=np.uint8)[4:]
        self._cdr_view = memoryview(self._cdr).toreadonly()

    def to_cdr(self, c_frame: bytes | bytearray | memoryview) -> memoryview:
        """The CDR sample (header + payload) of a C-layout frame of ``c_size`` bytes."""
        if len(c_frame) != self.c_size:
            raise FrameError(
                self.name, FrameFault.LENGTH, f"C frame of {self.c_size} bytes expected, got {len(c_frame)}"
            )
        self._c_src[: self.c_size] = np.frombuffer(c_frame, dtype=np.uint8)
        np.take(self._c_src, self._to_cdr_index, out=self._payload_u8)
        return self._cdr_view

    def from_cdr(self, sample: bytes | bytearray | memoryview) -> memoryview:
        """The C-layout frame of a CDR sample; FrameError (LENGTH/HEADER) if it is not one of this type."""
        if len(sample) != self.sample_size:
            raise FrameError(self.name, FrameFault.LENGTH, f"CDR sample of {self.sample_size} bytes expected, "
                             f"got {len(sample)}")  # fmt: skip
        if bytes(sample[:2]) not in _ACCEPTED_HEADERS:
            raise FrameError(self.name, FrameFault.HEADER, f"encapsulation {bytes(sample[:4]).hex()} is not "
                             "little-endian CDR")  # fmt: skip
        self._cdr_src[: self.payload_size] = np.frombuffer(sample, dtype=np.uint8, count=self.payload_size, offset=4)
        np.take(self._cdr_src, self._to_c_index, out=self._c_u8)
        return self._c_view


def lowcmd_transcoder() -> CdrTranscoder:
    """A transcoder for LowCmd_ (C 1004 bytes ↔ CDR 4 + 1000 bytes)."""
    return CdrTranscoder(LOWCMD_DTYPE, "LowCmd_")


def lowstate_transcoder() -> CdrTranscoder:
    """A transcoder for LowState_ (C 2092 bytes ↔ CDR 4 + 2088 bytes)."""
    return CdrTranscoder(LOWSTATE_DTYPE, "LowState_")


# -- IdlStruct objects ↔ C layout (slow path: tools, tests, interop checks) --------------------------------------


def to_c_bytes(msg: LowCmd_ | LowState_) -> bytes:
    """The C-layout bytes of a message object (the bytes the CRC is computed over), crc word included."""
    transcoder = lowcmd_transcoder() if isinstance(msg, LowCmd_) else lowstate_transcoder()
    sample = msg.serialize()
    sample = sample.ljust(transcoder.sample_size, b"\0")
    return bytes(transcoder.from_cdr(sample))


def from_c_bytes(cls: type[LowCmd_] | type[LowState_], frame: bytes | bytearray | memoryview) -> LowCmd_ | LowState_:
    """The message object of a C-layout frame (crc word taken as it is)."""
    transcoder = lowcmd_transcoder() if cls is LowCmd_ else lowstate_transcoder()
    return cls.deserialize(bytes(transcoder.to_cdr(frame)))


def lowcmd_crc(msg: LowCmd_) -> int:
    """The CRC-32 the robot expects in ``msg.crc`` (over the C layout, crc word excluded)."""
    return crc32_unitree(to_c_bytes(msg), LOWCMD_CRC_OFFSET)


def lowstate_crc(msg: LowState_) -> int:
    """The CRC-32 of a LowState_ (over the C layout, crc word excluded)."""
    return crc32_unitree(to_c_bytes(msg), LOWSTATE_CRC_OFFSET)


def with_crc(msg: LowCmd_ | LowState_) -> LowCmd_ | LowState_:
    """Set ``msg.crc`` to its correct value and return ``msg``."""
    msg.crc = lowcmd_crc(msg) if isinstance(msg, LowCmd_) else lowstate_crc(msg)
    return msg
