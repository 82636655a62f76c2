# mjlab's G1 velocity (walking) policies (mjlab 1.6, task Mjlab-Velocity-Flat-Unitree-G1), declared for g1stack.
# The ONNX carries joint names, kp, kd, the default pose, the action scale and the actor's terms with their scales,
# clips and history; below is only what mjlab applies in code:
#
#   g1stack policy import policy.onnx --from mjlab --contract mjlab_g1_velocity -o runs/mjlab_walk.onnx
#
# mjlab's velocity actor reads base_lin_vel (its IMU's linear velocity sensor), which a real G1 does not measure:
# deploy refuses such a policy until a state estimator fills it (the import itself succeeds).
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
  clip: null
gait_clock: null
commands:                     # the twist command's ranges in play mode (config/g1/env_cfgs.py), m/s and rad/s
  lin_vel_x: [-1.5, 2.0]
  lin_vel_y: [-1.0, 1.0]
  ang_vel_z: [-0.7, 0.7]
