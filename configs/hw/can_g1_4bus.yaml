# The 29 G1 joints as MIT-protocol CAN motors on FOUR 1 Mbit/s buses (docs/hw/can.md, docs/hw/buses.md): the motor
# table of can_g1.yaml split per limb, one `can` part per bus, joined by the composite backend. One worker thread per
# bus (parallel: true) writes and reads its bus while the others do theirs, and read() returns one RobotState with one
# timestamp for all 29 joints: a cycle takes as long as the busiest bus (8 motors, ~1.9 ms of wire time at 500 Hz),
# not the sum of the four.
#
# Bring the buses up first (each: bitrate 1000000):
#   for i in 0 1 2 3; do sudo ip link set can$i type can bitrate 1000000 && sudo ip link set up can$i; done
# Which joint is on which bus is this file: move a motor's line to another part to rewire it (at most ~8 motors per
# bus at 500 Hz; the can ids must stay unique per bus, and a Damiao's reply_id unique on its bus).
# A bus that stops answering while the others go on (a cut cable) reads DISCONNECTED on exactly its joints after
# bus_lost_after_s; the deploy daemon damps at once, naming them, and the other buses keep their cycle time.
backend: composite
options:
  parallel: true                 # one worker thread per bus; false: one bus after the other (the bench's baseline)
  bus_lost_after_s: 0.05         # s a bus may answer nothing before its joints read DISCONNECTED
  parts:
    - backend: can               # bus 0: left leg + waist yaw (7 motors)
      robot: g1_29dof
      joints: [left_hip_pitch_joint, left_hip_roll_joint, left_hip_yaw_joint, left_knee_joint, left_ankle_pitch_joint, left_ankle_roll_joint, waist_yaw_joint]
      limits: {kp_max: 500.0, kd_max: 50.0}
      timing: {read_timeout_s: 0.005, stale_after_s: 0.05, damping_kd: 2.0}
      options:
        interface: socketcan
        channel: can0
        bitrate: 1000000
        host_id: 0
        max_temperature_c: 80.0
        motors:
          - {joint: left_hip_pitch_joint,        can_id:  1, model: ak10-9-v1.1,  direction: +1, zero_offset: 0.0, gear_ratio: 1.4, reply_id: null}
          - {joint: left_hip_roll_joint,         can_id:  2, model: ak10-9-v1.1,  direction: +1, zero_offset: 0.0, gear_ratio: 2.2, reply_id: null}
          - {joint: left_hip_yaw_joint,          can_id:  3, model: ak10-9-v1.1,  direction: +1, zero_offset: 0.0, gear_ratio: 1.4, reply_id: null}
          - {joint: left_knee_joint,             can_id:  4, model: ak10-9-v1.1,  direction: +1, zero_offset: 0.0, gear_ratio: 2.2, reply_id: null}
          - {joint: left_ankle_pitch_joint,      can_id:  5, model: dm8009,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x85}
          - {joint: left_ankle_roll_joint,       can_id:  6, model: dm8009,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x86}
          - {joint: waist_yaw_joint,             can_id: 13, model: ak10-9-v1.1,  direction: +1, zero_offset: 0.0, gear_ratio: 1.4, reply_id: null}
    - backend: can               # bus 1: right leg + waist roll (7 motors)
      robot: g1_29dof
      joints: [right_hip_pitch_joint, right_hip_roll_joint, right_hip_yaw_joint, right_knee_joint, right_ankle_pitch_joint, right_ankle_roll_joint, waist_roll_joint]
      limits: {kp_max: 500.0, kd_max: 50.0}
      timing: {read_timeout_s: 0.005, stale_after_s: 0.05, damping_kd: 2.0}
      options:
        interface: socketcan
        channel: can1
        bitrate: 1000000
        host_id: 0
        max_temperature_c: 80.0
        motors:
          - {joint: right_hip_pitch_joint,       can_id:  7, model: ak10-9-v1.1,  direction: -1, zero_offset: 0.0, gear_ratio: 1.4, reply_id: null}
          - {joint: right_hip_roll_joint,        can_id:  8, model: ak10-9-v1.1,  direction: -1, zero_offset: 0.0, gear_ratio: 2.2, reply_id: null}
          - {joint: right_hip_yaw_joint,         can_id:  9, model: ak10-9-v1.1,  direction: -1, zero_offset: 0.0, gear_ratio: 1.4, reply_id: null}
          - {joint: right_knee_joint,            can_id: 10, model: ak10-9-v1.1,  direction: -1, zero_offset: 0.0, gear_ratio: 2.2, reply_id: null}
          - {joint: right_ankle_pitch_joint,     can_id: 11, model: dm8009,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x8B}
          - {joint: right_ankle_roll_joint,      can_id: 12, model: dm8009,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x8C}
          - {joint: waist_roll_joint,            can_id: 14, model: dm8009,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x8E}
    - backend: can               # bus 2: waist pitch + left arm (8 motors)
      robot: g1_29dof
      joints: [waist_pitch_joint, left_shoulder_pitch_joint, left_shoulder_roll_joint, left_shoulder_yaw_joint, left_elbow_joint, left_wrist_roll_joint, left_wrist_pitch_joint, left_wrist_yaw_joint]
      limits: {kp_max: 500.0, kd_max: 50.0}
      timing: {read_timeout_s: 0.005, stale_after_s: 0.05, damping_kd: 2.0}
      options:
        interface: socketcan
        channel: can2
        bitrate: 1000000
        host_id: 0
        max_temperature_c: 80.0
        motors:
          - {joint: waist_pitch_joint,           can_id: 15, model: dm8009,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x8F}
          - {joint: left_shoulder_pitch_joint,   can_id: 16, model: dm8006,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x90}
          - {joint: left_shoulder_roll_joint,    can_id: 17, model: dm8006,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x91}
          - {joint: left_shoulder_yaw_joint,     can_id: 18, model: dm8006,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x92}
          - {joint: left_elbow_joint,            can_id: 19, model: dm8006,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x93}
          - {joint: left_wrist_roll_joint,       can_id: 20, model: dm8006,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x94}
          - {joint: left_wrist_pitch_joint,      can_id: 21, model: dm4310,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x95}
          - {joint: left_wrist_yaw_joint,        can_id: 22, model: dm4310,       direction: +1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x96}
    - backend: can               # bus 3: right arm (7 motors)
      robot: g1_29dof
      joints: [right_shoulder_pitch_joint, right_shoulder_roll_joint, right_shoulder_yaw_joint, right_elbow_joint, right_wrist_roll_joint, right_wrist_pitch_joint, right_wrist_yaw_joint]
      limits: {kp_max: 500.0, kd_max: 50.0}
      timing: {read_timeout_s: 0.005, stale_after_s: 0.05, damping_kd: 2.0}
      options:
        interface: socketcan
        channel: can3
        bitrate: 1000000
        host_id: 0
        max_temperature_c: 80.0
        motors:
          - {joint: right_shoulder_pitch_joint,  can_id: 23, model: dm8006,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x97}
          - {joint: right_shoulder_roll_joint,   can_id: 24, model: dm8006,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x98}
          - {joint: right_shoulder_yaw_joint,    can_id: 25, model: dm8006,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x99}
          - {joint: right_elbow_joint,           can_id: 26, model: dm8006,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x9A}
          - {joint: right_wrist_roll_joint,      can_id: 27, model: dm8006,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x9B}
          - {joint: right_wrist_pitch_joint,     can_id: 28, model: dm4310,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x9C}
          - {joint: right_wrist_yaw_joint,       can_id: 29, model: dm4310,       direction: -1, zero_offset: 0.0, gear_ratio: 1.0, reply_id: 0x9D}
