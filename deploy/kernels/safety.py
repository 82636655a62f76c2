"""The compiled safety stage: the screen (``NumpyScreen.clear``, deploy/safety/screen.py), the filter
(``SafetyLayer.filter`` when nothing needs replacing or capping), and the two fused for the healthy RUN tick, reading
a ``loop.PackedState`` buffer.

Each returns a verdict the caller acts on, and writes nothing when it declines: ``deploy.safety`` then runs its
numpy reference from the start (equal results: tests/deploy/test_kernels.py).
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.deploy.kernels.jit import clip, kernel

SCREEN_STALE = 1
SCREEN_BUS = 2
SCREEN_MOTOR_ERROR = 4
SCREEN_FALL = 8
SCREEN_ACTION = 16
SCREEN_JOINT_LIMIT = 32
SCREEN_NONFINITE = 64
SCREEN_TEMPERATURE = 128
SCREEN_IMU = 256
"""Bits of the screen's ``flags``: the enabled triggers, and whether the state carries an IMU."""


@kernel
def safety_screen(
    q: np.ndarray,
    dq: np.ndarray,
    quat: np.ndarray,
    gyro: np.ndarray,
    temperature: np.ndarray,
    joint_fault: np.ndarray,
    motor_error: np.ndarray,
    obs: np.ndarray,
    action: np.ndarray,
    limits: np.ndarray,
    flags: int,
    stale_ok: bool,
    bus_streak_ok: bool,
    height_ok: bool,
    cos_clear: float,
    action_limit: float,
) -> bool:
    """``NumpyScreen.clear`` in one call: True when no enabled trigger can fire this tick (see its docstring).

    limits: (3, n) float64 rows joint-limit low, high, temperature limit. obs: (1, D) or (0, 0) (none); action:
    (1, A) float32/float64 or size 0 (none). stale_ok, bus_streak_ok, height_ok: the scalar tests, done by the
    caller. action_limit: the limit in the action's precision (``NumpyScreen.action_limit32`` / ``action_limit64``).
    """
    if (flags & SCREEN_STALE) and not stale_ok:
        return False
    if flags & SCREEN_BUS:
        if not bus_streak_ok:
            return False
        for i in range(joint_fault.shape[0]):
            if joint_fault[i] != 0:
                return False
    if flags & SCREEN_MOTOR_ERROR:
        for i in range(motor_error.shape[0]):
            if motor_error[i] != 0:
                return False
    has_imu = (flags & SCREEN_IMU) != 0
    if flags & SCREEN_FALL:
        if not height_ok:
            return False
        if has_imu:
            w, x, y, z = quat[0], quat[1], quat[2], quat[3]
            norm2 = w * w + x * x + y * y + z * z
            if 0.0 < norm2 < math.inf and (w * w - x * x - y * y + z * z) / norm2 <= cos_clear:
                return False
    if (flags & (SCREEN_NONFINITE | SCREEN_ACTION)) and action.size > 0:
        for a in action.flat:
            if not abs(a) < action_limit:
                return False
    joint_limit, nonfinite = (flags & SCREEN_JOINT_LIMIT) != 0, (flags & SCREEN_NONFINITE) != 0
    if joint_limit or nonfinite:
        for i in range(q.shape[0]):
            if joint_limit:
                if not (q[i] > limits[0, i] and q[i] < limits[1, i]):
                    return False
            elif not math.isfinite(q[i]):
                return False
            if nonfinite and not math.isfinite(dq[i]):
                return False
    if nonfinite:
        if has_imu:
            # The reference sums Python floats (0 + w + x + y + z): an overflow only sends the tick to the exact check.
            s = 0.0
            for k in range(4):
                s += quat[k]
            g = 0.0
            for k in range(3):
                g += gyro[k]
            if not (math.isfinite(s) and math.isfinite(g)):
                return False
        for o in obs.flat:
            if not math.isfinite(o):
                return False
    if flags & SCREEN_TEMPERATURE:
        for i in range(temperature.shape[0]):
            if temperature[i] >= limits[2, i]:  # NaN (not reported) compares False
                return False
    return True


FILTER_RATE = 1
FILTER_TORQUE = 2
FILTER_HARD = 4
"""Bits of the filter's ``flags``: rate limit on, torque cap on, final hard clip needed (soft not inside hard)."""


