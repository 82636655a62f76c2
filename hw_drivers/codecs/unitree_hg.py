"""LowCmd_ and LowState_ of the Unitree G1 (``unitree_hg`` IDL) as bytes, with their CRC-32.

The layout is the little-endian C struct with natural (4-byte) alignment that the SDK hashes. It is NOT the DDS wire
payload: XCDR1 packs a struct's members without the C padding after a leading u8 (``motor_cmd[0].mode`` is at offset 4
here, 2 on the wire; 1004 vs 1000 bytes). ``g1stack.hw_drivers.dds.types`` converts between the two.
Source of every offset: shared/reference/g1_interface.md, struct formats

    LowCmd_    '<2B2x' + 'B3x5fI'*35 + '5I'                  1004 B, CRC over the first 250 words
    LowState_  '<2I2B2xI' + '13fh2x' + 'B3x4f2hf7I'*35 + '40B5I'   2092 B, CRC over the first 522 words

(the tests pack with exactly these formats and compare byte for byte with the numpy dtypes below).

The codecs own one preallocated buffer each and numpy views of every field into it, so that an encode or decode is a
handful of vectorised copies plus the CRC: no per-motor Python loop and no new arrays in steady state. A codec
instance is not thread-safe; use one per thread (reader and writer). The arrays it returns are overwritten by its
next call: ``.copy()`` what you keep.

Slots: by default every array has one entry per SDK motor slot (35). Built with ``slots`` (e.g.
``RobotSpec.sdk_indices``, via ``for_robot``), arrays are in the robot's canonical joint order, shape
``(num_joints,)``, and joint ``i`` travels in motor slot ``slots[i]``; unused slots are sent as zeros (mode 0 =
disabled, kp = kd = 0).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike

from g1stack.hw_drivers.codecs.crc import crc32_unitree
from g1stack.hw_drivers.codecs.frames import FrameError, FrameFault, NonFiniteInput

if TYPE_CHECKING:
    from g1stack.contract.robot_spec import RobotSpec

NUM_MOTOR_SLOTS = 35
"""Motor slots in LowCmd_/LowState_ (29 used on the 29-DoF G1)."""

# -- layouts ------------------------------------------------------------------------------------------------------

MOTOR_CMD_DTYPE = np.dtype(
    {
        "names": ["mode", "q", "dq", "tau", "kp", "kd", "reserve"],
        "formats": ["u1", "<f4", "<f4", "<f4", "<f4", "<f4", "<u4"],
        "offsets": [0, 4, 8, 12, 16, 20, 24],  # 'B3x5fI': 3 pad bytes after mode
        "itemsize": 28,
    }
)
"""MotorCmd_: mode (1 enable, 0 disable), q rad, dq rad/s, tau N·m, kp N·m/rad, kd N·m·s/rad, reserve."""

LOWCMD_DTYPE = np.dtype(
    {
        "names": ["mode_pr", "mode_machine", "motor_cmd", "reserve", "crc"],
        "formats": ["u1", "u1", (MOTOR_CMD_DTYPE, (NUM_MOTOR_SLOTS,)), ("<u4", (4,)), "<u4"],
        "offsets": [0, 1, 4, 984, 1000],  # '<2B2x': 2 pad bytes; 4 + 35·28 = 984; 984 + 16 = 1000
        "itemsize": 1004,
    }
)
LOWCMD_SIZE = LOWCMD_DTYPE.itemsize
LOWCMD_CRC_OFFSET = 1000
"""Byte offset of LowCmd_.crc = bytes hashed (250 words)."""

IMU_STATE_DTYPE = np.dtype(
    {
        "names": ["quaternion", "gyroscope", "accelerometer", "rpy", "temperature"],
        "formats": [("<f4", (4,)), ("<f4", (3,)), ("<f4", (3,)), ("<f4", (3,)), "<i2"],
        "offsets": [0, 16, 28, 40, 52],  # '13fh2x'
        "itemsize": 56,
    }
)
"""IMUState_: quaternion w,x,y,z; gyroscope rad/s (body); accelerometer m/s² (body); rpy rad; temperature °C."""

MOTOR_STATE_DTYPE = np.dtype(
    {
        "names": ["mode", "q", "dq", "ddq", "tau_est", "temperature", "vol", "sensor", "motorstate", "reserve"],
        "formats": ["u1", "<f4", "<f4", "<f4", "<f4", ("<i2", (2,)), "<f4", ("<u4", (2,)), "<u4", ("<u4", (4,))],
        "offsets": [0, 4, 8, 12, 16, 20, 24, 28, 36, 40],  # 'B3x4f2hf7I'
        "itemsize": 56,
    }
)
"""MotorState_: mode, q rad, dq rad/s, ddq rad/s², tau_est N·m, temperature °C ×2, vol V, sensor, motorstate
(error bits), reserve."""

LOWSTATE_DTYPE = np.dtype(
    {
        "names": [
            "version",
            "mode_pr",
            "mode_machine",
            "tick",
            "imu_state",
            "motor_state",
            "wireless_remote",
            "reserve",
            "crc",
        ],
        "formats": [
            ("<u4", (2,)),
            "u1",
            "u1",
            "<u4",
            IMU_STATE_DTYPE,
            (MOTOR_STATE_DTYPE, (NUM_MOTOR_SLOTS,)),
            ("u1", (40,)),
            ("<u4", (4,)),
            "<u4",
        ],
        # '<2I2B2xI' = 16 B, IMU 56 → 72, 35·56 = 1960 → 2032, remote 40 → 2072, reserve 16 → 2088
        "offsets": [0, 8, 9, 12, 16, 72, 2032, 2072, 2088],
        "itemsize": 2092,
    }
)
LOWSTATE_SIZE = LOWSTATE_DTYPE.itemsize
LOWSTATE_CRC_OFFSET = 2088
"""Byte offset of LowState_.crc = bytes hashed (522 words)."""

_U32 = struct.Struct("<I")
_TWO_U8 = struct.Struct("<2B")
_CMD_FLOATS = ("q", "dq", "tau", "kp", "kd")


def _slot_index(slots: ArrayLike | None) -> tuple[slice | np.ndarray, int]:
    """The index into the 35 motor slots and the array length it implies; validates ``slots``."""
    if slots is None:
        return slice(None), NUM_MOTOR_SLOTS
    idx = np.asarray(slots)
    if idx.ndim != 1 or idx.dtype.kind not in "iu":
        raise ValueError(f"slots must be a 1-D integer array, got shape {idx.shape} dtype {idx.dtype}")
    if idx.size and (idx.min() < 0 or idx.max() >= NUM_MOTOR_SLOTS):
        raise ValueError(f"slots must lie in 0..{NUM_MOTOR_SLOTS - 1}, got {idx.tolist()}")
    if np.unique(idx).size != idx.size:
        raise ValueError(f"slots must be distinct, got {idx.tolist()}")
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        # A run of consecutive slots (the 29-DoF G1: 0…28) as a slice: a strided copy, no index gather.
        return slice(int(idx[0]), int(idx[0]) + idx.size), int(idx.size)
    return idx.astype(np.intp), int(idx.size)


class _SlotCodec:
    """What the LowCmd_ and LowState_ codecs share: the slot index, the CRC switch and one preallocated message."""

    SIZE: ClassVar[int]
    """Bytes of the message."""

    def __init__(self, slots: ArrayLike | None = None, *, check_crc: bool = True) -> None:
        self._idx, self.num_joints = _slot_index(slots)
        self.check_crc = check_crc
        self._raw = bytearray(self.SIZE)
        self._frame = memoryview(self._raw).toreadonly()

    @classmethod
    def for_robot(cls, spec: RobotSpec, *, check_crc: bool = True) -> Self:
        """A codec whose arrays follow ``spec``'s canonical joint order (slots = ``spec.sdk_indices``)."""
        return cls(spec.sdk_indices, check_crc=check_crc)

    @property
    def frame(self) -> memoryview:
        """The last message encoded or decoded (``SIZE`` bytes), read-only view of the codec's buffer."""
        return self._frame


