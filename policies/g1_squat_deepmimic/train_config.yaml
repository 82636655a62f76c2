method: deepmimic
env:
  motions:
  - squat
  motion_weights: null
  num_envs: 128
  physics_backend: rollout
  num_threads: null
  control_dt: 0.02
  physics_dt: 0.005
  hold_after_end_s: 1.0
  max_episode_s: 10.0
  reward: deepmimic
  deepmimic:
    pose_weight: 0.65
    vel_weight: 0.1
    end_effector_weight: 0.15
    root_weight: 0.0
    com_weight: 0.1
    pose_scale: 2.0
    vel_scale: 0.1
    end_effector_scale: 40.0
    root_scale: 5.0
    com_scale: 10.0
  anchor_tracking:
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
  imitation_weight: 1.0
  task_weight: 0.0
  action_rate_weight: 0.005
  joint_limit_weight: 10.0
  start_mode: adaptive
  reset_noise:
    root_pos:
    - 0.05
    - 0.05
    - 0.01
    root_rot:
    - 0.1
    - 0.1
    - 0.2
    joint_pos: 0.1
  terminations:
    anchor_z_error: 0.25
    anchor_gravity_z_error: 0.8
    end_effector_z_error: 0.25
    max_body_error: 1.0
    forbidden_contact: true
  randomization:
    enabled: true
    friction:
      low: 0.3
      high: 1.2
    friction_geoms: feet
    body_mass_scale:
      low: 0.9
      high: 1.1
    torso_com_offset:
    - low: -0.025
      high: 0.025
    - low: -0.05
      high: 0.05
    - low: -0.05
      high: 0.05
    com_body: torso_link
    kp_scale:
      low: 0.9
      high: 1.1
    kd_scale:
      low: 0.9
      high: 1.1
    effort_scale:
      low: 0.9
      high: 1.1
    action_latency_steps:
      low: 0
      high: 1
    joint_offset:
      low: -0.01
      high: 0.01
    obs_noise: true
    push:
      interval_s:
        low: 1.0
        high: 3.0
      lin_vel:
      - low: -0.5
        high: 0.5
      - low: -0.5
        high: 0.5
      - low: -0.2
        high: 0.2
      ang_vel:
      - low: -0.52
        high: 0.52
      - low: -0.52
        high: 0.52
      - low: -0.78
        high: 0.78
  composite_reward: false
  skill_input: false
  seed: 0
policy:
  actor_hidden:
  - 512
  - 256
  - 128
  critic_hidden:
  - 512
  - 256
  - 128
  activation: elu
  noise_std: 0.3
  learn_std: true
  normalize_obs: true
ppo:
  num_steps_per_env: 24
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  gamma: 0.99
  lam: 0.95
  value_loss_coef: 1.0
  use_clipped_value_loss: true
  entropy_coef: 0.0
  learning_rate: 0.0001
  schedule: fixed
  desired_kl: 0.01
  min_learning_rate: 1.0e-05
  max_learning_rate: 0.01
  lr_factor: 1.5
  max_grad_norm: 1.0
  normalize_advantage: true
runner:
  seed: 0
  num_iterations: 2000
  save_interval: 25
  log_interval: 1
  torch_threads: 2
  device: cpu
warm_start:
  enabled: true
  steps_per_env: 100
  action_noise: 0.3
  epochs: 30
  minibatch: 1024
  learning_rate: 0.001
eval:
  every: 50
  episodes: 16
