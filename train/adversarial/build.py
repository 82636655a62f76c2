"""Wire an adversarial method into a TrackingEnv: build its hook and seat the pre-reset observer in the env.

``training.train`` calls :func:`attach` for ``method: amp | add`` after building the env with the method's reward
weights (``imitation_weight = 0``, ``task_weight = 1``: the style / ADD reward replaces the imitation reward, and
the env's task slot carries w_G · r_G, see :class:`~g1stack.train.adversarial.protocol.EnvObserver`).
"""

from __future__ import annotations

from typing import Any

from g1stack.train.adversarial.config import ADDConfig, AMPConfig
from g1stack.train.adversarial.protocol import AdversarialReward, EnvObserver

ADVERSARIAL_METHODS = ("amp", "add")
"""The training methods that need a discriminator (``TrainConfig.method``)."""


def attach(
    method: str, env: Any, amp: AMPConfig, add: ADDConfig, *, device: str = "cpu", seed: int = 0
) -> AdversarialReward:
    """Build the ``method`` hook for ``env`` and install its observer (and the AMP task) as ``env.task_reward``.

    ``seed`` seeds the discriminator's minibatch sampling (``seed``) and the task commands (``seed + 2``).
    With ``env.cfg.command_input`` the AMP task becomes the env's ``command_source`` (its velocity command is
    observed). Raises ValueError for a method that has no discriminator, an env that already has a task reward, or
    a command input without a task.
    """
    if method not in ADVERSARIAL_METHODS:
        raise ValueError(f"method {method!r} has no discriminator; adversarial methods: {ADVERSARIAL_METHODS}")
    if env.task_reward is not None:
        raise ValueError("the env already has a task_reward; AMP/ADD need its slot (AMP tasks: amp.task)")
    if method == "amp":
        from g1stack.train.adversarial.tasks import build_task

        hook: AdversarialReward = amp.build(env, device=device, seed=seed)
        task = build_task(amp, env, seed + 2)
        env.task_reward = EnvObserver(hook, task, amp.task_weight)
        if env.cfg.command_input:
            if task is None:
                raise ValueError("env.command_input needs a command to observe: set amp.task")
            env.command_source = task.velocity_command
    else:
        if env.cfg.command_input:
            raise ValueError("env.command_input: ADD has no task command; only AMP tasks (amp.task) set one")
        hook = add.build(env, device=device, seed=seed)
        env.task_reward = EnvObserver(hook)
    return hook