def _check_u8(name: str, value: int) -> None:
    if not 0 <= value <= 255:
        raise ValueError(f"{name} is a u8: 0..255, got {value}")


# -- LowCmd_ ------------------------------------------------------------------------------------------------------


@dataclass
class LowCmd:
    """A decoded LowCmd_ (what the robot, or a simulated robot, receives). Arrays shape ``(n,)``."""

    mode_pr: int
    """0 = PR (serial pitch/roll for ankles and waist), 1 = AB (raw parallel motors)."""
    mode_machine: int
    """Robot type code echoed from LowState_ (5 = 29-DoF rev 1.0, 6 = waist-locked, 4 = 23-DoF)."""
    mode: np.ndarray
    """Per-motor mode, uint8: 1 enable, 0 disable."""
    q: np.ndarray
    """Position target, rad, float64."""
    dq: np.ndarray
    """Velocity target, rad/s, float64."""
    tau: np.ndarray
    """Feed-forward torque, N·m, float64."""
    kp: np.ndarray
    """Position gain, N·m/rad, float64."""
    kd: np.ndarray
    """Velocity gain, N·m·s/rad, float64."""

    @classmethod
    def zeros(cls, n: int = NUM_MOTOR_SLOTS) -> LowCmd:
        f = [np.zeros(n) for _ in range(5)]
        return cls(0, 0, np.zeros(n, np.uint8), *f)

    def copy(self) -> LowCmd:
        return LowCmd(
            self.mode_pr,
            self.mode_machine,
            self.mode.copy(),
            self.q.copy(),
            self.dq.copy(),
            self.tau.copy(),
            self.kp.copy(),
            self.kd.copy(),
        )


