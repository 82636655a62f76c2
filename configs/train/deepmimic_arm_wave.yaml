# The squat recipe on the arm wave: DeepMimic imitation of the bundled arm_wave clip on the 29-DoF G1, every domain
# randomisation term on (actuator gains, effort and action latency included), started from the reference-action
# warm start.
#
#   g1stack train --config configs/train/deepmimic_arm_wave.yaml
extends: deepmimic_squat.yaml
env:
  motions: [arm_wave]
