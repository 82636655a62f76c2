"""Makes the toy env importable as ``ppo_toy_env`` (also from the kill-and-resume subprocess), and runs these tests
on one torch thread (tests/train/conftest.py's ``one_torch_thread``: thread contention on a shared 2-core machine
makes them ten times slower)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))


@pytest.fixture(autouse=True)
def _one_torch_thread(one_torch_thread: None) -> None:
    """Every test here runs on one torch thread."""