class LowCmdCodec(_SlotCodec):
    """Packs LowCmd_ into a preallocated 1004-byte buffer with its CRC (host side); unpacks one (robot side).

    ``slots``: SDK motor slot of each array entry, shape ``(n,)``; ``None`` = all 35 slots in order.
    ``check_crc``: ``decode`` refuses a frame whose CRC does not match (turn off only for peers that send none).
    """

    SIZE = LOWCMD_SIZE

    def __init__(self, slots: ArrayLike | None = None, *, check_crc: bool = True) -> None:
        super().__init__(slots, check_crc=check_crc)
        msg = np.frombuffer(self._raw, dtype=LOWCMD_DTYPE)[0]
        motors = msg["motor_cmd"]  # (35,) structured view into _raw
        self._mode = motors["mode"]
        self._fields = tuple(motors[f] for f in _CMD_FLOATS)  # (35,) float32 views, stride 28 B
        # q, dq, tau, kp, kd of all slots as one (35, 5) float32 view: one reduction checks them all for NaN/inf.
        self._floats = np.ndarray((NUM_MOTOR_SLOTS, 5), "<f4", self._raw, offset=8, strides=(28, 4))
        self._out = LowCmd.zeros(self.num_joints)
        # Compiled encode (g1stack.deploy.kernels.lowcmd_encode, where numba is available): the buffer as u32 words
        # and as float32 words (two views), the slot of each entry, and the float64 (n,) arrays last accepted.
        self._words = np.frombuffer(self._raw, dtype="<u4")
        self._f32_words = np.frombuffer(self._raw, dtype="<f4")
        self._slots = np.arange(NUM_MOTOR_SLOTS, dtype=np.int64)[self._idx]
        self._accepted: tuple[object, ...] = ()

    def encode(
        self,
        q: ArrayLike,
        dq: ArrayLike,
        tau: ArrayLike,
        kp: ArrayLike,
        kd: ArrayLike,
        *,
        mode: int | ArrayLike = 1,
        mode_pr: int = 0,
        mode_machine: int,
    ) -> memoryview:
        """Write one LowCmd_ and its CRC; returns the 1004-byte frame (the codec's buffer, valid until next call).

        ``q`` rad, ``dq`` rad/s, ``tau`` N·m, ``kp`` N·m/rad, ``kd`` N·m·s/rad: shape ``(n,)`` or broadcastable (a
        scalar applies to every joint); stored as float32. ``mode``: per-motor u8 (1 enable, 0 disable), scalar or
        ``(n,)``. ``mode_machine`` must echo LowState_.mode_machine (a wrong value makes the robot ignore commands).

        Raises ``NonFiniteInput`` if any value is NaN/±inf (or overflows float32). The buffer then carries a
        deliberately wrong CRC, so the firmware discards it should it be sent anyway.
        """
        kernel = _ENCODE_KERNEL
        if kernel is not None and type(mode) is int and type(mode_pr) is int and type(mode_machine) is int:
            accepted = self._accepted
            if not (
                len(accepted) == 5
                and q is accepted[0]
                and dq is accepted[1]
                and tau is accepted[2]
                and kp is accepted[3]
                and kd is accepted[4]
            ):
                accepted = self._accept(q, dq, tau, kp, kd)
            if accepted and 0 <= mode <= 255 and 0 <= mode_pr <= 255 and 0 <= mode_machine <= 255:
                # One compiled call: fields, header, finiteness and CRC (byte for byte the numpy path's frame:
                # tests/hw_drivers/test_codecs_unitree_hg.py). A non-finite value falls through to the numpy path,
                # which raises as it always has.
                run, table = kernel
                if run(q, dq, tau, kp, kd, self._slots, mode, mode_pr | (mode_machine << 8), self._words,
                       self._f32_words, table):  # fmt: skip
                    return self._frame
        _check_u8("mode_pr", mode_pr)
        _check_u8("mode_machine", mode_machine)
        if not isinstance(mode, int):
            m = np.asarray(mode)
            if m.dtype.kind not in "iub" or (m.size and (m.min() < 0 or m.max() > 255)):
                raise ValueError(f"mode is a u8 per motor: integers 0..255, got {m!r}")
        else:
            _check_u8("mode", mode)
        idx = self._idx
        fq, fdq, ftau, fkp, fkd = self._fields
        try:
            fq[idx] = q
            fdq[idx] = dq
            ftau[idx] = tau
            fkp[idx] = kp
            fkd[idx] = kd
            self._mode[idx] = mode
        except Exception:  # wrong shape/type (or a float32-overflow warning raised as error): never leave a valid CRC
            self._poison_crc()
            raise
        _TWO_U8.pack_into(self._raw, 0, mode_pr, mode_machine)
        # float64 accumulation cannot overflow on 175 float32 values, so the sum is finite iff every value is.
        if not math.isfinite(np.add.reduce(self._floats, axis=None, dtype=np.float64)):
            self._poison_crc()
            self._raise_non_finite()
        _U32.pack_into(self._raw, LOWCMD_CRC_OFFSET, crc32_unitree(self._raw, LOWCMD_CRC_OFFSET))
        return self._frame

    def _accept(self, *arrays: object) -> tuple[object, ...]:
        """Remember ``arrays`` (by identity) if each is a float64 C-contiguous ``(n,)`` ndarray, the compiled path's
        one signature; returns them, or () when they are not (the numpy path encodes them)."""
        n = self.num_joints
        ok = all(
            type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (n,) and a.flags.c_contiguous for a in arrays
        )
        self._accepted = arrays if ok else ()
        return self._accepted

    def _poison_crc(self) -> None:
        """Store the complement of the buffer's true CRC, so that a rejected frame can never pass the firmware."""
        _U32.pack_into(self._raw, LOWCMD_CRC_OFFSET, crc32_unitree(self._raw, LOWCMD_CRC_OFFSET) ^ 0xFFFFFFFF)

    def _raise_non_finite(self) -> None:
        # Slow path, only on bad input: name every offending entry, indexed in the caller's order.
        names = []
        for name, view in zip(_CMD_FLOATS, self._fields, strict=True):
            values = view[self._idx]
            names += [f"{name}[{i}]" for i in np.flatnonzero(~np.isfinite(values))]
        raise NonFiniteInput("LowCmd_", tuple(names))

    def decode(self, data: bytes | bytearray | memoryview) -> LowCmd:
        """Unpack a 1004-byte LowCmd_ (CRC checked) into the codec's ``LowCmd`` (overwritten by the next call).

        Raises ``FrameError`` with reason ``LENGTH`` or ``CRC``.
        """
        _load(self._raw, data, LOWCMD_CRC_OFFSET, "LowCmd_", self.check_crc)
        out, idx = self._out, self._idx
        out.mode_pr, out.mode_machine = _TWO_U8.unpack_from(self._raw, 0)
        out.mode[:] = self._mode[idx]
        for dst, src in zip((out.q, out.dq, out.tau, out.kp, out.kd), self._fields, strict=True):
            dst[:] = src[idx]
        return out


