"""Fixtures shared by the training unit tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """The test runs on one torch thread: tiny networks gain nothing from more, and on a shared 2-core machine thread
    contention makes them much slower. The ppo and adversarial folders use it for every test."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
