"""The compiled observation (one frame, history 1): fill the runtime's inputs from a RobotState and write the policy's
observation from a program of opcodes, one per term.

The ops are those of ``contract.obs_terms.COMPILED_OPS``, each implemented once, here; deploy builds a policy's program
from its terms' declarations (``ObsTermDef.compiled``, ``deploy.policy_runtime``). Bit for bit the ObsBuilder's
result (tests/deploy/test_kernels.py, tests/deploy/test_obs_compiled.py).
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping

import numpy as np

from g1stack.contract.obs_terms import motion_anchor_ori_b_floats
from g1stack.contract.rotations import projected_gravity_floats
from g1stack.deploy.kernels.jit import clip, inline_kernel, kernel

# The ops of contract.obs_terms.COMPILED_OPS, each implemented once, here; deploy builds a policy's program from its
# terms' declarations (ObsTermDef.compiled). The two rotation ops compile the contract's own float functions.

OBS_COPY = 0
"""Opcode: copy ``size`` float64 inputs from ``inp[src:]``."""
OBS_MINUS_DEFAULT = 1
"""Opcode: ``inp[src + k] − default_pos[k]``."""
OBS_COPY_F32 = 2
"""Opcode: the "copy" op of the float32 last action (its own array), widened."""
OBS_PROJECTED_GRAVITY = 3
"""Opcode: ``rotations.projected_gravity_floats`` of the quaternion at ``inp[src:src + 4]``."""
OBS_ANCHOR_ORI = 4
"""Opcode: ``obs_terms.motion_anchor_ori_b_floats``; robot quaternion at ``inp[src:]``, reference at ``inp[aux:]``."""

OBS_OPS: Mapping[str, int] = types.MappingProxyType(
    {
        "copy": OBS_COPY,  # OBS_COPY_F32 where the input is the float32 last action
        "minus_default": OBS_MINUS_DEFAULT,
        "projected_gravity": OBS_PROJECTED_GRAVITY,
        "motion_anchor_ori_b": OBS_ANCHOR_ORI,
        "tabulated": OBS_COPY,  # from the term's columns of the motion table, tabulated at load
    }
)
"""Opcode of each op of ``contract.obs_terms.COMPILED_OPS`` (tests/deploy/test_obs_compiled.py: the same ops)."""

OBS_OPCODES = frozenset({OBS_COPY, OBS_MINUS_DEFAULT, OBS_COPY_F32, OBS_PROJECTED_GRAVITY, OBS_ANCHOR_ORI})
"""Every opcode :func:`observation` implements."""

# inline="always": numba inlines these into observation (as the expressions written there once were, ~1 µs per call).
_projected_gravity = inline_kernel(projected_gravity_floats)
_anchor_ori = inline_kernel(motion_anchor_ori_b_floats)


@inline_kernel
def _emit(out: np.ndarray, c: int, v: float, const: np.ndarray, j: int, do_clip: bool, do_scale: bool) -> None:
    """Clip, scale and store observation element ``c`` (const: [default_pos j | scale F | lo F | hi F]). The store
    casts to out's dtype: float32 in the tick (round to nearest, as np.float32), float64 for the raw values."""
    f = out.shape[1]
    if do_clip:
        v = clip(v, const[j + f + c], const[j + 2 * f + c])
    if do_scale:
        v = v * const[j + c]
    out[0, c] = v


