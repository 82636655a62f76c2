"""Makes the toy env importable as ``adversarial_toy_env`` (and the PPO one it extends) and runs these tests on
one torch thread (tiny networks gain nothing from more; on a shared 2-core machine thread contention makes them
much slower)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

HERE = Path(__file__).resolve().parent
for folder in (HERE, HERE.parent / "ppo"):  # adversarial_toy_env builds on ppo_toy_env's point mass
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
