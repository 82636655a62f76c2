"""Adversarial imitation (issue #5): AMP's style reward and ADD's differential-discriminator reward, plugged into
PPO through :class:`AdversarialReward` (``OnPolicyRunner(reward_hook=…)``).

Files, one concept each: ``config`` (the schema), ``features`` (Φ and Δ), ``discriminator`` (network, losses,
rewards), ``dataset`` (AMP's motion transitions), ``replay`` (FIFO buffer), ``diff_normalizer`` (ADD's |Δ| scale),
``amp`` / ``add`` (the two hooks), ``tasks`` (AMP task rewards), ``protocol`` (the hook interface, the env-side
observer) and ``build`` (wiring into a TrackingEnv). Importing this package imports neither torch nor MuJoCo.
"""

from __future__ import annotations

from g1stack.train.adversarial.config import (
    ADDConfig,
    AMPConfig,
    DiscriminatorConfig,
    HeadingVelocityConfig,
    TargetLocationConfig,
)
from g1stack.train.adversarial.protocol import AdversarialReward, EnvObserver

__all__ = [
    "ADDConfig",
    "AMPConfig",
    "AdversarialReward",
    "DiscriminatorConfig",
    "EnvObserver",
    "HeadingVelocityConfig",
    "TargetLocationConfig",
]
