# The real G1 (29-DoF) on its low-level DDS interface. Read docs/deploy/robot_setup.md first: robot on the gantry,
# Unitree's built-in controller released, this PC on 192.168.123.0/24. Then:
#   sudo -E g1stack deploy --profile configs/deploy/g1_real.yaml       (or as a user with rtprio, see the docs)
#   g1stack ctl status; g1stack ctl load-policy POLICY.onnx; g1stack ctl stand; g1stack ctl run; g1stack ctl stop
name: g1_real
robot: g1_29dof
hardware:
  profile: ../hw/unitree_dds_g1.yaml
  options:
    interface: enp3s0              # the PC's port on the robot network (`ip -br addr`); EDIT for your PC
    domain_id: 0                   # the robot's DDS domain
policy:
  path: null                       # load one with `g1stack ctl load-policy PATH` (only in DAMP/PASSIVE)
loop:
  writer_rate_hz: 500.0            # Hz: the robot's LowCmd/LowState rate
  missed_deadlines_to_damp: 3
  decay_s: 0.05                    # s
  shutdown_damping_s: 0.5          # s of damping before the motors are disabled
realtime:
  enabled: true                    # SCHED_FIFO: needs root, CAP_SYS_NICE or an rtprio limit (robot_setup.md)
  writer_priority: 90
  policy_priority: 80
  cpus: []                         # e.g. [2, 3] with isolcpus=2,3 on the kernel command line
stand:
  duration_s: 3.0                  # s: slow on the real robot
  gain_scale: {}                   # the RobotSpec (training) gains: enough on the gantry. Standing unaided with a
                                   # PD hold needs far stiffer ankles (sim: ×10); untested on hardware — raise
                                   # carefully, feet on the ground, gantry slack.
run:
  blend_s: 1.0
safety:
  fall_max_tilt: 0.8               # rad (46°)
  action_limit_action: estop       # a policy that diverged once will again
  max_temperature_c: 85.0          # °C
remote:
  enabled: true                    # L2+B damp, L2+A stand, R1+A run, select or L2+R2 estop, L2+start reset
keyboard: false
telemetry:
  session_root: runs/deploy
  blackbox_s: 120.0
startup:
  state: damp                      # damping as soon as the daemon runs: the robot hangs limp but damped
