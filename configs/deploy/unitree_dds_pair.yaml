# The deploy daemon, unchanged, on the unitree_dds backend against a simulated G1 peer it starts itself (tests):
#   g1stack deploy --profile configs/deploy/unitree_dds_pair.yaml --headless --duration 5 --report out/dds
# `hardware.simulated` starts the peer process itself (registry.simulated_pair("unitree_dds"): a test-unique DDS
# domain on interface lo, the MuJoCo G1 with its pelvis on a stand). To drive a peer you started by hand
# (`g1stack sim serve --transport dds`) with the robot's own profile, use unitree_dds_sim.yaml.
name: unitree_dds_pair
robot: g1_29dof
hardware:
  simulated: unitree_dds
  simulated_options:
    lease_s: 1.0                   # s: the peer forgets us 1 s after we die unannounced
policy:
  builtin: standing
  builtin_gains: hardware          # on the stand the training gains are fine
stand:
  duration_s: 1.0
run:
  blend_s: 0.5
safety:
  stale_max_age_ms: 100.0          # ms: the peer is a Python process on a shared machine (SIM_TIMING)
remote:
  enabled: true                    # the peer publishes wireless-remote bytes (DdsG1Device.set_wireless_remote)
startup:
  state: run
