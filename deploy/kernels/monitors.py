"""The compiled loop monitor: the frozen-encoder streaks of ``monitors.LoopMonitors`` in one call (its numpy
reference beside it there; tests/deploy/test_monitors.py compares the two).
"""

from __future__ import annotations

import numpy as np

from g1stack.deploy.kernels.jit import kernel


@kernel
def frozen_streaks(
    target: np.ndarray, q: np.ndarray, prev_q: np.ndarray, driven: np.ndarray, min_error: np.ndarray,
    streak: np.ndarray,
) -> int:  # fmt: skip
    """``monitors.LoopMonitors._frozen_reference`` in one call: per joint, ``streak += 1`` where the joint is driven
    (kp > 0), ``|target − q| ≥ min_error`` and ``q == prev_q`` exactly, else ``streak = 0`` (NaN: 0, as numpy's
    comparisons); then ``prev_q ← q``. Returns the longest streak. Shapes: (n,) each; streak int64."""
    best = 0
    for i in range(q.shape[0]):
        qi = q[i]
        if driven[i] and abs(target[i] - qi) >= min_error[i] and qi == prev_q[i]:
            streak[i] += 1
        else:
            streak[i] = 0
        if streak[i] > best:
            best = streak[i]
        prev_q[i] = qi
    return best
