"""The DDS G1's pelvis recorder (``sim serve --pelvis-log``): samples on its thread, saves an npz, sums it up."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from g1stack.hw_drivers.simulated.dds_g1.pelvis_log import PelvisRecorder


class FakePeer:
    """A served robot whose pelvis rises 1 cm per sample, tilted 30° about x, until ``samples`` have been read."""

    def __init__(self, samples: int) -> None:
        self.samples, self.reads = samples, 0
        self.plant = SimpleNamespace(time=0.0)
        self.done = threading.Event()
        half = math.radians(30.0) / 2.0
        self.quat = [math.cos(half), math.sin(half), 0.0, 0.0]

    def pelvis(self) -> dict[str, list[float] | None]:
        if self.reads >= self.samples:
            self.done.set()
            return {"pos": None, "quat": None}  # the peer stopped: the recorder ends
        self.reads += 1
        self.plant.time = 0.02 * self.reads
        return {"pos": [0.0, 0.0, 0.70 + 0.01 * self.reads], "quat": list(self.quat)}


def test_the_recorder_saves_what_it_sampled_and_its_summary(tmp_path: Path) -> None:
    peer = FakePeer(samples=4)
    path = tmp_path / "pelvis.npz"
    recorder = PelvisRecorder(peer, str(path), rate_hz=1000.0).start()
    assert peer.done.wait(5.0)
    summary = recorder.stop_and_save()
    assert summary["samples"] == 4
    assert math.isclose(summary["min_height_m"], 0.71)
    assert math.isclose(summary["max_tilt_deg"], 30.0, abs_tol=1e-9)
    with np.load(path) as saved:
        np.testing.assert_allclose(saved["t"], [0.02, 0.04, 0.06, 0.08])
        assert saved["pos"].shape == (4, 3) and saved["quat"].shape == (4, 4)
        np.testing.assert_allclose(saved["pos"][:, 2], [0.71, 0.72, 0.73, 0.74])


def test_a_recorder_that_never_sampled_saves_an_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "pelvis.npz"
    summary = PelvisRecorder(FakePeer(samples=0), str(path)).stop_and_save()
    assert summary == {"samples": 0}
    with np.load(path) as saved:
        assert saved["pos"].shape == (0, 3)
