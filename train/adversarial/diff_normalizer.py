"""ADD's per-feature normalisation of Δ: divide by the running mean of |Δ| (MimicKit's ``DiffNormalizer``).

Not a z-score: Δ's ideal is exactly 0 and the zero vector must stay the zero vector after normalising, so there is
no mean to subtract; dividing each feature by its typical magnitude puts a 1 cm body-position error and a 0.1 rad/s
joint-velocity error on comparable scales before the discriminator (and its gradient penalty) sees them.
"""

from __future__ import annotations

import torch
from torch import nn


class DiffNormalizer(nn.Module):
    """``forward(x) = x / max(mean|x|, min_diff)`` per feature, over every sample recorded so far.

    Args:
        dim: feature count.
        min_diff: floor of the divisor, in each feature's units (MimicKit: 1e-4), so a feature that is always 0
            (nothing to normalise) is not blown up.

    Buffers (in ``state_dict``): ``mean_abs`` (float64, so a long run's running mean does not drift; starts at 1:
    the identity before any data) and ``count`` (float64, samples merged). Statistics change only in :meth:`update`.
    """

    mean_abs: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int, min_diff: float = 1e-4) -> None:
        super().__init__()
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(f"DiffNormalizer dim must be an integer >= 1, got {dim!r}")
        if not min_diff > 0.0:
            raise ValueError(f"DiffNormalizer min_diff must be > 0, got {min_diff}")
        self.min_diff = float(min_diff)
        self.register_buffer("mean_abs", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise. Shape: (B, dim) → (B, dim)."""
        return x / self.mean_abs.clamp_min(self.min_diff).to(x.dtype)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch into the running mean of |x|: mean ← (n·mean + m·mean_b) / (n + m). Shape: (M, dim).

        The first batch replaces the prior of 1 exactly (n = 0).
        """
        m = x.shape[0]
        if m == 0:
            return
        batch = x.detach().abs().double().mean(dim=0)
        n = self.count.item()
        self.mean_abs.copy_((n * self.mean_abs + m * batch) / (n + m))
        self.count.fill_(n + m)
