"""A deploy-side caller that uses contract.motion's resampler as typed: the checker must accept it."""

from __future__ import annotations

import numpy as np

from g1stack.contract.motion import resample_times


def control_times(num_frames: int) -> np.ndarray:
    """Source frame positions (fractional) of a 30 fps clip sampled on a 50 Hz control grid."""
    return resample_times(num_frames, 30.0, 50.0)
