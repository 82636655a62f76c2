# sim2sim over the robot's own transport: configs/deploy/g1_real.yaml, the real robot's profile, with ONLY
# hardware.options.interface and domain_id changed (and the name; tests/deploy/test_unitree_dds_sim_profile.py
# checks that nothing else differs). It drives the simulated G1 served on loopback DDS (docs/sim.md, "The G1 on DDS"):
#   g1stack sim serve --transport dds          # terminal 1: the robot, hanging in its band (its gantry)
#   g1stack deploy --profile configs/deploy/unitree_dds_sim.yaml --policy g1_squat_deepmimic    # terminal 2
#   g1stack ctl stand; g1stack ctl run         # or the remote chords on terminal 1: `press L2+A`, `press R1+A`
#   then `band off` on terminal 1: the robot stands on its own. Scripted: `sim serve ... --release-band-after 4`
#   and `deploy ... --startup run --headless --duration 20 --report DIR` (STAND 3 s, RUN; the band lets go at 4 s).
# The robot's procedure, unchanged: the daemon starts damping (the robot hangs in the band as on its gantry).
# For the self-contained test pair (the daemon starts its own peer, on a stand) see unitree_dds_pair.yaml.
name: unitree_dds_sim
robot: g1_29dof
hardware:
  profile: ../hw/unitree_dds_g1.yaml
  options:
    interface: lo                  # CHANGED from g1_real: loopback, where `g1stack sim serve` listens
    domain_id: 1                   # CHANGED from g1_real: the simulators' domain (`sim serve --domain`)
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
