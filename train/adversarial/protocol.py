"""How an adversarial reward plugs into PPO: the :class:`AdversarialReward` protocol and the env-side hook.

The runner (``OnPolicyRunner(reward_hook=…)``) drives it::

    env.reset()            → hook.reset(env)                     the first states
    env.step(a)            → (inside the step, before auto-reset) hook.observe(env)   via EnvObserver
                           → r = env reward + hook.reward(env, result)               stored in the rollout
    after the PPO update   → stats = hook.update()              logged as "disc/<name>"
    checkpoint             → hook.state_dict() / hook.load_state_dict(state)

Why ``observe``: a batched env resets finished envs inside ``step``, so after it returns their state is already
the next episode's first. The transition (s_t, s_{t+1}) AMP scores and the tracking error Δ ADD scores must be
read before that reset; TrackingEnv calls its ``task_reward`` hook exactly there, after physics and before any
reset, so :class:`EnvObserver` takes that seat (and still returns the AMP task reward, if any). Without
``observe`` (an env that never calls it) a hook falls back to the state after the step and leaves the
transitions of finished envs out of its training data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # the ppo package imports torch; this module stays light
    from g1stack.train.ppo.vec_env import StepResult


@runtime_checkable
class AdversarialReward(Protocol):
    """A discriminator-based reward term trained alongside the policy (AMP's style reward, ADD's reward)."""

    name: str
    """``"amp"`` or ``"add"``."""

    def reset(self, env: Any) -> None:
        """All envs were just reset (``env.reset``): take their first states."""
        ...

    def observe(self, env: Any) -> None:
        """Called inside ``env.step`` after physics, before finished envs reset: capture what must be scored."""
        ...

    def reward(self, env: Any, result: StepResult) -> np.ndarray:
        """The weighted reward term of the step just taken, to ADD to ``result.reward``; stores the samples the
        discriminator will train on. Shape: (N,) float32."""
        ...

    def update(self) -> dict[str, float]:
        """Train the discriminator on this iteration's samples (after the PPO update); the figures to log, keys
        without the ``disc/`` prefix (d_data, d_policy, grad_penalty, loss, accuracy, reward)."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Discriminator weights, normaliser, optimiser and counters as plain data (``weights_only`` loadable)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class DiscriminatorCheckpoint:
    """``state_dict`` / ``load_state_dict`` of a hook holding ``discriminator``, ``optimizer``, ``generator`` and
    ``updates`` (AMP's and ADD's alike): weights (the normaliser inside), optimiser, generator, step count. The
    replay buffer is not saved (~100 MB; a resumed run refills it from its first rollouts)."""

    name: str
    discriminator: Any
    optimizer: Any
    generator: Any
    updates: int

    def state_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "discriminator": {k: v.detach().cpu().clone() for k, v in self.discriminator.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"this is the state of a {state.get('name')!r} reward, not {self.name!r}")
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])


def tracked_body_index(env: Any, name: str) -> int:
    """Index of body ``name`` among a TrackingEnv's tracked bodies; ValueError listing them if it is not one."""
    names = tuple(env.bodies.names)
    if name not in names:
        raise ValueError(f"root_body {name!r} is not a tracked body; tracked: {', '.join(names)}")
    return names.index(name)


TaskFn = Callable[[Any], np.ndarray]
"""An AMP task reward r_G: env → (N,) values."""


class EnvObserver:
    """TrackingEnv's ``task_reward`` slot: lets ``hook`` observe the pre-reset state, returns w_G · r_G (or 0).

    TrackingEnv adds ``cfg.task_weight · task_reward(env)`` to its reward and only calls the slot when
    ``task_weight > 0``; training with amp/add therefore builds the env with ``task_weight = 1`` and
    ``imitation_weight = 0`` (``training.build_env``) and puts w_G here.
    """

    def __init__(self, hook: AdversarialReward, task: TaskFn | None = None, task_weight: float = 0.0) -> None:
        self.hook = hook
        self.task = task
        self.task_weight = float(task_weight)

    def __call__(self, env: Any) -> np.ndarray:
        self.hook.observe(env)
        if self.task is None or self.task_weight == 0.0:
            return np.zeros(env.num_envs)
        return self.task_weight * np.asarray(self.task(env), dtype=np.float64)
