"""The compiled action decode: finite flags, targets = f64(raw)·scale + offset, the last action, and the (5, nb)
command block, in one call (bit for bit ``PolicyRuntime``'s numpy decode: tests/deploy/test_kernels.py).
"""

from __future__ import annotations

import math

import numpy as np

from g1stack.deploy.kernels.jit import kernel


@kernel
def decode(
    obs: np.ndarray,
    raw: np.ndarray,
    last_action: np.ndarray,
    ext: np.ndarray,
    affine: np.ndarray,
    ext_index: np.ndarray,
    block: np.ndarray,
    fixed: np.ndarray,
) -> int:
    """Finite flags, targets = f64(raw)·scale + offset, last_action = raw, and the (5, nb) command block.

    obs (1, D), raw and last_action (1, A) float32; ext (A + nb,) float64: targets then the backend's default pose;
    affine (2, A): scale, offset; ext_index (nb,): backend joint i commands ext[ext_index[i]]; block (5, nb) rows
    q, dq, kp, kd, tau; fixed (4, nb): dq, kp, kd, tau. Returns bit 0: obs finite, bit 1: raw action finite.
    """
    result = 3
    for k in range(obs.shape[1]):
        if not math.isfinite(obs[0, k]):
            result &= 2
            break
    a = raw.shape[1]
    for k in range(a):
        r = raw[0, k]
        if not math.isfinite(r):
            result &= 1
        ext[k] = np.float64(r) * affine[0, k] + affine[1, k]
        last_action[0, k] = r
    for i in range(block.shape[1]):
        block[0, i] = ext[ext_index[i]]
        for row in range(4):
            block[row + 1, i] = fixed[row, i]
    return result