# -- LowState_ ----------------------------------------------------------------------------------------------------


@dataclass
class LowState:
    """A decoded LowState_. Motor arrays shape ``(n,)`` (``(n, 2)`` for temperature), float64 unless noted."""

    version: np.ndarray
    """Firmware version words, shape (2,), uint32."""
    mode_pr: int
    """0 = PR, 1 = AB (see LowCmd.mode_pr)."""
    mode_machine: int
    """Robot type code; echo it in every LowCmd_."""
    tick: int
    """Robot time stamp, ms (u32, wraps after ≈49.7 days)."""
    quaternion: np.ndarray
    """Pelvis IMU orientation w, x, y, z, shape (4,)."""
    gyroscope: np.ndarray
    """Pelvis angular velocity, rad/s, body frame, shape (3,)."""
    accelerometer: np.ndarray
    """Pelvis specific force, m/s², body frame, shape (3,)."""
    rpy: np.ndarray
    """Roll, pitch, yaw from the IMU's own filter, rad, shape (3,)."""
    imu_temperature: int
    """IMU temperature, °C."""
    motor_mode: np.ndarray
    """Per-motor mode, uint8."""
    q: np.ndarray
    """Joint position, rad."""
    dq: np.ndarray
    """Joint velocity, rad/s."""
    ddq: np.ndarray
    """Joint acceleration, rad/s²."""
    tau_est: np.ndarray
    """Estimated joint torque, N·m."""
    temperature: np.ndarray
    """Motor temperatures, °C, shape (n, 2), int16."""
    vol: np.ndarray
    """Motor supply voltage, V."""
    motorstate: np.ndarray
    """Motor error bits, uint32 (0 = healthy)."""
    wireless_remote: np.ndarray
    """Raw remote-control payload, shape (40,), uint8 (parse with ``wireless_remote.parse_wireless_remote``)."""

    @classmethod
    def zeros(cls, n: int = NUM_MOTOR_SLOTS) -> LowState:
        return cls(
            version=np.zeros(2, np.uint32),
            mode_pr=0,
            mode_machine=0,
            tick=0,
            quaternion=np.zeros(4),
            gyroscope=np.zeros(3),
            accelerometer=np.zeros(3),
            rpy=np.zeros(3),
            imu_temperature=0,
            motor_mode=np.zeros(n, np.uint8),
            q=np.zeros(n),
            dq=np.zeros(n),
            ddq=np.zeros(n),
            tau_est=np.zeros(n),
            temperature=np.zeros((n, 2), np.int16),
            vol=np.zeros(n),
            motorstate=np.zeros(n, np.uint32),
            wireless_remote=np.zeros(40, np.uint8),
        )

    def copy(self) -> LowState:
        values: dict[str, Any] = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}
        return LowState(**values)  # the fields' ints and arrays: heterogeneous


