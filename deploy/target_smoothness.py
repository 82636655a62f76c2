"""How smooth a policy's joint targets are: what chatters on a real robot shows up here first.

Computed from the commanded targets q* of the RUN ticks (the blackbox's ``cmd_q``): the per-tick change |Δq*|
(mean, p99, the largest single jump) and the share of the target-rate energy above ``HIGH_HZ``. Reported by every
sim2sim run and by ``g1stack eval`` of a velocity-commanded policy.
"""

from __future__ import annotations

import numpy as np

HIGH_HZ = 5.0
"""Above this frequency the target-rate energy counts as chatter, Hz."""


def smoothness(cmd_q: np.ndarray, control_dt: float) -> dict[str, float | None]:
    """|Δq*| per tick of the commanded targets (T, J), rad: mean, p99, max, and the share of Δq* energy above
    HIGH_HZ."""
    if cmd_q.shape[0] < 3:
        return {"mean_rad_per_tick": None, "p99_rad_per_tick": None, "max_rad": None, "share_above_5_hz": None}
    d = np.diff(cmd_q, axis=0)
    spectrum = np.abs(np.fft.rfft(d - d.mean(axis=0), axis=0)) ** 2
    freq = np.fft.rfftfreq(d.shape[0], control_dt)
    total = float(spectrum.sum())
    return {
        "mean_rad_per_tick": float(np.abs(d).mean()),
        "p99_rad_per_tick": float(np.percentile(np.abs(d), 99)),
        "max_rad": float(np.abs(d).max()),
        "share_above_5_hz": float(spectrum[freq > HIGH_HZ].sum() / total) if total > 0 else 0.0,
    }
