"""The compiled blackbox row: one whole row of a RUN tick (``loop.PolicyTick``) written in one call, as numpy's
assignments write it (tests/deploy/test_loop.py compares the two).
"""

from __future__ import annotations

import numpy as np

from g1stack.deploy.kernels.jit import kernel


@kernel
def blackbox_row(
    scalars: np.ndarray,
    i: int,
    t: float,
    tick: int,
    mode: int,
    seq: int,
    state_age: float,
    verdict: int,
    verdict_action: int,
    lateness: float,
    t_obs: float,
    t_inference: float,
    t_safety: float,
    t_tick: float,
    overrun: bool,
    ref_frame: int,
    wide: np.ndarray,
    packed: np.ndarray,
    cmd: np.ndarray,
    obs_col: np.ndarray,
    obs: np.ndarray,
    action_col: np.ndarray,
    action: np.ndarray,
) -> None:
    """One whole blackbox row of a RUN tick (``loop.PolicyTick``): what fourteen scalar writes and four row copies
    write, in one call.

    scalars: ``Blackbox.scalars`` (the fields of ``telemetry.SCALAR_FIELDS``); i: the row. wide (N, 7n + 7):
    ``Blackbox.wide``, row i receives the state's first 2n + 7 float64 values (q, dq, imu_quat, imu_gyro of
    ``packed``, a ``PACKED_LAYOUT`` buffer) and the (5, n) command block ``cmd``. obs_col (N, D) / action_col (N, A)
    float32 receive obs (1, D) and action (1, A) float32. Values are stored as numpy's assignment stores them (float64
    → float32 rounded to nearest).
    """
    row = scalars[i]
    row.t = t
    row.tick = tick
    row.mode = mode
    row.seq = seq
    row.state_age = state_age
    row.verdict = verdict
    row.verdict_action = verdict_action
    row.lateness = lateness
    row.t_obs = t_obs
    row.t_inference = t_inference
    row.t_safety = t_safety
    row.t_tick = t_tick
    row.overrun = overrun
    row.ref_frame = ref_frame
    n = cmd.shape[1]
    k = 2 * n + 7
    f64 = packed[: 8 * k].view(np.float64)
    for c in range(k):
        wide[i, c] = f64[c]
    for r in range(5):
        for c in range(n):
            wide[i, k + r * n + c] = cmd[r, c]
    for c in range(obs.shape[1]):
        obs_col[i, c] = obs[0, c]
    for c in range(action.shape[1]):
        action_col[i, c] = action[0, c]
