"""Where the safety layer's per-joint arrays live: the one (40, n) float64 block, by named rows, and the test that a
command's fields are consecutive rows of one block.

The compiled kernels take arrays, and each array argument costs ~0.1 µs to pass, so the fused kernel
(``kernels.safety_screen_filter``) takes everything per-joint the screen and the filter read or write as ONE
(ROWS, n) array. Its rows, by name (n = number of joints, in the backend's order):

=====  ==================  ====================================================================  ===============
rows   name                holds                                                                 written by
=====  ==================  ====================================================================  ===============
0–4    COMMAND             the command being filtered: q*, dq*, kp, kd, τ (JointCommand order)   filter, kernels
5–6    MEASURED            the measured q, dq the torque estimate uses                           filter, kernels
7      Row.PREV_TARGET     the previous filtered target, rad (the rate limit's origin)            filter, kernels
8–9    Row.JOINT_LIMIT_*   the joint-limit trigger's window: hard range ∓ margin, rad             screen (once)
10     TEMPERATURE_LIMIT   max_temperature_c per joint, °C                                        screen (once)
11–17  BOUNDS              |x| < bound for rows 0–6: inf ×5, STATE_Q_BOUND, STATE_DQ_BOUND         filter (once)
18–22  SOFT_LOW            lower clip of each COMMAND row (soft limit, −velocity, 0, 0, −cap)     filter (once)
23–27  SOFT_HIGH           upper clip (soft limit, velocity, kp_max, kd_max, cap)                 filter (once)
28–32  HARD_LOW            the final clip's lower bounds (hard limit, −velocity, 0, 0, −effort)   filter (once)
33–37  HARD_HIGH           the final clip's upper bounds (hard limit, velocity, kp_max, ...)      filter (once)
38     Row.RATE            max_target_rate per joint, rad/tick                                    filter (once)
39     Row.TORQUE_CAP      the torque cap per joint, N·m                                          filter (once)
=====  ==================  ====================================================================  ===============

Rows 0–6 are ``kernels.safety_filter``'s ``work``, 8–10 ``kernels.safety_screen``'s ``limits``, 11–39
``kernels.safety_filter``'s ``const`` (whose docstring numbers the same rows from 0). "once": filled at
construction, read-only afterwards. The numpy reference code reads the same rows, so a constant exists once.
"""

from __future__ import annotations

import enum

import numpy as np

from g1stack.deploy.safety.ufuncs import F64


class Row(enum.IntEnum):
    """The single rows of the fused block, by index. Each is (n,) float64."""

    Q_TARGET = 0
    """q*, rad."""
    DQ_TARGET = 1
    """dq*, rad/s."""
    KP = 2
    """kp, N·m/rad."""
    KD = 3
    """kd, N·m·s/rad."""
    TAU = 4
    """Feed-forward τ, N·m."""
    Q_MEASURED = 5
    """Measured q, rad (for an unusable joint: the held target)."""
    DQ_MEASURED = 6
    """Measured dq, rad/s (for an unusable joint: 0)."""
    PREV_TARGET = 7
    """The previous filtered q*, rad."""
    JOINT_LIMIT_LOW = 8
    """Lower hard limit − joint_limit_margin, rad: a measured q at or below it trips."""
    JOINT_LIMIT_HIGH = 9
    """Upper hard limit + joint_limit_margin, rad."""
    TEMPERATURE_LIMIT = 10
    """max_temperature_c, °C."""
    RATE = 38
    """max_target_rate, rad/tick."""
    TORQUE_CAP = 39
    """The torque cap, N·m (torque_cap_factor · effort)."""


COMMAND = slice(0, 5)
"""The (5, n) command rows: q*, dq*, kp, kd, τ. The filter's output (``SafetyLayer._out``) is a JointCommand on them."""
TARGETS = slice(0, 2)
"""(q*, dq*), paired with MEASURED: one subtraction gives q* − q and dq* − dq."""
GAINS = slice(2, 4)
"""(kp, kd)."""
MEASURED = slice(5, 7)
"""(q, dq) measured."""
WORK = slice(0, 7)
"""COMMAND and MEASURED: ``kernels.safety_filter``'s ``work``, screened against BOUNDS in one comparison."""
SCREEN_LIMITS = slice(8, 11)
"""Rows JOINT_LIMIT_LOW, JOINT_LIMIT_HIGH, TEMPERATURE_LIMIT: ``kernels.safety_screen``'s ``limits``."""
FILTER_CONST = slice(11, 40)
"""BOUNDS … TORQUE_CAP: ``kernels.safety_filter``'s ``const``."""
BOUNDS = slice(11, 18)
"""|x| < bound for each WORK row: inf for the command fields (= finite), STATE_Q_BOUND, STATE_DQ_BOUND."""
SOFT_LOW = slice(18, 23)
"""The clip's lower bound for each COMMAND row."""
SOFT_HIGH = slice(23, 28)
"""The clip's upper bound for each COMMAND row."""
HARD_LOW = slice(28, 33)
"""The final clip's lower bound for each COMMAND row (the hard JointLimits)."""
HARD_HIGH = slice(33, 38)
"""The final clip's upper bound for each COMMAND row."""
ROWS = 40
"""Rows of the fused block."""


