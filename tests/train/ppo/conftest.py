"""Makes the toy env importable as ``ppo_toy_env`` (also from the kill-and-resume subprocess), and runs these tests
on one torch thread: the tiny networks gain nothing from more, and on a shared 2-core machine thread contention
makes them ten times slower."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
