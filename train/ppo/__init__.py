"""PPO, written to be read top to bottom: networks, observation normalisation, GAE/TD(lambda), the update,
rollout storage, checkpoints and the training runner."""

from __future__ import annotations

from g1stack.train.ppo.checkpoint import CheckpointError, latest_checkpoint, load_checkpoint, save_checkpoint
from g1stack.train.ppo.gae import compute_gae
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.ppo.normalizer import EmpiricalNormalizer
from g1stack.train.ppo.ppo import PPO, PPOConfig
from g1stack.train.ppo.runner import OnPolicyRunner, RunnerConfig, policy_from_checkpoint
from g1stack.train.ppo.storage import RolloutStorage
from g1stack.train.ppo.vec_env import StepResult, VecEnv

__all__ = [
    "PPO",
    "ActorCritic",
    "CheckpointError",
    "EmpiricalNormalizer",
    "OnPolicyRunner",
    "PPOConfig",
    "PolicyConfig",
    "RolloutStorage",
    "RunnerConfig",
    "StepResult",
    "VecEnv",
    "compute_gae",
    "latest_checkpoint",
    "load_checkpoint",
    "policy_from_checkpoint",
    "save_checkpoint",
]
