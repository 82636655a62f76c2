# The control run of the actuator + latency ablation: deepmimic_squat.yaml with the kp, kd, effort and action
# latency randomisation terms off (friction, masses, torso COM, encoder bias, observation noise and pushes stay
# on: the BeyondMimic/mjlab set, DomainRandomizationConfig.without_actuator_and_latency()). Train both, then
# compare their sim2sim figures: g1stack bench train --compare RUN_WITH RUN_WITHOUT.
#
#   g1stack train --config configs/train/no_actuator_latency_dr.yaml
#
# Everything but env.randomization must stay equal to deepmimic_squat.yaml (tests/train/test_config_io.py checks
# it). Write floats with a dot (1.0e-3, not 1e-3): YAML 1.1 reads 1e-3 as a string.
method: deepmimic
env:
  motions: [squat]
  num_envs: 128                 # CPU: mujoco.rollout on every core; 128 × 24 = 3072 samples per iteration
  reward: deepmimic             # r_I = 0.65 pose + 0.1 vel + 0.15 end-effector + 0.1 com (the paper)
  start_mode: adaptive          # reference state initialisation, failure-weighted 1-s bins
  hold_after_end_s: 1.0         # s the last frame is held after the clip ends (deploy does the same)
  action_rate_weight: 0.005     # per action unit², against a DeepMimic reward of at most 1
  joint_limit_weight: 10.0      # per rad beyond the soft limits
  randomization:                # null switches a term off
    kp_scale: null
    kd_scale: null
    effort_scale: null
    action_latency_steps: null
policy:
  actor_hidden: [512, 256, 128] # smaller than the notes' 1024-512: a 2-core budget (~1 MB ONNX)
  critic_hidden: [512, 256, 128]
  activation: elu
  noise_std: 0.3                # initial action std, raw action units (scale 0.25·effort/kp per joint)
  learn_std: true               # learned (rsl_rl); a fixed 0.3 keeps the velocity term noise-bound and actions jerky
ppo:
  num_steps_per_env: 24         # 0.48 s of rollout per env per iteration at 50 Hz
  num_learning_epochs: 5
  num_mini_batches: 4
  learning_rate: 1.0e-4
  schedule: fixed               # with a std of 0.3 the KL rule (target 0.01) drives the lr to its floor; 3e-4 clips
                                # half the samples (clip fraction 0.5)
  entropy_coef: 0.0
  gamma: 0.99
  lam: 0.95
runner:
  seed: 0
  num_iterations: 2000
  save_interval: 25
  torch_threads: 2
eval:
  every: 50                     # frame-0 evaluation into RUN/eval.jsonl (the learning benchmark reads it)
  episodes: 16
warm_start:                     # fit the actor to the PD-to-reference actions before PPO (train/warm_start.py)
  enabled: true
  steps_per_env: 100            # 128 envs × 100 = 12,800 samples, collected with noise 0.3 on the actions
