# intermimic_squat with InterMimic's code schedule instead of the notes' loop, on the same budget: the teacher acts on
# every step until iteration 50, then less until 550; J alone until 500, the critic warmed up over 500–600, PPO from
# 700 rising over 400 actor gradient steps (20 iterations of 5 × 4) while J falls to a floor of 0.1; J squared
# (their expert loss). Their epoch counts × 0.1 (a ~10k-epoch student run against our ~1k-iteration budgets).
#
#   g1stack train --config intermimic_squat_code_schedule --run runs/squat-student-code
extends: intermimic_squat.yaml
intermimic:
  schedule: intermimic
  imitation_loss: squared
  teacher_hold: 50.0
  teacher_release: 550.0
  critic_start: 500.0
  critic_ramp: 100.0
  ppo_start: 700.0
  beta_steps: 400
  imitation_floor: 0.1
