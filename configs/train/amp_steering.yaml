# AMP as the notes define it, steered: a discriminator on motion-data transitions of the retargeted walk gives the
# style reward, the heading-velocity task the task reward (r = 0.5 r_G + 0.5 r_S), and the policy sees no reference
# and no phase, only its state and the commanded velocity (the contract's velocity_command term, which deploy fills
# from `g1stack ctl set-command velocity VX VY WZ` and the remote's sticks).
#
#   g1stack motion retarget ../shared/data/mocap/cmu/131_01_walk.bvh --map configs/retarget/cmu.yaml \
#       --start 4.0 --end 6.0 -o out/retarget/cmu_walk.npz
#   g1stack train --config configs/train/amp_steering.yaml
#
# A walking gait from style alone takes far more samples than a 2-core CPU gives in an hour (the notes' AMP runs
# use billions of steps); this preset is the recipe, not a trained result.
extends: deepmimic_cmu_walk.yaml
method: amp
env:
  command_input: true           # the heading command in the observation
  reference_input: false        # no reference terms, no phase
  start_mode: uniform           # reference state initialisation anywhere in the clip
  hold_after_end_s: 10.0        # episodes outlive the 2-s clip: nothing is tracked
  max_episode_s: 10.0
  terminations:                 # nothing compares with the reference: a fall is a forbidden contact
    anchor_z_error: null
    anchor_gravity_z_error: null
    end_effector_z_error: null
    max_body_error: null
    forbidden_contact: true
amp:
  task: heading_velocity
  heading_velocity:
    speed: [0.0, 1.0]           # m/s
    heading: [-3.14159, 3.14159]
warm_start:
  enabled: false                # the warm start fits the PD-to-reference action, which needs the reference
eval:
  every: 0                      # the frame-0 tracking evaluation measures the reference, which this policy ignores
