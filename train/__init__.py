"""g1stack.train: motion library, imitation envs, rewards, PPO, export and evaluation (imports torch)."""
