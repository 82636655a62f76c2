"""Compiled kernels of the deploy tick (numba): observation, decode, safety screen and filter (apart, and fused for
the healthy RUN tick), blackbox row, frozen-encoder streaks, LowCmd_ encode + CRC.

Why: at N = 1 the tick's arithmetic is a few hundred flops, and what it costs is Python and numpy call overhead
(~0.3 µs per ufunc call, ~0.1 µs per attribute or item access; about 80 µs per tick before these kernels, against
20 µs for the squat policy's onnxruntime call). One kernel call costs ~0.3 µs plus ~0.07 µs per array argument,
so each stage is one call on arrays prepared at load, constants packed into one array per kernel.

Every kernel computes *exactly* what the numpy reference it replaces computes: the same float64 operations in the
same order (``fastmath=False``: no reassociation, no fused multiply-add), the same float64 → float32 rounding,
and np.clip's NaN and signed-zero rules (:func:`~g1stack.deploy.kernels.jit.clip`). Each caller keeps its reference
path, used when a kernel does not apply (an observation term it does not know, a command that is not finite, a
torque that needs capping…) and in the equality tests (tests/deploy/test_kernels.py).

Layout, one stage per module: ``jit`` (how a kernel is compiled, ``AVAILABLE``), ``observation``, ``decode``,
``safety`` (screen, filter, fused), ``telemetry`` (blackbox row), ``monitors`` (frozen streaks), ``lowcmd`` (CRC,
encode, :func:`install_codec_kernel`), ``warmup``. Callers use this package's names (``kernels.safety_screen``).

Compilation: ``cache=True`` (``jit``: the first import on a machine compiles for a few seconds, later ones load in
milliseconds). :func:`warm_up` compiles or loads every kernel for the argument types the tick uses; the daemon's
runtime calls it at load, before arming, so no tick ever compiles. ``AVAILABLE`` is False where numba cannot be
imported: callers then use their reference paths. Importing this package changes nothing elsewhere: the LowCmd_
codec gets its compiled encode only from an explicit :func:`install_codec_kernel` (the daemon's start-up).
"""

from __future__ import annotations

from g1stack.deploy.kernels.decode import decode
from g1stack.deploy.kernels.jit import AVAILABLE
from g1stack.deploy.kernels.lowcmd import CRC32_TABLE, crc32_table, crc32_words, install_codec_kernel, lowcmd_encode
from g1stack.deploy.kernels.monitors import frozen_streaks
from g1stack.deploy.kernels.observation import (
    OBS_ANCHOR_ORI,
    OBS_COPY,
    OBS_COPY_F32,
    OBS_MINUS_DEFAULT,
    OBS_OPCODES,
    OBS_OPS,
    OBS_PROJECTED_GRAVITY,
    observation,
)
from g1stack.deploy.kernels.safety import (
    FILTER_HARD,
    FILTER_RATE,
    FILTER_TORQUE,
    PACKED_LAYOUT,
    SCREEN_ACTION,
    SCREEN_BUS,
    SCREEN_FALL,
    SCREEN_IMU,
    SCREEN_JOINT_LIMIT,
    SCREEN_MOTOR_ERROR,
    SCREEN_NONFINITE,
    SCREEN_STALE,
    SCREEN_TEMPERATURE,
    safety_filter,
    safety_screen,
    safety_screen_filter,
)
from g1stack.deploy.kernels.telemetry import blackbox_row
from g1stack.deploy.kernels.warmup import warm_up

__all__ = [
    "AVAILABLE",
    "CRC32_TABLE",
    "FILTER_HARD",
    "FILTER_RATE",
    "FILTER_TORQUE",
    "OBS_ANCHOR_ORI",
    "OBS_COPY",
    "OBS_COPY_F32",
    "OBS_MINUS_DEFAULT",
    "OBS_OPCODES",
    "OBS_OPS",
    "OBS_PROJECTED_GRAVITY",
    "PACKED_LAYOUT",
    "SCREEN_ACTION",
    "SCREEN_BUS",
    "SCREEN_FALL",
    "SCREEN_IMU",
    "SCREEN_JOINT_LIMIT",
    "SCREEN_MOTOR_ERROR",
    "SCREEN_NONFINITE",
    "SCREEN_STALE",
    "SCREEN_TEMPERATURE",
    "blackbox_row",
    "crc32_table",
    "crc32_words",
    "decode",
    "frozen_streaks",
    "install_codec_kernel",
    "lowcmd_encode",
    "observation",
    "safety_filter",
    "safety_screen",
    "safety_screen_filter",
    "warm_up",
]
