# mjlab's G1 motion-tracking policies (mjlab 1.6, task Mjlab-Tracking-Flat-Unitree-G1, its exporter
# tasks/tracking/rl/runner.py), declared for g1stack. The ONNX carries joint names, kp, kd, the default pose, the
# action scale, the actor's terms with their scales, clips and history, the tracked bodies, the anchor and the clip
# itself (behind a time_step input); below is only what mjlab applies in code:
#
#   g1stack policy import policy.onnx --from mjlab --contract mjlab_g1_tracking -o runs/mjlab_dance.onnx
#   g1stack deploy --backend sim --policy runs/mjlab_dance.onnx
#
# The importer counts the clip's frames from the graph's constants (reference.num_frames) and refuses a contract
# that contradicts the file.
format: g1stack.declared_contract/1
control_dt: 0.02              # s: 200 Hz physics (timestep 0.005) × decimation 4
physics_dt: 0.005
robot:
  variant: g1_29dof
  figures_from_variant: [effort, lower, upper]
  control_figures: variant     # default pose, kp and kd are the G1's (deploy checks them)
  effort: null
  lower: null
  upper: null
action:
  offset: default_pos         # JointPositionAction: q* = default + scale · a (use_default_offset)
  clip: null                  # no action clip in the task
gait_clock: null
reference:
  start_step: 0               # play from the clip's start
  pairing: previous_call      # motion_tracking_controller: a priming call at reset, then one step ahead per call
  past_end: hold_last         # the graph clamps the time step to the last frame
  heading: align_start_yaw    # remove the reference's start yaw and the robot's
commands: {}
