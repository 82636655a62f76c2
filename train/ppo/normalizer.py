"""Empirical observation normalisation: running mean and variance over every sample seen (rsl_rl's
``EmpiricalNormalization``), merged batch by batch with Chan et al.'s parallel form of Welford's algorithm.

The statistics accumulate in float64 (a float32 running mean drifts after ~1e7 samples of 4096-env training); the
float32 ``mean`` / ``std`` buffers used by ``forward`` are refreshed after each update.
"""

from __future__ import annotations

import torch
from torch import nn


class EmpiricalNormalizer(nn.Module):
    """``forward(x) = (x - mean) / (std + eps)`` with mean and (population) variance over all samples seen.

    Args:
        shape: feature size (an int, the observation dim) or feature shape.
        eps: added to the standard deviation, in the observation's units; rsl_rl's 1e-2 keeps constant features
            (std 0) from being blown up by 1/std.
        until: stop updating once this many samples have been seen (None: never stop). A batch that starts below
            the limit is merged whole (rsl_rl behaviour).

    Buffers (all in ``state_dict``): ``mean``, ``std`` (float32, shape ``shape``), ``count`` (float64 scalar, samples
    seen), and the float64 accumulators ``mean64`` / ``var64`` so a resumed run continues the exact statistics.
    Updates happen only through :meth:`update`, and only in training mode while not ``frozen``; ``forward`` never
    updates, so evaluating the PPO loss does not move the statistics.
    """

    mean: torch.Tensor
    std: torch.Tensor
    count: torch.Tensor
    mean64: torch.Tensor
    var64: torch.Tensor

    def __init__(self, shape: int | tuple[int, ...], eps: float = 1e-2, until: int | None = None) -> None:
        super().__init__()
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        if not shape or any(s <= 0 for s in shape):
            raise ValueError(f"EmpiricalNormalizer shape must be positive sizes, got {shape}")
        if not eps > 0.0:
            raise ValueError(f"EmpiricalNormalizer eps must be > 0, got {eps}")
        if until is not None and until <= 0:
            raise ValueError(f"EmpiricalNormalizer until must be a positive sample count or None, got {until}")
        self.shape = shape
        self.eps = float(eps)
        self.until = until
        self.frozen = False
        """When True, :meth:`update` is a no-op (e.g. while evaluating a trained policy in train mode)."""
        # Prior mean 0 / var 1 is what forward uses before any data; the first merge replaces it exactly (count 0).
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float32))
        self.register_buffer("std", torch.ones(shape, dtype=torch.float32))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean64", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var64", torch.ones(shape, dtype=torch.float64))

    @property
    def var(self) -> torch.Tensor:
        """Population variance of the samples seen, float64. Shape: ``shape``."""
        return self.var64

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x``. Shape: (B, *shape) -> (B, *shape), dtype of ``x``."""
        return (x - self.mean.to(x.dtype)) / (self.std.to(x.dtype) + self.eps)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch of samples into the running statistics. Shape: (B, *shape).

        Chan's merge of (n, mean_a, var_a) with a batch (m, mean_b, var_b), all population variances::

            delta = mean_b - mean_a;  tot = n + m
            mean  = mean_a + delta * m / tot
            var   = (n * var_a + m * var_b + delta² * n * m / tot) / tot
        """
        if self.frozen or not self.training:
            return
        if self.until is not None and self.count.item() >= self.until:
            return
        if x.shape[1:] != self.shape:
            raise ValueError(f"EmpiricalNormalizer expects samples of shape {self.shape}, got batch {tuple(x.shape)}")
        m = x.shape[0]
        if m == 0:
            return
        xb = x.detach().to(self.mean64.dtype)
        mean_b = xb.mean(dim=0)
        var_b = xb.var(dim=0, unbiased=False)
        n = self.count
        tot = n + m
        delta = mean_b - self.mean64
        # Written so n = 0 gives exactly (mean_b, var_b): the prior is forgotten with the first batch.
        self.var64.copy_((n * self.var64 + m * var_b + delta.square() * (n * m / tot)) / tot)
        self.mean64.add_(delta * (m / tot))
        self.count.copy_(tot)
        self.mean.copy_(self.mean64)
        self.std.copy_(self.var64.sqrt())