_HEAD = struct.Struct("<2I2B2xI")  # version[2], mode_pr, mode_machine, pad, tick
_IMU_TEMP = struct.Struct("<h")
_IMU_TEMP_OFFSET = 16 + 52
_STATE_MOTOR_FIELDS = ("mode", "q", "dq", "ddq", "tau_est", "temperature", "vol", "motorstate")
_STATE_MOTOR_ATTRS = ("motor_mode", "q", "dq", "ddq", "tau_est", "temperature", "vol", "motorstate")
_IMU_FIELDS = ("quaternion", "gyroscope", "accelerometer", "rpy")


class LowStateCodec(_SlotCodec):
    """Unpacks LowState_ from bytes with its CRC checked (host side); packs one (simulated robot side).

    ``slots`` and ``check_crc`` as for :class:`LowCmdCodec`. State values are passed through as they are, NaN
    included: judging them is the safety layer's job, and a simulated robot must be able to inject such faults.
    """

    SIZE = LOWSTATE_SIZE

    def __init__(self, slots: ArrayLike | None = None, *, check_crc: bool = True) -> None:
        super().__init__(slots, check_crc=check_crc)
        msg = np.frombuffer(self._raw, dtype=LOWSTATE_DTYPE)[0]
        motors = msg["motor_state"]
        self._motor_views = tuple(motors[f] for f in _STATE_MOTOR_FIELDS)
        imu = msg["imu_state"]
        self._imu_views = tuple(imu[f] for f in _IMU_FIELDS)
        self._remote = msg["wireless_remote"]
        self._out = LowState.zeros(self.num_joints)

    def decode(self, data: bytes | bytearray | memoryview) -> LowState:
        """Unpack a 2092-byte LowState_ (CRC checked) into the codec's ``LowState`` (overwritten by the next call).

        Raises ``FrameError`` with reason ``LENGTH`` or ``CRC``.
        """
        _load(self._raw, data, LOWSTATE_CRC_OFFSET, "LowState_", self.check_crc)
        out, idx = self._out, self._idx
        v0, v1, out.mode_pr, out.mode_machine, out.tick = _HEAD.unpack_from(self._raw, 0)
        out.version[0], out.version[1] = v0, v1
        (out.imu_temperature,) = _IMU_TEMP.unpack_from(self._raw, _IMU_TEMP_OFFSET)
        for attr, src in zip(_IMU_FIELDS, self._imu_views, strict=True):
            getattr(out, attr)[:] = src
        for attr, src in zip(_STATE_MOTOR_ATTRS, self._motor_views, strict=True):
            getattr(out, attr)[:] = src[idx]
        out.wireless_remote[:] = self._remote
        return out

    def encode(self, state: LowState) -> memoryview:
        """Pack ``state`` (arrays shaped for this codec's slots) with its CRC; returns the 2092-byte frame.

        Slots not covered by ``slots`` and all reserve words are left at zero.
        """
        _check_u8("mode_pr", state.mode_pr)
        _check_u8("mode_machine", state.mode_machine)
        idx = self._idx
        _HEAD.pack_into(self._raw, 0, *(int(v) for v in state.version), state.mode_pr, state.mode_machine, state.tick)
        _IMU_TEMP.pack_into(self._raw, _IMU_TEMP_OFFSET, state.imu_temperature)
        for attr, dst in zip(_IMU_FIELDS, self._imu_views, strict=True):
            dst[:] = getattr(state, attr)
        for attr, dst in zip(_STATE_MOTOR_ATTRS, self._motor_views, strict=True):
            dst[idx] = getattr(state, attr)
        self._remote[:] = state.wireless_remote
        _U32.pack_into(self._raw, LOWSTATE_CRC_OFFSET, crc32_unitree(self._raw, LOWSTATE_CRC_OFFSET))
        return self._frame


