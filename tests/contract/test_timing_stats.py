"""contract.timing_stats.median_p99: the benchmarks' one summary of durations."""

from __future__ import annotations

import numpy as np
import pytest

from g1stack.contract.timing_stats import median_p99


def test_hand_worked_median_and_p99_in_each_unit() -> None:
    ns = [1000, 2000, 3000]  # p99 by linear interpolation: rank 0.99·2 = 1.98 → 2000 + 0.98·1000 = 2980 ns
    assert median_p99(ns, "us") == pytest.approx({"median_us": 2.0, "p99_us": 2.98})
    assert median_p99(ns, "ms") == pytest.approx({"median_ms": 0.002, "p99_ms": 0.00298})
    assert median_p99(np.arange(1, 101) * 1e3, "us", prefix="tick_") == pytest.approx(
        {"tick_median_us": 50.5, "tick_p99_us": 99.01}  # 1…100 µs: median 50.5, p99 at rank 98.01 → 99.01
    )


@pytest.mark.parametrize(("ns", "unit", "message"), [([1.0], "min", "unit 'min'"), ([], "us", "no samples")])
def test_bad_input_is_refused(ns: list[float], unit: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        median_p99(ns, unit)
