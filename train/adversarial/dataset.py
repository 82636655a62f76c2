"""AMP's motion data: an unstructured set of clips, seen by the discriminator as transitions (Φ(s), Φ(s')).

No phase and no clip selection (the notes): a sample draws clip c with probability w_c (the env's normalised
``motion_weights``), then a uniform frame k of it with k + 1 still in the clip, and returns the concatenation of
Φ at rows k and k + 1 of the clip resampled to the control rate, so a data transition spans exactly one policy step.
Φ is computed once for every row at construction (one (R, D) table); a sample is two gathers.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from g1stack.train.adversarial.features import amp_features
from g1stack.train.env.reference import ReferenceMotions


class TransitionSource(Protocol):
    """Where AMP's positive samples come from."""

    feature_dim: int
    """Length of Φ(s) (a transition is 2·feature_dim long)."""

    def sample(self, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``k`` data transitions (Φ(s), Φ(s')), float32 on the CPU. Shape: (k, 2·feature_dim)."""
        ...


class MotionTransitions:
    """Transitions of the reference clips of a TrackingEnv.

    Args:
        reference: the env's clip table (every clip at the control rate, with its sampling weight).
        root_body, end_effectors: indices into the tracked bodies (``TrackedBodies``).
        velocities: Φ with its velocity features (False: the notes' ablation).
    """

    def __init__(
        self, reference: ReferenceMotions, root_body: int, end_effectors: np.ndarray, *, velocities: bool = True
    ) -> None:
        ticks = reference.num_ticks
        short = [c.name for c, t in zip(reference.clips, ticks, strict=True) if t < 2]
        if short:
            raise ValueError(f"AMP needs clips of at least 2 frames to form transitions; too short: {short}")
        clip_of_row = np.repeat(np.arange(reference.num_clips), ticks)
        tick_of_row = np.arange(int(ticks.sum())) - np.repeat(reference.offsets, ticks)
        table = amp_features(reference.state(clip_of_row, tick_of_row), root_body, end_effectors, velocities=velocities)
        self.table = torch.from_numpy(table.astype(np.float32))
        """Φ of every row of the packed clip table. Shape: (R, feature_dim)."""
        self.feature_dim = int(table.shape[1])
        self.weights = torch.from_numpy(reference.weights.astype(np.float64))
        """Sampling probability per clip. Shape: (K,)."""
        self._offsets = torch.from_numpy(reference.offsets)
        self._last_start = torch.from_numpy(ticks - 2)  # a transition starts at tick 0 … T − 2

    def sample(self, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``k`` transitions: clip by weight, then a uniform start tick. Shape: (k, 2·feature_dim)."""
        clips = torch.multinomial(self.weights, int(k), replacement=True, generator=generator)
        u = torch.rand(int(k), generator=generator, dtype=torch.float64)
        start = torch.floor(u * (self._last_start[clips] + 1).double()).long()
        rows = self._offsets[clips] + start
        return torch.cat([self.table[rows], self.table[rows + 1]], dim=1)


class ArrayTransitions:
    """A fixed set of transitions, sampled uniformly (tests, toy problems, features computed elsewhere).

    Args:
        transitions: rows (Φ(s), Φ(s')). Shape: (M, 2·feature_dim).
    """

    def __init__(self, transitions: np.ndarray | torch.Tensor) -> None:
        data = torch.as_tensor(transitions, dtype=torch.float32)
        if data.ndim != 2 or data.shape[0] < 1 or data.shape[1] % 2:
            raise ValueError(f"transitions must have shape (M >= 1, 2·D), got {tuple(data.shape)}")
        self.data = data
        self.feature_dim = data.shape[1] // 2

    def sample(self, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
        return self.data[torch.randint(self.data.shape[0], (int(k),), generator=generator)]
