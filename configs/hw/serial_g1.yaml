# A G1-shaped robot driven by Unitree GO-M8010-6 motors on two RS-485 ports (docs/hw/serial.md): legs + waist on
# one USB-RS485 adapter, arms on the other, ≤ 15 motors (ids 0–14) per port. The stock G1 does not expose its motors
# this way (it speaks DDS: configs/hw/unitree_dds_g1.yaml); this is the bus map of a robot built from GO-M8010-6s,
# with the G1 joint table for names and limits. Needs the serial extra (pip install 'g1stack[serial]').
# Open with `g1stack.hw_drivers.registry.open_backend("configs/hw/serial_g1.yaml")`.
#
# Per motor: joint, id (0–14, set in the motor with Unitree's motor tool), direction (+1: a positive rotor turn is a
# positive joint turn; −1: mounted the other way), zero_offset (rad, joint side: the joint angle at which the rotor
# reads 0 — measure it once with the joint at a known pose), gear_ratio (6.33 for the GO-M8010-6's own gearbox; times
# any external reduction).
backend: serial
robot: g1_29dof                  # joint limits (and the default joint list: all 29) come from this variant
limits: {kp_max: 500.0, kd_max: 50.0}   # N·m/rad, N·m·s/rad (the codec carries up to 25.6·6.33² ≈ 1025 joint side)
timing:
  read_timeout_s: 0.005          # s: read() waits this long for the cycle in flight
  stale_after_s: 0.05            # s: no fresh reply for this long → STALE
  damping_kd: 2.0                # N·m·s/rad, sent on deactivate (then BRAKE) and in place of a rejected command
options:
  reply_timeout_s: 0.002         # s per motor; the wire time of one exchange is 83 µs at 4 Mbaud
  max_temperature_c: 90.0        # °C: above → OVER_TEMPERATURE
  frozen_replies: 8              # identical FOC replies in a row that count as a frozen motor (0: off)
  low_latency: true              # ASYNC_LOW_LATENCY on FTDI adapters (skipped where unsupported)
  reopen_interval_s: 0.2         # s between reopen attempts after an adapter is unplugged
  ports:
    - device: /dev/ttyUSB0          # legs and waist: 15 motors; /dev/serial/by-id/… survives re-plugging
      baudrate: 4000000
      motors:
        - {joint: left_hip_pitch_joint,       id:  0, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_hip_roll_joint,        id:  1, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_hip_yaw_joint,         id:  2, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_knee_joint,            id:  3, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_ankle_pitch_joint,     id:  4, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_ankle_roll_joint,      id:  5, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_hip_pitch_joint,      id:  6, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_hip_roll_joint,       id:  7, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_hip_yaw_joint,        id:  8, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_knee_joint,           id:  9, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_ankle_pitch_joint,    id: 10, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_ankle_roll_joint,     id: 11, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: waist_yaw_joint,            id: 12, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: waist_roll_joint,           id: 13, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: waist_pitch_joint,          id: 14, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
    - device: /dev/ttyUSB1          # arms: 14 motors; /dev/serial/by-id/… survives re-plugging
      baudrate: 4000000
      motors:
        - {joint: left_shoulder_pitch_joint,  id:  0, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_shoulder_roll_joint,   id:  1, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_shoulder_yaw_joint,    id:  2, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_elbow_joint,           id:  3, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_wrist_roll_joint,      id:  4, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_wrist_pitch_joint,     id:  5, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_wrist_yaw_joint,       id:  6, direction:  1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_shoulder_pitch_joint, id:  7, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_shoulder_roll_joint,  id:  8, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_shoulder_yaw_joint,   id:  9, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_elbow_joint,          id: 10, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_wrist_roll_joint,     id: 11, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_wrist_pitch_joint,    id: 12, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: right_wrist_yaw_joint,      id: 13, direction: -1, zero_offset: 0.0, gear_ratio: 6.33}
