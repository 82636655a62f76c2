# holosoma's G1 29-DoF locomotion policies (holosoma-inference 0.1.3: models/loco/g1_29dof/{ppo,fastsac}_g1_29dof.onnx)
# declared for g1stack. The ONNX files carry dof_names, kp, kd and command_ranges; everything below is what
# holosoma_inference applies in code (config_values/observation.py loco_g1_29dof, task.py locomotion,
# robot.py g1_29dof, policies/base.py and locomotion.py), written down once:
#
#   g1stack policy fetch holosoma_g1_29dof_loco_ppo         # the pinned file, into the cache; prints its path
#   g1stack policy import PATH --from holosoma --contract holosoma_g1_29dof_loco -o runs/holosoma_walk.onnx
#
# Joint names, kp and kd come from the file (the importer refuses a contract that says otherwise).
format: g1stack.declared_contract/1
source: holosoma
control_dt: 0.02              # s: rl_rate 50
physics_dt: 0.005             # s: 200 Hz simulation, decimation 4
onnx: {input: actor_obs, output: action}
robot:
  variant: g1_29dof
  figures_from_variant: [effort, lower, upper]
  control_figures: variant     # default pose, kp and kd are the G1's (deploy checks them)
  # default_dof_angles (rad), in dof_names order: legs, waist, left arm, right arm
  default_pos: [-0.312, 0.0, 0.0, 0.669, -0.363, 0.0,
                -0.312, 0.0, 0.0, 0.669, -0.363, 0.0,
                0.0, 0.0, 0.0,
                0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0,
                0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
  effort: null
  lower: null
  upper: null
action:
  scale: 0.25                 # policy_action_scale: q* = default + 0.25 · clip(a, ±100)
  offset: default_pos
  clip: 100.0
observation:
  history_layout: term_major  # history_length 1
  # loco_g1_29dof, concatenated sorted by holosoma's names (obs_terms_sorted): 100 values
  terms:
    - {name: last_action, source_name: actions, scale: 1.0, clip: null, history_length: 1}
    - {name: base_ang_vel, source_name: base_ang_vel, scale: 0.25, clip: null, history_length: 1}
    - {name: yaw_rate_command, source_name: command_ang_vel, scale: 1.0, clip: null, history_length: 1}
    - {name: lin_vel_command, source_name: command_lin_vel, scale: 1.0, clip: null, history_length: 1}
    - {name: gait_phase_cos, source_name: cos_phase, scale: 1.0, clip: null, history_length: 1}
    - {name: joint_pos_rel, source_name: dof_pos, scale: 1.0, clip: null, history_length: 1}
    - {name: joint_vel, source_name: dof_vel, scale: 0.05, clip: null, history_length: 1}
    - {name: projected_gravity, source_name: projected_gravity, scale: 1.0, clip: null, history_length: 1}
    - {name: gait_phase_sin, source_name: sin_phase, scale: 1.0, clip: null, history_length: 1}
gait_clock:
  period_s: 1.0               # gait_period
  start_phase: [0.0, 3.141592653589793]        # left foot 0, right foot π
  stand_phase: [3.141592653589793, 3.141592653589793]
  stand_below: 0.01           # |(vx, vy)| and |yaw rate| below this: standing
reference: null               # a walking policy: no reference clip in the graph
