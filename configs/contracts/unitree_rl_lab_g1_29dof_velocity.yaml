# unitree_rl_lab's G1 29-DoF velocity policies (task Unitree-G1-29dof-Velocity) declared for g1stack: only what
# params/deploy.yaml leaves out. Joint order (joint_ids_map), default pose, kp/kd (stiffness/damping), the rate
# (step_dt), action scale and offset, the observation terms with their scales, clips and history, and the command
# ranges all come from deploy.yaml (the importer refuses a contract that says otherwise):
#
#   g1stack policy import logs/rsl_rl/<run>/exported/policy.onnx --from unitree_rl_lab \
#       --stack-config logs/rsl_rl/<run>/params/deploy.yaml --contract unitree_rl_lab_g1_29dof_velocity \
#       -o runs/unitree_walk.onnx
format: g1stack.declared_contract/1
source: unitree_rl_lab
physics_dt: 0.005             # s: velocity_env_cfg sim.dt (decimation 4 gives step_dt 0.02)
robot:
  variant: g1_29dof           # UNITREE_G1_29DOF_CFG: the 29 SDK motors of joint_sdk_names
  figures_from_variant: [effort, lower, upper]
  control_figures: policy      # Unitree's gains (kp 40-200) and pose, not g1stack's: deploy stands the robot at
                              # this default pose, sends these gains (bounded by the safety layer) and checks only
                              # effort and limits against the variant
  effort: null
  lower: null
  upper: null
