# The deploy daemon against the MuJoCo G1 in real time, standing on its own (docs/deploy/daemon.md, "sim2sim"):
#   g1stack deploy --profile configs/deploy/sim_standing.yaml --headless --duration 60 --report out/sim2sim
# The robot starts standing in the simulator, so the daemon goes straight to STAND and then RUN (startup: run).
name: sim_standing
robot: g1_29dof                    # G1 variant: default pose, gains, limits
hardware:
  profile: ../hw/sim.yaml          # relative to this file
  options:
    mode: realtime                 # the physics runs on its own thread at wall-clock speed
    hold: none                     # free: no elastic band, no stand (band | fixed for tests)
policy:
  builtin: standing                # the PD-to-default standing policy, written into the session folder
  builtin_gains: stand             # its action kp/kd = the STAND gains below (the 10 Hz training gains fall)
  builtin_gain: 0.25               # proportional correction, dimensionless, [0, 1/3)
loop:
  writer_rate_hz: 500.0            # Hz: command writer + backend reads
  control_dt: null                 # s: null = the policy's control_dt (0.02)
  missed_deadlines_to_damp: 3      # K: policy periods without a command before the writer decays to damping
  decay_s: 0.05                    # s: writer blend into damping after K missed deadlines
  rebase_after_periods: 1.0        # periods late before the schedule re-bases instead of catching up
  first_state_timeout_s: 3.0       # s
  shutdown_damping_s: 0.2          # s of damping before the backend is closed
  gil_switch_interval_s: 0.001     # s: sys.setswitchinterval
  gc_freeze: true
realtime:
  enabled: false                   # SCHED_FIFO for the writer/policy threads (a note is logged if refused)
  writer_priority: 90
  policy_priority: 80
  cpus: []                         # pin the writer and policy threads to these CPUs (empty: no pinning)
stand:
  duration_s: 0.5                  # s: measured pose → default pose, damping → stand gains
  gain_scale:                      # stand kp/kd = RobotSpec kp/kd × factor (first matching pattern wins)
    "*ankle*": 10.0                # 28.5 → 285 N·m/rad: above m·g·h ≈ 230 N·m/rad for two ankles
    "*hip*": 4.0
    "*knee*": 4.0
    "waist_*": 6.0
run:
  blend_s: 0.5                     # s: STAND → policy hand-over
  max_velocity: [1.0, 0.5, 1.0]    # |vx| m/s, |vy| m/s, |yaw rate| rad/s for `ctl set-command`
safety:                            # g1stack.deploy.safety.SafetyConfig; everything else at its default
  fall_max_tilt: 0.6               # rad (34°): the robot is standing; anything close to that is a fall
control:
  enabled: true
  socket: null                     # null: $XDG_RUNTIME_DIR/g1stack/deploy.sock or /tmp/g1stack-<uid>/deploy.sock
remote:
  enabled: false                   # the sim backend has no remote
keyboard: false
telemetry:
  session_root: runs/deploy        # sessions: runs/deploy/<YYYYmmdd-HHMMSS>-sim_standing
  blackbox_s: 60.0                 # s of ticks kept in the blackbox ring
  writer_log_s: 10.0               # s of writer cycles kept
  dump_on_fault: true
  max_fault_dumps: 20
  log_level: INFO
startup:
  state: run                       # passive | damp | stand | run (STAND, then RUN once the blend is complete)
