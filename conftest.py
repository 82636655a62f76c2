"""Fixtures for both test trees (tests/ and sim_tests/)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent
MOCAP_DIRS = (
    os.environ.get("G1STACK_CMU_DIR", ""),
    str(ROOT.parent / "shared" / "data" / "mocap" / "cmu"),  # ../shared beside the checkout
    "/work/shared/data/mocap/cmu",  # the workplace's shared folder, for a clone made elsewhere
)
"""Where the CMU BVH clips (131_01_walk.bvh, 131_03_hop.bvh) are looked for, first hit wins; $G1STACK_CMU_DIR first."""


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    """The folder of the CMU clips; the test is skipped (saying where it looked) when none holds them."""
    for folder in MOCAP_DIRS:
        if folder and (Path(folder) / "131_01_walk.bvh").is_file():
            return Path(folder)
    pytest.skip(f"the CMU clips are not here: looked in {[f for f in MOCAP_DIRS if f]}; set $G1STACK_CMU_DIR")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked ``dds`` are skipped where cyclonedds is not installed, with the install's reason (the one line
    `make install` wrote, or how to build it): the rest of the suite runs."""
    from g1stack.hw_drivers.registry import unavailable_reason

    reason = unavailable_reason("unitree_dds")
    if reason is None:
        return
    skip = pytest.mark.skip(reason=reason)
    for item in items:
        if item.get_closest_marker("dds") is not None:
            item.add_marker(skip)