_ENCODE_KERNEL: tuple[Callable[..., bool], np.ndarray] | None = None
"""The compiled LowCmd_ encoder and its CRC table, once ``install_encode_kernel`` was called (None: numpy only)."""


def install_encode_kernel(kernel: Callable[..., bool] | None, crc_table: np.ndarray | None = None) -> None:
    """Give every LowCmdCodec a compiled encode path (``g1stack.deploy.kernels.install_codec_kernel`` installs its
    numba kernel: the daemon calls it at start-up; ``None`` removes it). Until then every codec encodes with numpy.
    The codecs themselves stay numpy + stdlib: this is how deploy plugs in a kernel.

    ``kernel(q, dq, tau, kp, kd, slots, mode, head, words, floats, crc_table) -> bool`` must write exactly the
    bytes the numpy path writes (see ``g1stack.deploy.kernels.lowcmd_encode``) and return False, with the CRC word
    untouched, when a value is not finite.
    """
    global _ENCODE_KERNEL
    _ENCODE_KERNEL = None if kernel is None else (kernel, np.asarray(crc_table))


def _load(raw: bytearray, data: bytes | bytearray | memoryview, crc_offset: int, name: str, check_crc: bool) -> None:
    """Copy ``data`` into ``raw`` after checking its length and (optionally) its CRC."""
    size = crc_offset + 4
    if len(data) != size:
        raise FrameError(name, FrameFault.LENGTH, f"expected {size} bytes, got {len(data)}")
    raw[:] = data  # same length: a memcpy into the preallocated buffer, views stay valid
    if check_crc:
        computed = crc32_unitree(raw, crc_offset)
        (stored,) = _U32.unpack_from(raw, crc_offset)
        if computed != stored:
            raise FrameError(name, FrameFault.CRC, f"frame carries 0x{stored:08X}, contents hash to 0x{computed:08X}")
