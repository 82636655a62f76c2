# InterMimic's teacher → student distillation with the notes' loop, the shipped squat policy as the teacher: at
# iteration t each step is the student's with probability min(t/β, 1), else the teacher's; the loss is
# w·L_PPO + (1 − w)·J, J = ‖a_S − a_T‖, w = min(t/β, 1); the critic learns with TD(λ) throughout. The student tracks
# the teacher's simulated rollout of the squat (RUN/teacher_references/squat.npz) and observes the deployable actor
# terms only. docs/train.md, "Teacher → student distillation".
#
#   g1stack train --config intermimic_squat --run runs/squat-student
extends: deepmimic_squat.yaml
method: intermimic
intermimic:
  teachers: [g1_squat_deepmimic]  # policies/g1_squat_deepmimic/ (its squat.npz becomes env.motions' clip)
  schedule: notes
  student_reference: teacher
  imitation_loss: l2
  beta: 550.0                   # iterations: the student alone from 550 on, where the intermimic schedule hands over
env:
  motions: [policies/g1_squat_deepmimic/squat.npz]  # the teacher's own clip (matched by content hash)
warm_start:
  enabled: false                # the teacher's actions replace the reference-action warm start
