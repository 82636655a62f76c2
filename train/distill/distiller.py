"""The runner's side of distillation: which action each step takes, and the loss weights of each update.

The runner (``OnPolicyRunner(distiller=…)``) drives it, on the same PPO, storage and env as every other method::

    env.reset()              → distiller.reset(env)                 teachers observe the first states
    each step                → a_T = distiller.teacher_actions()    the teachers' actions for the current state
                               a, stepped = distiller.mix(a_S, a_T, t)   u ~ U(0, 1) per env: a_S if u ≤ p(t)
                               env.step(a); store (s, a, a_T, stepped, r) → distiller.observe(env, done)
    the update               → ppo.update(…, loss_weights=distiller.loss_weights(t, steps_per_update))
    checkpoint               → distiller.state_dict() / load_state_dict(state): the mixing RNG

``t`` is the number of completed iterations; p(t) and the weights come from ``schedule.py``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from g1stack.train.distill.config import DistillConfig
from g1stack.train.distill.schedule import actor_steps_before, loss_weights, student_probability
from g1stack.train.distill.teachers import Teacher, TeacherSet

RNG_OFFSET = 3
"""The mixing draws use ``np.random.default_rng(seed + RNG_OFFSET)`` (seed + 1: exploration, seed + 2: AMP tasks)."""


def mix_actions(
    student: torch.Tensor, teacher: torch.Tensor, u: np.ndarray, p: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Row i is the student's action where ``u[i] <= p``, else the teachers' (the notes: "if u ≤ t/β then step with
    the student"). Shapes: (N, A), (N, A), (N,) → (N, A), (N,) bool."""
    stepped = torch.from_numpy(np.asarray(u) <= p).to(student.device)
    return torch.where(stepped[:, None], student, teacher), stepped


class Distiller:
    """Teacher → student distillation for one env: the teachers, the per-step choice and the loss schedule."""

    name = "intermimic"

    def __init__(
        self, cfg: DistillConfig, env: Any, teachers: Sequence[Teacher], *, seed: int = 0, mocap: Any = None
    ) -> None:
        """``mocap``: the teachers' own reference clips when the env tracks their rollouts (``TeacherSet``)."""
        self.cfg = cfg
        self.teachers = TeacherSet(teachers, env, mocap=mocap)
        self.rng = np.random.default_rng(seed + RNG_OFFSET)
        """Source of the per-step draws u ~ U(0, 1) (its state is checkpointed)."""
        self.last_student_frac = 0.0
        """Share of the last rollout's steps taken with the student's action."""

    # -- collection -----------------------------------------------------------------------------------------------

    def reset(self, env: Any) -> None:
        self.teachers.reset(env)

    def observe(self, env: Any, done: np.ndarray) -> None:
        self.teachers.observe(env, done)

    def teacher_actions(self) -> np.ndarray:
        """The teachers' actions a_T for the env's current state. Shape: (N, A) float32."""
        return self.teachers.actions()

    def mix(self, student: torch.Tensor, teacher: torch.Tensor, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The actions to step at iteration ``t``: per env u ~ U(0, 1), the student's where u ≤ p(t) (p =
        ``student_probability``), else the teachers'. Returns (actions (N, A), student stepped (N,) bool)."""
        return mix_actions(student, teacher, self.rng.random(student.shape[0]), student_probability(self.cfg, t))

    # -- the update -----------------------------------------------------------------------------------------------

    def loss_weights(self, t: int, steps_per_update: int) -> Callable[[int], tuple[float, float, float]]:
        """The update's ``k ↦ (w_ppo, w_imitation, w_value)`` for its k-th gradient step (PPO.update)."""
        first = actor_steps_before(self.cfg, t, steps_per_update)
        return lambda k: loss_weights(self.cfg, t, first + k).as_tuple()

    # -- checkpoints ----------------------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """The mixing RNG (PCG64's 128-bit words as decimal strings: a weights-only load reads no big ints)."""
        state = self.rng.bit_generator.state
        return {
            "name": self.name,
            "teachers": [t.name for t in self.teachers.teachers],
            "rng": {"bit_generator": state["bit_generator"], "state": {k: str(v) for k, v in state["state"].items()},
                    "has_uint32": int(state["has_uint32"]), "uinteger": int(state["uinteger"])},
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"this is the state of {state.get('name')!r}, not of a {self.name} distiller")
        rng = state["rng"]
        self.rng.bit_generator.state = {
            "bit_generator": rng["bit_generator"],
            "state": {k: int(v) for k, v in rng["state"].items()},
            "has_uint32": int(rng["has_uint32"]),
            "uinteger": int(rng["uinteger"]),
        }
