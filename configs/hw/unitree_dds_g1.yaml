# The real G1 (29-DoF rev 1.0) on its low-level DDS interface, rt/lowcmd + rt/lowstate (docs/hw/unitree_dds.md).
# BEFORE activating: the robot hangs on its gantry and Unitree's built-in controller is released (damping, then
# L2+R2 on the remote, or the motion-switcher release); otherwise two controllers command the motors.
# Needs the dds extra: scripts/install_cyclonedds.sh (cyclonedds 0.10.2; never 11.x).
backend: unitree_dds
robot: g1_29dof                  # joint limits (and the default joint list: all 29) come from this variant
limits: {kp_max: 500.0, kd_max: 50.0}   # N·m/rad, N·m·s/rad: above the 350 N·m/rad standby hold of the hips
timing:
  read_timeout_s: 0.005          # s: 2.5 LowState_ periods at 500 Hz
  stale_after_s: 0.05            # s: 25 periods without an advancing tick → STALE
  damping_kd: 2.0                # N·m·s/rad, sent on deactivate and in place of a rejected command
options:
  interface: enp3s0              # the PC's port on the robot network 192.168.123.0/24 (`ip -br addr`)
  domain_id: 0                   # the robot's DDS domain
  variant: g1_29dof              # joint → motor-slot map; expects mode_machine 5 from LowState_
  mode_machine: null             # null: the variant's (5); activation is refused on any other robot
  mode_pr: 0                     # PR: ankles and waist as serial pitch/roll joints (AB is not supported)
  state_timeout_s: 2.0           # s: configure waits this long for the first LowState_
  lease_s: null                  # s: DDS lease of our participant (null: Cyclone's 10 s)
  deactivate: disable            # disable (passive after the damping command) | damping (last command = damping)
