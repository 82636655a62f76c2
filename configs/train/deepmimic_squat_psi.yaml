# The squat recipe with InterMimic's physical state initialisation instead of the adaptive start sampling: the
# other arm of the "PSI against the existing start sampling on equal budgets" comparison (issue 17).
#
#   g1stack train --config configs/train/deepmimic_squat_psi.yaml
#
# Everything but env.start_mode and env.psi is deepmimic_squat.yaml's (tests/train/test_config_io.py checks it).
# The psi values are InterMimic's teacher settings; its frame counts (30 Hz) are given in seconds (docs/train.md).
extends: deepmimic_squat.yaml
env:
  start_mode: psi
  psi:
    slots: 3                    # slot 0 the reference, 2 simulated states per frame (physicalBufferSize)
    frame0_prob: 0.1            # teachers (the student: 0.5)
    frames: psi                 # start frame ∝ 1 / Σ slot scores; adaptive/uniform keep that sampler for the frame
    horizon_s: 10.0             # 300 frames at 30 Hz = 500 ticks at 50 Hz
    min_rollout_s: 1.0          # rollouts of ≤ 30 frames (≤ 50 ticks) are not scored
    margin_s: 0.333             # 10 frames at each end of a rollout are not scored (17 ticks)
    replace_threshold: 0.5
    decay: 1.0e-5               # per update (an env step in which an episode ended)
