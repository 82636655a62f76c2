"""Compile (or load from the cache) every kernel of the tick before it runs: :func:`warm_up`, called by the daemon's
runtime at load, before arming, so no tick ever compiles (tests/deploy/test_importers.py checks each kernel the
tick calls from Python has a signature after a load)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from g1stack.deploy.kernels.decode import decode
from g1stack.deploy.kernels.jit import AVAILABLE
from g1stack.deploy.kernels.lowcmd import warm_up_encode
from g1stack.deploy.kernels.monitors import frozen_streaks
from g1stack.deploy.kernels.observation import observation
from g1stack.deploy.kernels.safety import safety_filter, safety_screen, safety_screen_filter
from g1stack.deploy.kernels.telemetry import blackbox_row


def warm_up() -> None:
    """Compile (or load from the cache) every kernel for the argument types the tick passes. Call before arming."""
    if not AVAILABLE:
        return
    n, f, a = 2, 4, 2

    def z(*shape: int, dtype: npt.DTypeLike = np.float64) -> np.ndarray:
        return np.zeros(shape, dtype=dtype)

    idx = z(n, dtype=np.int64)
    observation(z(n), z(n), z(4), z(3), 1, idx, z(64), z(0, 4), 0, z(1, a, dtype=np.float32),
                z(1, 5, dtype=np.int64), z(64), 0, z(3, dtype=np.int64), z(1, f, dtype=np.float32))  # fmt: skip
    decode(z(1, f, dtype=np.float32), z(1, a, dtype=np.float32), z(1, a, dtype=np.float32), z(a + n), z(2, a), idx,
           z(5, n), z(4, n))  # fmt: skip
    for action in (z(1, a, dtype=np.float32), z(1, a)):
        safety_screen(z(n), z(n), z(4), z(3), z(n), z(n, dtype=np.uint8), z(n, dtype=np.uint32),
                      z(1, f, dtype=np.float32), action, z(3, n), 0, True, True, True, 0.0, 1.0)  # fmt: skip
    work = z(7, n)
    for action in (z(1, a, dtype=np.float32), z(1, a)):
        safety_screen_filter(np.zeros(8 * (5 * n + 10) + 5 * n + 40, dtype=np.uint8), z(1, f, dtype=np.float32),
                             action, z(40, n), 0, True, True, 0.0, 1.0, z(40, n)[:5], 0)  # fmt: skip
    safety_filter(work[:5], z(n), z(n), work, z(29, n), z(n), 0)
    safety_filter(z(5, n), z(n), z(n), work, z(29, n), z(n), 0)
    from g1stack.deploy.telemetry import SCALAR_DTYPE  # deploy.telemetry does not import this module

    blackbox_row(np.zeros(2, dtype=SCALAR_DTYPE), 0, 0.0, 0, 0, 0, 0.0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0,
                 z(2, 7 * n + 7), np.zeros(8 * (5 * n + 10) + 5 * n + 40, dtype=np.uint8), z(5, n),
                 z(2, f, dtype=np.float32), z(1, f, dtype=np.float32), z(2, a, dtype=np.float32),
                 z(1, a, dtype=np.float32))  # fmt: skip
    frozen_streaks(z(n), z(n), z(n), z(n, dtype=np.bool_), z(n), z(n, dtype=np.int64))
    warm_up_encode()
