"""Makes the toy env importable as ``adversarial_toy_env`` (and the PPO one it extends) and runs these tests on
one torch thread (tests/train/conftest.py's ``one_torch_thread``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
for folder in (HERE, HERE.parent / "ppo"):  # adversarial_toy_env builds on ppo_toy_env's point mass
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))


@pytest.fixture(autouse=True)
def _one_torch_thread(one_torch_thread: None) -> None:
    """Every test here runs on one torch thread."""
