# Two 7-joint hands on Dynamixel X-series servos, one Protocol 2.0 bus (docs/hw/dynamixel.md): left hand ids 1–7,
# right hand ids 11–17, all XL330-M288, through one U2D2 (FTDI) adapter. Dex3-1-style joint names; the ranges are
# examples: take yours from the hand's URDF. Needs the dynamixel extra (pip install 'g1stack[dynamixel]').
# Open with `g1stack.hw_drivers.registry.open_backend("configs/hw/dynamixel_hands.yaml")`; a body on DDS plus these
# hands is a composite profile.
#
# Before the first run, with Dynamixel Wizard or the SDK: give every servo its id, set Baud_Rate to 6 (4 Mbaud) and
# Return_Delay_Time to 0, and `echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer` (the FTDI default
# of 16 ms would hold every reply that long). configure() checks ids, models, position mode, position limits,
# Status_Return_Level and that read_timeout_s covers the wire time; it refuses to start otherwise.
#
# Per servo: joint, id (0–252), model (xl330-m288, xl330-m077, xm430-w350, xm540-w270), direction (+1: a positive
# servo turn is a positive joint turn; −1: mounted the other way), zero_offset (rad, joint side: the joint angle at
# which the servo sits at its centre tick 2048), scale (joint units per servo radian: 1 on the horn; the pinion
# radius in m/rad for a linear gripper joint).
backend: dynamixel
joints: [left_hand_thumb_0_joint, left_hand_thumb_1_joint, left_hand_thumb_2_joint, left_hand_middle_0_joint,
         left_hand_middle_1_joint, left_hand_index_0_joint, left_hand_index_1_joint,
         right_hand_thumb_0_joint, right_hand_thumb_1_joint, right_hand_thumb_2_joint, right_hand_middle_0_joint,
         right_hand_middle_1_joint, right_hand_index_0_joint, right_hand_index_1_joint]
extra_joints:                    # rad, rad/s (XL330-M288 no-load 103 rev/min at 5 V), N·m (its stall torque 0.52)
  left_hand_thumb_0_joint:   {lower: -1.0472, upper: 1.0472, velocity: 10.8, effort: 0.52}
  left_hand_thumb_1_joint:   {lower: -0.7243, upper: 1.0472, velocity: 10.8, effort: 0.52}
  left_hand_thumb_2_joint:   {lower:  0.0,    upper: 1.7453, velocity: 10.8, effort: 0.52}
  left_hand_middle_0_joint:  {lower: -1.5708, upper: 0.0,    velocity: 10.8, effort: 0.52}
  left_hand_middle_1_joint:  {lower: -1.7453, upper: 0.0,    velocity: 10.8, effort: 0.52}
  left_hand_index_0_joint:   {lower: -1.5708, upper: 0.0,    velocity: 10.8, effort: 0.52}
  left_hand_index_1_joint:   {lower: -1.7453, upper: 0.0,    velocity: 10.8, effort: 0.52}
  right_hand_thumb_0_joint:  {lower: -1.0472, upper: 1.0472, velocity: 10.8, effort: 0.52}
  right_hand_thumb_1_joint:  {lower: -1.0472, upper: 0.7243, velocity: 10.8, effort: 0.52}
  right_hand_thumb_2_joint:  {lower: -1.7453, upper: 0.0,    velocity: 10.8, effort: 0.52}
  right_hand_middle_0_joint: {lower:  0.0,    upper: 1.5708, velocity: 10.8, effort: 0.52}
  right_hand_middle_1_joint: {lower:  0.0,    upper: 1.7453, velocity: 10.8, effort: 0.52}
  right_hand_index_0_joint:  {lower:  0.0,    upper: 1.5708, velocity: 10.8, effort: 0.52}
  right_hand_index_1_joint:  {lower:  0.0,    upper: 1.7453, velocity: 10.8, effort: 0.52}
limits: {kp_max: 50.0, kd_max: 5.0}   # N·m/rad, N·m·s/rad; a servo ignores the magnitudes (kp > 0 tracks q)
timing:
  read_timeout_s: 0.005          # s: one deadline for all 14 replies (0.95 ms of wire time at 4 Mbaud)
  stale_after_s: 0.05            # s: no fresh reply (or a Realtime_Tick that stopped) for this long → STALE
  damping_kd: 2.0                # > 0: the damping command holds the measured position with torque on
options:
  device: /dev/serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT000000-if00-port0   # your U2D2's name
  baudrate: 4000000              # baud: the servos' Baud_Rate register (6 = 4 Mbaud) and one of the SDK's rates
  protocol: 2.0
  slow_poll_s: 0.5               # s between Torque_Enable / Hardware_Error_Status / temperature polls
  max_temperature_c: 70.0        # °C: at or above → OVER_TEMPERATURE (the XL330 shuts down at 70)
  latency_budget_s: 0.001        # s the USB adapter may hold replies (latency_timer = 1 ms)
  servos:
    - {joint: left_hand_thumb_0_joint,   id:  1, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: left_hand_thumb_1_joint,   id:  2, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: left_hand_thumb_2_joint,   id:  3, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: left_hand_middle_0_joint,  id:  4, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: left_hand_middle_1_joint,  id:  5, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: left_hand_index_0_joint,   id:  6, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: left_hand_index_1_joint,   id:  7, model: xl330-m288, direction:  1, zero_offset: 0.0}
    - {joint: right_hand_thumb_0_joint,  id: 11, model: xl330-m288, direction: -1, zero_offset: 0.0}
    - {joint: right_hand_thumb_1_joint,  id: 12, model: xl330-m288, direction: -1, zero_offset: 0.0}
    - {joint: right_hand_thumb_2_joint,  id: 13, model: xl330-m288, direction: -1, zero_offset: 0.0}
    - {joint: right_hand_middle_0_joint, id: 14, model: xl330-m288, direction: -1, zero_offset: 0.0}
    - {joint: right_hand_middle_1_joint, id: 15, model: xl330-m288, direction: -1, zero_offset: 0.0}
    - {joint: right_hand_index_0_joint,  id: 16, model: xl330-m288, direction: -1, zero_offset: 0.0}
    - {joint: right_hand_index_1_joint,  id: 17, model: xl330-m288, direction: -1, zero_offset: 0.0}
