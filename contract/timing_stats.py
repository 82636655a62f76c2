"""Median and p99 of measured durations: the one summary every benchmark and report in g1stack prints.

numpy only. The 99th percentile is numpy's default (linear interpolation between the two nearest ranks).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

NS_PER_UNIT = {"ns": 1.0, "us": 1e3, "ms": 1e6, "s": 1e9}
"""Nanoseconds in one unit of each name the summaries use."""


def median_p99(ns: np.ndarray | Sequence[float], unit: str = "us", *, prefix: str = "") -> dict[str, float]:
    """``{prefix}median_{unit}`` and ``{prefix}p99_{unit}`` of durations given in nanoseconds. Shape: (K,) → 2 keys.

    E.g. ``median_p99([1000, 2000, 3000], "us")`` → ``{"median_us": 2.0, "p99_us": 2.98}``. ValueError for an
    unknown unit or no samples.
    """
    if unit not in NS_PER_UNIT:
        raise ValueError(f"unit {unit!r}: one of {', '.join(NS_PER_UNIT)}")
    values = np.asarray(ns, dtype=np.float64)
    if values.size == 0:
        raise ValueError("median_p99 of no samples")
    scale = NS_PER_UNIT[unit]
    return {
        f"{prefix}median_{unit}": float(np.median(values)) / scale,
        f"{prefix}p99_{unit}": float(np.percentile(values, 99)) / scale,
    }
