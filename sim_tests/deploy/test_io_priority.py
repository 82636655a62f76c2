"""Realtime for the bus reader too (issue 16: the DDS reader at normal priority under a SCHED_FIFO writer is a
priority inversion): the daemon gives a backend's reader thread the writer's priority, where permitted."""

from __future__ import annotations

import os
import threading
import time

import pytest

from g1stack.hw_drivers import registry
from g1stack.hw_drivers.types import JointCommand


@pytest.mark.dds
def test_the_dds_reader_thread_asks_for_the_io_priority(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[str, int]] = []

    def record(pid: int, policy: int, param: os.sched_param) -> None:
        calls.append((threading.current_thread().name, param.sched_priority))
        raise PermissionError("not permitted in the test")

    monkeypatch.setattr(os, "sched_setscheduler", record)
    pair = registry.simulated_pair("unitree_dds")
    try:
        backend = pair.backend
        backend.io_thread_priority = 90
        backend.configure()
        backend.activate()
        damping = JointCommand.damping(backend.joint_names, 0.5)
        deadline = time.monotonic() + 5.0
        while not calls and time.monotonic() < deadline:
            backend.write(damping)
            pair.advance(0.002)
            backend.read()
        assert ("unitree-dds-lowstate", 90) in calls
        deadline = time.monotonic() + 1.0
        while not backend.io_thread_note and time.monotonic() < deadline:
            time.sleep(0.01)
        assert "SCHED_FIFO priority 90 NOT permitted" in backend.io_thread_note
    finally:
        pair.close()


def test_a_backend_without_a_priority_stays_at_normal_priority(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: pytest.fail("must not be called"))
    pair = registry.simulated_pair("sim")
    try:
        pair.backend.apply_io_thread_priority("reader")
        assert pair.backend.io_thread_note == "reader: normal priority"
    finally:
        pair.close()
