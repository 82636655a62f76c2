"""PelvisRecorder: samples the served robot's pelvis (privileged, for sim2sim reports) into an npz."""

from __future__ import annotations

import numpy as np

from g1stack.hw_drivers.simulated.dds_g1.peer import G1Peer
from g1stack.sampler import SamplerThread


class PelvisRecorder(SamplerThread):
    """Samples the simulator's pelvis at ``rate_hz`` (privileged; for sim2sim reports) and saves an npz."""

    def __init__(self, peer: G1Peer, path: str, rate_hz: float = 50.0) -> None:
        super().__init__(1.0 / rate_hz, "dds-g1-pelvis")
        self.peer, self.path = peer, path
        self.t: list[float] = []
        self.pos: list[list[float]] = []
        self.quat: list[list[float]] = []

    def sample(self) -> bool:
        pelvis = self.peer.pelvis()
        if pelvis["pos"] is None:
            return False
        self.pos.append(pelvis["pos"])
        self.quat.append(pelvis["quat"])
        self.t.append(self.peer.plant.time)
        return True

    def stop_and_save(self) -> dict[str, float]:
        """Stop sampling, write ``t`` (s, simulated), ``pos`` (T, 3) m, ``quat`` (T, 4) w,x,y,z; return a summary."""
        self.stop()
        n = len(self.t)
        pos = np.asarray(self.pos[:n], dtype=np.float64).reshape(n, 3)
        quat = np.asarray(self.quat[:n], dtype=np.float64).reshape(n, 4)
        np.savez(self.path, t=np.asarray(self.t[:n]), pos=pos, quat=quat)
        if not n:
            return {"samples": 0}
        x, y = quat[:, 1], quat[:, 2]
        tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))
        return {"samples": n, "min_height_m": float(pos[:, 2].min()), "max_tilt_deg": float(tilt.max())}
