"""Admission: what a loaded policy must show before the daemon lets it arm, beyond its contract.

The contract checks (``policy_runtime``) say whether a policy *fits the robot*; this says whether it *fits the
period*: its inference is timed at load and a policy whose p99 exceeds ``policy.max_warmup_fraction`` (0.5) of the
policy period is refused, naming the figure (``errors.PolicyTooSlow``). A policy 1.5× slower than its period
would otherwise run at the wrong rate, overrunning every tick, with nothing but the writer's watchdog to notice.

Half the period leaves the other half for the tick's own work (observation, safety, the blackbox row: ~0.05 ms
measured), for scheduling jitter and for a machine busier than at load.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from g1stack.contract.timing_stats import median_p99
from g1stack.deploy.errors import PolicyTooSlow

ADMISSION_RUNS = 50
"""Inference calls timed at load (after the runtime's own warm-up runs): ~1 ms for a BeyondMimic-sized MLP."""


def check_inference_time(
    runtime: Any, period_s: float, fraction: float, *, runs: int = ADMISSION_RUNS
) -> dict[str, float]:
    """Time ``runs`` inferences of ``runtime`` (``PolicyRuntime.time_inference``); raise PolicyTooSlow when their p99
    is more than ``fraction`` × ``period_s``. Returns the figures (``median_ms``, ``p99_ms``, ``max_ms``,
    ``limit_ms``) for the session log. ``fraction`` 1.0 or more: timed and reported, never refused."""
    durations = np.asarray(runtime.time_inference(runs), dtype=np.float64)
    figures = median_p99(durations * 1e9, "ms")  # s → ns, the summary's input unit
    p99 = figures["p99_ms"] * 1e-3
    figures.update(
        {
            "max_ms": float(durations.max()) * 1e3,
            "limit_ms": fraction * period_s * 1e3,
            "runs": float(durations.size),
        }
    )
    if fraction < 1.0 and p99 > fraction * period_s:
        raise PolicyTooSlow(getattr(runtime, "path", "<policy>"), p99, period_s, fraction, int(durations.size))
    return figures