@kernel
def safety_filter(
    src: np.ndarray, qm: np.ndarray, dqm: np.ndarray, work: np.ndarray, const: np.ndarray, prev: np.ndarray, flags: int
) -> bool:
    """SafetyLayer.filter when nothing needs replacing or capping; False (nothing written) otherwise.

    src (5, n): the command's q, dq, kp, kd, tau (may be ``work[:5]`` itself). qm, dqm (n,): measured state. work
    (7, n): receives the filtered command (rows 0–4) and the state (rows 5, 6). const (29, n) float64 rows:
    0–6 bounds (|x| < bound: inf ×5, 10³, 10⁴), 7–11 soft lo, 12–16 soft hi, 17–21 hard lo, 22–26 hard hi (used
    with FILTER_HARD only), 27 rate, 28 torque cap. prev (n,): previous filtered target, updated on success.

    False when any command field is not finite, a measurement is unusable (|q| ≥ 10³ rad, |dq| ≥ 10⁴ rad/s, NaN)
    or the torque estimate exceeds the cap on some joint: the caller then runs the reference filter from the start
    (this kernel wrote nothing).
    """
    n = src.shape[1]
    rate, torque = (flags & FILTER_RATE) != 0, (flags & FILTER_TORQUE) != 0
    # Pass 1: decide. Pass 2 (only if every joint passes) writes the same values.
    for commit in range(2):
        for i in range(n):
            m_q, m_dq = qm[i], dqm[i]
            if not (abs(m_q) < const[5, i] and abs(m_dq) < const[6, i]):
                return False
            v0, v1, v2, v3, v4 = src[0, i], src[1, i], src[2, i], src[3, i], src[4, i]
            if not (abs(v0) < const[0, i] and abs(v1) < const[1, i] and abs(v2) < const[2, i]):
                return False
            if not (abs(v3) < const[3, i] and abs(v4) < const[4, i]):
                return False
            v0 = clip(v0, const[7, i], const[12, i])
            v1 = clip(v1, const[8, i], const[13, i])
            v2 = clip(v2, const[9, i], const[14, i])
            v3 = clip(v3, const[10, i], const[15, i])
            v4 = clip(v4, const[11, i], const[16, i])
            if rate:
                p, r = prev[i], const[27, i]
                v0 = clip(v0, p - r, p + r)
            if torque:
                # τ̂ = kp·(q* − q) + kd·(dq* − dq) + τ, in the reference's order: (P + D) + τ.
                t = v2 * (v0 - m_q) + v3 * (v1 - m_dq)
                t = t + v4
                if abs(t) > const[28, i]:
                    return False
            if flags & FILTER_HARD:
                v0 = clip(v0, const[17, i], const[22, i])
                v1 = clip(v1, const[18, i], const[23, i])
                v2 = clip(v2, const[19, i], const[24, i])
                v3 = clip(v3, const[20, i], const[25, i])
                v4 = clip(v4, const[21, i], const[26, i])
            if commit:
                work[0, i], work[1, i], work[2, i], work[3, i], work[4, i] = v0, v1, v2, v3, v4
                work[5, i], work[6, i] = m_q, m_dq
                prev[i] = v0
    return True


PACKED_LAYOUT = (
    "float64 (5n + 10): q n | dq n | imu_quat 4 | imu_gyro 3 | tau_est n | temperature n | joint_stamp n | "
    "imu_accel 3; then motor_error u32 n; joint_fault u8 n; wireless_remote u8 40"
)
"""The bytes of a ``loop.PackedState`` buffer as :func:`safety_screen_filter` reads them (n joints)."""


@kernel
def safety_screen_filter(
    packed: np.ndarray,
    obs: np.ndarray,
    action: np.ndarray,
    block: np.ndarray,
    flags: int,
    stale_ok: bool,
    bus_streak_ok: bool,
    cos_clear: float,
    action_limit: float,
    src: np.ndarray,
    filter_flags: int,
) -> int:
    """:func:`safety_screen` then, when it passes, :func:`safety_filter` of ``src``: the healthy RUN tick's safety
    stage in one call with five arrays (each array argument costs ~0.1 µs to pass). Returns 0: the screen failed
    (nothing written); 1: the screen passed, the filter declined (nothing written); 2: both passed (the work rows
    hold the filtered command, the previous target is updated).

    packed: the state's bytes in ``PACKED_LAYOUT`` (uint8, 8-byte aligned). block (40, n) float64: rows 0–6 the
    filter's ``work``, row 7 its ``prev``, rows 8–10 the screen's ``limits``, rows 11–39 the filter's ``const``.
    No base height (the height test cannot fire). The other arguments are the two kernels' own.
    """
    n = block.shape[1]
    m = 8 * (5 * n + 10)
    f64 = packed[:m].view(np.float64)
    motor_error = packed[m : m + 4 * n].view(np.uint32)
    joint_fault = packed[m + 4 * n : m + 5 * n]
    q, dq = f64[:n], f64[n : 2 * n]
    quat, gyro = f64[2 * n : 2 * n + 4], f64[2 * n + 4 : 2 * n + 7]
    temperature = f64[3 * n + 7 : 4 * n + 7]
    if not safety_screen(q, dq, quat, gyro, temperature, joint_fault, motor_error, obs, action, block[8:11], flags,
                         stale_ok, bus_streak_ok, True, cos_clear, action_limit):  # fmt: skip
        return 0
    if safety_filter(src, q, dq, block[:7], block[11:], block[7], filter_flags):
        return 2
    return 1
