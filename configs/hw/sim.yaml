# The MuJoCo G1 as a hardware backend (docs/hw/sim.md): the deploy daemon runs against it exactly as against
# the real robot. Open with `g1stack.hw_drivers.registry.open_backend("configs/hw/sim.yaml")`.
backend: sim
robot: g1_29dof                  # joint limits (and the default joint list) come from this variant
# joints: [...]                  # default: all 29 joints; a subset leaves the rest holding the default pose
timing:
  read_timeout_s: 0.005          # s
  stale_after_s: 0.05            # s
  damping_kd: 2.0                # N·m·s/rad, sent on deactivate
options:
  mode: realtime                 # realtime (physics thread) | lockstep (the owner calls backend.step(n))
  realtime_factor: 1.0           # simulated s per wall-clock s
  variant: g1_29dof              # the MuJoCo model simulated
  hold: band                     # fixed (pelvis welded on a stand) | band (elastic band) | none (free)
  band_stiffness: 1000.0         # N/m
  band_damping: 200.0            # N·s/m
  band_height: null              # m above the floor; null = standing pelvis height + band_lift
  band_lift: 0.05                # m
  band_body: pelvis              # pelvis | torso_link (where Unitree's simulator and `g1stack sim serve` hook it)
  band_release_after_s: null     # s (simulated) after the first command with a gain; null = never released
  fixed_lift: 0.3                # m above standing height, hold: fixed only
  gravity_compensation: null     # null = on for hold: fixed only (weightless links)
  self_collision: null           # null = off for hold: fixed only
  latency_s: 0.0                 # s, command latency, rounded up to whole 5 ms physics steps
  mass_scale: 1.0                # perturbation: body masses and inertias × this
  foot_friction: null            # perturbation: absolute foot friction; null = the model's
  kp_scale: 1.0                  # perturbation: applied stiffness = commanded kp × this
  kd_scale: 1.0                  # perturbation: applied damping = commanded kd × this
  effort_scale: 1.0              # perturbation: torque limits × this
  joint_pos_noise_std: 0.0       # rad
  joint_vel_noise_std: 0.0       # rad/s
  gyro_noise_std: 0.0            # rad/s
  accel_noise_std: 0.0           # m/s²
  quat_noise_std: 0.0            # rad
  expose_base_lin_vel: false     # privileged pelvis velocity (no such sensor on the real G1)
  seed: 0
