"""Numpy calls without numpy's Python dispatch, shared by the per-tick code of the safety layer.

The layer runs once per policy tick on a hard deadline; a numpy convenience function costs 1–2 µs of Python before
its ufunc runs. These are the same operations, as the ufunc calls themselves, with the same results.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

F64 = np.dtype(np.float64)
"""float64, compared by identity (``a.dtype is F64``: numpy keeps one dtype object per builtin type)."""
F32 = np.dtype(np.float32)
"""float32, compared by identity."""

max_of = np.maximum.reduce
"""max of a 1-D array without np.max's Python dispatch; NaN propagates."""

ZERO_BYTE, ONE_BYTE = b"\x00", b"\x01"
"""Bytes of False / True in a bool mask: ``mask.tobytes().strip(ZERO_BYTE)`` is empty exactly when nothing is set
(~0.1 µs, against ~0.3 µs for np.count_nonzero and ~1 µs for mask.any()); the same works for integer arrays, and
``mask.tobytes().strip(ONE_BYTE)`` is empty exactly when everything is set."""


def _clip_ufunc() -> Callable[..., object]:
    """The ufunc np.clip dispatches to (np._core.umath in numpy 2, np.core.umath in 1.x); np.clip if neither exists."""
    ufunc: Callable[..., object] | None = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", None)
    if ufunc is None:
        try:
            ufunc = np.core.umath.clip  # type: ignore[attr-defined]
        except AttributeError:
            ufunc = np.clip
    return ufunc


_CLIP = _clip_ufunc()


def clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: np.ndarray) -> None:
    """``np.clip(x, lo, hi, out=out)`` as the one ufunc call np.clip makes: same result (NaN propagates), without
    its ~2 µs Python dispatch. Requires lo ≤ hi."""
    _CLIP(x, lo, hi, out=out)
