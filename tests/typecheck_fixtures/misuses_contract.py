"""A deploy-side caller that passes contract.motion's resampler a frame count as text: the checker must refuse it."""

from __future__ import annotations

import numpy as np

from g1stack.contract.motion import resample_times


def control_times(num_frames: str) -> np.ndarray:
    """The same call with ``num_frames`` read from a file and never converted."""
    return resample_times(num_frames, 30.0, 50.0)  # line 12: the misuse
