"""PhysicsSettings: the one place the MuJoCo solver and integrator settings of the G1 simulation are stated.

Every simulated G1 (training envs, the sim backend, sim2sim checks, ``g1stack robot view``) gets its
``mjOption`` from here, so a policy is trained and checked under the same physics. The figures follow the
open G1 motion trackers (BeyondMimic, mjlab): 5 ms physics steps, decimation 4 → a 50 Hz policy.

This module imports mujoco only inside :func:`PhysicsSettings.apply`, so ``g1stack robot info`` can show the
settings without loading MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import mujoco

INTEGRATORS = ("euler", "rk4", "implicit", "implicitfast")
SOLVERS = ("pgs", "cg", "newton")
CONES = ("pyramidal", "elliptic")


@dataclass(frozen=True)
class PhysicsSettings:
    """MuJoCo ``mjOption`` fields g1stack sets; everything else keeps the MuJoCo default."""

    timestep: float = 0.005
    """Physics step, s. The policy step is ``decimation × timestep`` (4 × 5 ms = 20 ms → 50 Hz)."""
    integrator: str = "implicitfast"
    """Integrator: implicit in the velocity-dependent forces (the actuators' kd term), stable with stiff PD
    at 5 ms; ``implicitfast`` skips the expensive Coriolis derivatives."""
    solver: str = "newton"
    """Constraint solver (contacts, joint limits): Newton converges in a few iterations."""
    iterations: int = 10
    """Maximum constraint-solver iterations per step (count)."""
    ls_iterations: int = 20
    """Maximum line-search iterations per solver iteration (count)."""
    tolerance: float = 1e-8
    """Solver stops early when the relative cost improvement falls below this (dimensionless)."""
    cone: str = "pyramidal"
    """Friction cone approximation; pyramidal is cheaper and what the G1 trackers train with."""
    impratio: float = 1.0
    """Ratio of frictional to normal constraint impedance (dimensionless, MuJoCo default)."""
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    """Gravity in the world frame, m/s²."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timestep) and self.timestep > 0.0):
            raise ValueError(f"timestep must be a positive number of seconds, got {self.timestep}")
        for label, value, known in (
            ("integrator", self.integrator, INTEGRATORS),
            ("solver", self.solver, SOLVERS),
            ("cone", self.cone, CONES),
        ):
            if value not in known:
                raise ValueError(f"unknown {label} {value!r}; known: {', '.join(known)}")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise ValueError("iterations and ls_iterations must be at least 1")
        if not self.tolerance >= 0.0:
            raise ValueError(f"tolerance must be >= 0, got {self.tolerance}")
        if not self.impratio >= 1.0:
            raise ValueError(f"impratio must be >= 1, got {self.impratio}")
        if len(self.gravity) != 3 or not all(math.isfinite(g) for g in self.gravity):
            raise ValueError(f"gravity must be 3 finite numbers (m/s²), got {self.gravity}")

    def as_dict(self) -> dict[str, object]:
        """JSON-ready copy (gravity as a list)."""
        out = asdict(self)
        out["gravity"] = list(self.gravity)
        return out

    def apply(self, spec: mujoco.MjSpec) -> None:
        """Write these settings into ``spec.option`` (in place)."""
        import mujoco

        option = spec.option
        option.timestep = self.timestep
        option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{self.integrator.upper()}")
        option.solver = getattr(mujoco.mjtSolver, f"mjSOL_{self.solver.upper()}")
        option.cone = getattr(mujoco.mjtCone, f"mjCONE_{self.cone.upper()}")
        option.iterations = self.iterations
        option.ls_iterations = self.ls_iterations
        option.tolerance = self.tolerance
        option.impratio = self.impratio
        option.gravity = list(self.gravity)