@kernel
def observation(
    q_src: np.ndarray,
    dq_src: np.ndarray,
    quat_src: np.ndarray,
    gyro_src: np.ndarray,
    imu_mode: int,
    index: np.ndarray,
    inp: np.ndarray,
    table: np.ndarray,
    tick: int,
    last_action: np.ndarray,
    prog: np.ndarray,
    const: np.ndarray,
    flags: int,
    waist: np.ndarray,
    out: np.ndarray,
) -> None:
    """Fill the runtime's inputs from a RobotState and write the observation (one frame, history 1).

    q_src, dq_src: backend order, (nb,); quat_src (4,), gyro_src (3,). imu_mode: 1 copy the IMU, 0 write NaN (a
    state without IMU data), −1 leave it (the policy reads no IMU input). index: policy joint j reads backend column
    index[j], (J,). inp: the runtime's float64 inputs [q J | dq J | quat 4 | gyro 3 | velocity 3 | motion row W].
    table: motion rows (K, W) (K = 0: none); row min(tick, K − 1) is copied into the motion row. last_action:
    (1, A) float32. prog: (T, 5) int64 rows (opcode, frame column, size, src, aux). const: float64
    [default_pos J | scale F | lo F | hi F]. flags: bit 0 clip, bit 1 scale, bit 2 torso anchor: the last 4 inputs
    get the torso orientation, the IMU's carried up the waist (contract.torso_kinematics.torso_quat_w_floats, the
    same operations), from the waist angles at q columns waist (3,) int64 (yaw, roll, pitch; −1: locked at 0).
    out: (1, F) float32 (float64: the raw values, unrounded, as tests/deploy/test_obs_compiled.py reads them).
    """
    j = index.shape[0]
    for k in range(j):
        c = index[k]
        inp[k] = q_src[c]
        inp[j + k] = dq_src[c]
    qo = 2 * j
    if imu_mode == 1:
        for k in range(4):
            inp[qo + k] = quat_src[k]
        for k in range(3):
            inp[qo + 4 + k] = gyro_src[k]
    elif imu_mode == 0:
        for k in range(7):
            inp[qo + k] = np.nan
    rows = table.shape[0]
    if rows > 0:
        r = tick if tick < rows - 1 else rows - 1
        mo = qo + 10
        for k in range(table.shape[1]):
            inp[mo + k] = table[r, k]
    if (flags & 4) != 0:
        yaw = inp[waist[0]] if waist[0] >= 0 else 0.0
        roll = inp[waist[1]] if waist[1] >= 0 else 0.0
        pitch = inp[waist[2]] if waist[2] >= 0 else 0.0
        hy, hr, hp = 0.5 * yaw, 0.5 * roll, 0.5 * pitch
        cy, sy, cr, sr = math.cos(hy), math.sin(hy), math.cos(hr), math.sin(hr)
        cp, sp = math.cos(hp), math.sin(hp)
        pw, px, py, pz = inp[qo], inp[qo + 1], inp[qo + 2], inp[qo + 3]
        # torso_kinematics._compose_quat: ⊗ yaw about z, ⊗ roll about x, ⊗ pitch about y
        w1, x1, y1, z1 = pw * cy - pz * sy, px * cy + py * sy, py * cy - px * sy, pw * sy + pz * cy
        w2, x2, y2, z2 = w1 * cr - x1 * sr, w1 * sr + x1 * cr, y1 * cr + z1 * sr, z1 * cr - y1 * sr
        n_in = inp.shape[0]
        inp[n_in - 4] = w2 * cp - y2 * sp
        inp[n_in - 3] = x2 * cp - z2 * sp
        inp[n_in - 2] = w2 * sp + y2 * cp
        inp[n_in - 1] = z2 * cp + x2 * sp
    f = out.shape[1]
    do_clip, do_scale = (flags & 1) != 0, (flags & 2) != 0
    so, lo_o, hi_o = j, j + f, j + 2 * f
    for t in range(prog.shape[0]):
        kind, col, size, src, aux = prog[t, 0], prog[t, 1], prog[t, 2], prog[t, 3], prog[t, 4]
        if kind == OBS_PROJECTED_GRAVITY:
            g0, g1, g2 = _projected_gravity((inp[src], inp[src + 1], inp[src + 2], inp[src + 3]))
            _emit(out, col, g0, const, j, do_clip, do_scale)
            _emit(out, col + 1, g1, const, j, do_clip, do_scale)
            _emit(out, col + 2, g2, const, j, do_clip, do_scale)
        elif kind == OBS_ANCHOR_ORI:
            r = _anchor_ori(
                (inp[src], inp[src + 1], inp[src + 2], inp[src + 3]),
                (inp[aux], inp[aux + 1], inp[aux + 2], inp[aux + 3]),
            )
            _emit(out, col, r[0], const, j, do_clip, do_scale)
            _emit(out, col + 1, r[1], const, j, do_clip, do_scale)
            _emit(out, col + 2, r[2], const, j, do_clip, do_scale)
            _emit(out, col + 3, r[3], const, j, do_clip, do_scale)
            _emit(out, col + 4, r[4], const, j, do_clip, do_scale)
            _emit(out, col + 5, r[5], const, j, do_clip, do_scale)
        else:
            for k in range(size):
                if kind == OBS_COPY:
                    v = inp[src + k]
                elif kind == OBS_MINUS_DEFAULT:
                    v = inp[src + k] - const[k]
                else:  # OBS_COPY_F32
                    v = np.float64(last_action[0, k])
                c = col + k  # _emit written out: most elements pass here, and a call here cost ~1 µs a tick
                if do_clip:
                    v = clip(v, const[lo_o + c], const[hi_o + c])
                if do_scale:
                    v = v * const[so + c]
                out[0, c] = v
