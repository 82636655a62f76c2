# BeyondMimic's G1 motion-tracking policies (HybridRobotics/whole_body_tracking, task Tracking-Flat-G1-v0 and its
# Wo-State-Estimation variant), declared for g1stack. The ONNX carries joint names (Isaac Lab's joint order), kp, kd,
# the default pose, the action scale, the actor's term names, the tracked bodies, the anchor and the clip (behind a
# time_step input); it carries no term scales, clips or history, which the task sets to none. This contract declares
# the 154-value Wo-State-Estimation actor (the one deployed on real robots); the 160-value actor also lists
# motion_anchor_pos_b and base_lin_vel, which need a state estimator deploy does not have.
#
#   g1stack policy import policy.onnx --from beyondmimic --contract beyondmimic_g1_tracking -o runs/bm_dance.onnx
format: g1stack.declared_contract/1
control_dt: 0.02              # s: 200 Hz physics × decimation 4
physics_dt: 0.005
robot:
  variant: g1_29dof
  figures_from_variant: [effort, lower, upper]
  control_figures: variant     # default pose, kp and kd are the G1's (deploy checks them)
  effort: null
  lower: null
  upper: null
action:
  offset: default_pos         # JointPositionAction: q* = default + scale · a
  clip: null
observation:
  history_layout: term_major
  terms:                      # observation_names order; "command" is the motion command: joint pos, then joint vel
    - {name: motion_joint_pos, source_name: command, scale: 1.0, clip: null, history_length: 1}
    - {name: motion_joint_vel, source_name: command, scale: 1.0, clip: null, history_length: 1}
    - {name: motion_anchor_ori_b, source_name: motion_anchor_ori_b, scale: 1.0, clip: null, history_length: 1}
    - {name: base_ang_vel, source_name: base_ang_vel, scale: 1.0, clip: null, history_length: 1}
    - {name: joint_pos_rel, source_name: joint_pos, scale: 1.0, clip: null, history_length: 1}
    - {name: joint_vel, source_name: joint_vel, scale: 1.0, clip: null, history_length: 1}
    - {name: last_action, source_name: actions, scale: 1.0, clip: null, history_length: 1}
gait_clock: null
reference:
  start_step: 0
  pairing: previous_call      # motion_tracking_controller: a priming call at reset, then one step ahead per call
  past_end: hold_last         # the graph clamps the time step to the last frame
  heading: align_start_yaw    # remove the reference's start yaw and the robot's
commands: {}
