# The control run of the actuator + latency ablation: deepmimic_squat.yaml with the kp, kd, effort and action
# latency randomisation terms off (friction, masses, torso COM, encoder bias, observation noise and pushes stay
# on: the BeyondMimic/mjlab set, DomainRandomizationConfig.without_actuator_and_latency()). Train both, then
# compare their sim2sim figures: g1stack bench train --compare RUN_WITH RUN_WITHOUT.
#
#   g1stack train --config configs/train/no_actuator_latency_dr.yaml
#
# Everything but env.randomization is deepmimic_squat.yaml's (tests/train/test_config_io.py checks it).
extends: deepmimic_squat.yaml
env:
  randomization:                # null switches a term off
    kp_scale: null
    kd_scale: null
    effort_scale: null
    action_latency_steps: null
