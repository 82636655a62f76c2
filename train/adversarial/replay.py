"""A FIFO replay buffer of discriminator inputs (policy transitions for AMP, policy Δ for ADD).

The discriminator learns from more than the latest rollout: policy samples of earlier iterations stay until newer
ones push them out (the notes' buffer B; MimicKit's 200k-sample ``disc_buffer``). One preallocated (capacity, dim)
tensor on the training device, written as a ring: no reallocation, no per-sample Python loop.
"""

from __future__ import annotations

import torch


class ReplayBuffer:
    """The newest ``capacity`` rows added, sampled uniformly with replacement.

    Args:
        capacity: rows kept (count).
        dim: row length.
        device: where the rows live.
    """

    def __init__(self, capacity: int, dim: int, device: str | torch.device = "cpu") -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"ReplayBuffer capacity must be an integer >= 1, got {capacity!r}")
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(f"ReplayBuffer dim must be an integer >= 1, got {dim!r}")
        self.capacity = capacity
        self.dim = dim
        self.data = torch.zeros((capacity, dim), dtype=torch.float32, device=device)
        """The ring. Shape: (capacity, dim); rows [0, len) are valid."""
        self._head = 0  # next row to write
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def add(self, rows: torch.Tensor) -> None:
        """Append rows, overwriting the oldest once full (only the last ``capacity`` of a larger batch stay).

        Shape: (M, dim).
        """
        if rows.ndim != 2 or rows.shape[1] != self.dim:
            raise ValueError(f"ReplayBuffer rows must have shape (M, {self.dim}), got {tuple(rows.shape)}")
        rows = rows.detach()[-self.capacity :]
        m = rows.shape[0]
        if m == 0:
            return
        idx = (self._head + torch.arange(m, device=self.data.device)) % self.capacity
        self.data[idx] = rows.to(self.data.device, torch.float32)
        self._head = (self._head + m) % self.capacity
        self._size = min(self._size + m, self.capacity)

    def latest(self, k: int) -> torch.Tensor:
        """The ``k`` newest rows, oldest first (k is capped at ``len``). Shape: (min(k, len), dim)."""
        k = min(int(k), self._size)
        idx = (self._head - k + torch.arange(k, device=self.data.device)) % self.capacity
        return self.data[idx]

    def sample(self, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``k`` rows drawn uniformly with replacement (``generator``: a CPU generator). Shape: (k, dim)."""
        if self._size == 0:
            raise ValueError("ReplayBuffer is empty: add policy samples before sampling")
        idx = torch.randint(self._size, (int(k),), generator=generator)
        return self.data[idx.to(self.data.device)]

    def clear(self) -> None:
        self._head = 0
        self._size = 0
