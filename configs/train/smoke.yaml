# A tiny run that checks the whole pipeline in seconds (used by the tests): 4 envs on one physics thread,
# 64-64 networks, 8-step rollouts, 2 iterations. It learns nothing useful.
#
#   g1stack train --config configs/train/smoke.yaml --run /tmp/smoke --no-tensorboard
method: deepmimic
env:
  motions: [arm_wave]
  num_envs: 4
  num_threads: 1
policy:
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
ppo:
  num_steps_per_env: 8          # 8 × 4 = 32 samples per iteration
  num_learning_epochs: 2
  num_mini_batches: 2
runner:
  seed: 0
  num_iterations: 2
  save_interval: 1              # a checkpoint every iteration (resume is tested from any of them)