def _check_layout() -> None:
    """The named rows tile [0, ROWS) in the kernels' order (fails at import, loudly, if an edit breaks that)."""
    order = [WORK, slice(Row.PREV_TARGET, Row.PREV_TARGET + 1), SCREEN_LIMITS, FILTER_CONST]
    const = [BOUNDS, SOFT_LOW, SOFT_HIGH, HARD_LOW, HARD_HIGH, slice(Row.RATE, Row.RATE + 1)]
    const.append(slice(Row.TORQUE_CAP, Row.TORQUE_CAP + 1))
    for tiling, start, stop in ((order, 0, ROWS), (const, FILTER_CONST.start, FILTER_CONST.stop)):
        ends = [start] + [s.stop for s in tiling]
        if [s.start for s in tiling] != ends[:-1] or ends[-1] != stop:
            raise AssertionError(f"the safety layer's fused rows do not tile [{start}, {stop}): {tiling}")
    if (COMMAND.stop, MEASURED.start, MEASURED.stop, TARGETS, GAINS) != (5, 5, WORK.stop, slice(0, 2), slice(2, 4)):
        raise AssertionError("COMMAND, MEASURED, TARGETS and GAINS must be the work rows in Row's order")


_check_layout()


class FusedBlock:
    """The (ROWS, n) float64 array and its named views, made once (each writes through to ``array``)."""

    def __init__(self, n: int) -> None:
        self.array = a = np.zeros((ROWS, n))
        """The whole block, as ``kernels.safety_screen_filter`` takes it. Shape: (ROWS, n)."""
        self.work = a[WORK]
        """Shape: (7, n)."""
        self.command = a[COMMAND]
        """Shape: (5, n)."""
        self.targets, self.gains, self.measured = a[TARGETS], a[GAINS], a[MEASURED]
        """Shape: (2, n) each."""
        self.q_target, self.dq_target, self.kp, self.kd, self.tau = (a[r] for r in range(Row.Q_TARGET, Row.TAU + 1))
        """Shape: (n,) each."""
        self.q_measured, self.dq_measured = a[Row.Q_MEASURED], a[Row.DQ_MEASURED]
        """Shape: (n,) each."""
        self.prev_target = a[Row.PREV_TARGET]
        """Shape: (n,)."""
        self.screen_limits = a[SCREEN_LIMITS]
        """Shape: (3, n)."""
        self.joint_limit_low, self.joint_limit_high = a[Row.JOINT_LIMIT_LOW], a[Row.JOINT_LIMIT_HIGH]
        """Shape: (n,) each."""
        self.temperature_limit = a[Row.TEMPERATURE_LIMIT]
        """Shape: (n,)."""
        self.filter_const = a[FILTER_CONST]
        """Shape: (29, n)."""
        self.bounds = a[BOUNDS]
        """Shape: (7, n)."""
        self.soft_low, self.soft_high = a[SOFT_LOW], a[SOFT_HIGH]
        """Shape: (5, n) each."""
        self.hard_low, self.hard_high = a[HARD_LOW], a[HARD_HIGH]
        """Shape: (5, n) each."""
        self.rate, self.torque_cap = a[Row.RATE], a[Row.TORQUE_CAP]
        """Shape: (n,) each."""


# -- a command whose fields are rows of one block ------------------------------------------------------------------


def data_address(a: np.ndarray) -> int:
    """The memory address of ``a``'s first element (``a.__array_interface__["data"][0]``).

    For views of one buffer, two addresses differ by k·strides[0] exactly when the views start k rows apart: how
    ``command_block`` tells that five (n,) arrays are consecutive rows of one (m, n) array.
    """
    address: int = a.__array_interface__["data"][0]
    return address


def command_block(fields: tuple[np.ndarray, ...], shape: tuple[int, ...]) -> np.ndarray | None:
    """The (5, n) float64 view whose rows are ``fields`` (q, dq, kp, kd, tau, in that order), or None.

    ``shape`` is (5, n). The fields must be consecutive rows of one C-contiguous float64 array of n columns (the
    runtime's command block, the safety layer's work array, a mailbox's block). Costs a few µs: callers remember
    the answer per command object (``CommandFilter.source_block``, ``loop.CommandRows``).
    """
    first = fields[0]
    base = first.base if isinstance(first, np.ndarray) else None
    n = shape[1]
    if not (
        isinstance(base, np.ndarray)
        and base.dtype is F64
        and base.ndim == 2
        and base.shape[1] == n
        and base.flags.c_contiguous
    ):
        return None
    origin, step = data_address(base), base.strides[0]
    offset = data_address(first) - origin
    if offset % step or offset < 0:
        return None
    row = offset // step
    if row + len(fields) > base.shape[0]:
        return None
    start = origin + offset
    if all(
        isinstance(f, np.ndarray)
        and f.base is base
        and f.shape == (n,)
        and f.strides == base.strides[1:]
        and data_address(f) == start + k * step
        for k, f in enumerate(fields)
    ):
        return base[row : row + len(fields)]  # a view of our own: keeps its shape whatever happens to base's
    return None
