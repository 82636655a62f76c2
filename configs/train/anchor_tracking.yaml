# The BeyondMimic-style preset: the anchor-relative tracking reward (six exp(−err/σ²) terms about torso_link,
# bodies re-anchored to the robot's xy and heading), BM's penalty weights, rsl_rl's 512-256-128 networks with a
# learned action std starting at 1.0, and entropy 0.005 (algorithms.md §1a). Every randomisation term on.
#
#   g1stack train --config configs/train/anchor_tracking.yaml
#   g1stack train --config configs/train/anchor_tracking.yaml --motion squat
#
# BM trains 4096 envs on a GPU for 30,000 iterations; the figures here are sized for a CPU (num_envs, iterations).
# Write floats with a dot (1.0e-3, not 1e-3): YAML 1.1 reads 1e-3 as a string.
method: deepmimic
env:
  motions: [arm_wave]
  num_envs: 64
  reward: anchor_tracking       # perfect tracking scores 5.0 (Σ of the six weights)
  start_mode: adaptive          # BM's adaptive sampling
  action_rate_weight: 0.1       # BM action_rate_l2, against a reward of up to 5
  joint_limit_weight: 10.0      # BM joint_pos_limits
  anchor_tracking:              # BM's (weight, σ): σ in m, rad, m/s, rad/s
    anchor_pos_weight: 0.5
    anchor_pos_sigma: 0.3
    anchor_ori_weight: 0.5
    anchor_ori_sigma: 0.4
    body_pos_weight: 1.0
    body_pos_sigma: 0.3
    body_ori_weight: 1.0
    body_ori_sigma: 0.4
    body_lin_vel_weight: 1.0
    body_lin_vel_sigma: 1.0
    body_ang_vel_weight: 1.0
    body_ang_vel_sigma: 3.14
policy:
  actor_hidden: [512, 256, 128]
  critic_hidden: [512, 256, 128]
  activation: elu
  noise_std: 1.0                # initial std, raw action units (action scale 0.25·effort/kp, as BM)
  learn_std: true               # rsl_rl's state-independent learned std
ppo:
  num_steps_per_env: 24
  num_learning_epochs: 5
  num_mini_batches: 4
  learning_rate: 1.0e-3
  schedule: adaptive
  desired_kl: 0.01
  entropy_coef: 0.005
  gamma: 0.99
  lam: 0.95
runner:
  seed: 0
  num_iterations: 3000
  save_interval: 100
