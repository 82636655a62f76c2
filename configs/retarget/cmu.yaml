# CMU mocap skeleton (BVH conversion: root Hips, Y-up, 1 unit = 1/0.45 in) → Unitree G1 (29 DoF).
#
#   g1stack motion retarget 131_01_walk.bvh --format bvh --map configs/retarget/cmu.yaml -o walk.npz
#
# Schema: g1stack.train.retarget.mapping.RetargetMap (docs/retarget.md). Weights are mink FrameTask costs: per m
# of position error and per rad of orientation error. Orientation frames name two body axes (forward = body x,
# left = body y, up = body z) as directions between source joints; the first is kept exactly.
name: cmu
unit_m: 0.05644444                  # 0.0254 m / 0.45: the CMU ASF "length 0.45" (inch-like units)
up: y
fps: 50.0                           # output (training) rate, Hz; IK runs on the source resampled to it
lowpass_hz: null                    # e.g. 8.0 for a zero-phase Gaussian low-pass of joints and root
ground_tolerance_m: 0.005
root: Hips
leg:                                # source hip → knee → ankle, both legs: mean length / G1 leg = scale
  - [LeftHip, LeftKnee, LeftAnkle]
  - [RightHip, RightKnee, RightAnkle]
robot_leg: [left_hip_pitch_link, left_knee_link, left_ankle_roll_link]

bodies:
  - body: pelvis
    source: Hips
    position_weight: 10.0
    orientation_weight: 5.0
    orientation: {left: [RightHip, LeftHip], up: world}   # yaw and roll from the hips, pitch from the spine task
  - body: torso_link
    source: Chest
    position_weight: 0.5                # the G1 waist sits lower than the human chest joint: orientation matters
    orientation_weight: 3.0
    orientation: {up: [Chest, Neck], left: [RightShoulder, LeftShoulder]}
  # legs
  - body: left_hip_pitch_link         # its origin sits where the human hip joint does (roll link: 5 cm wider)
    source: LeftHip
    position_weight: 1.0
  - body: left_knee_link
    source: LeftKnee
    position_weight: 5.0
    offset_m: [0.0, 0.02, 0.0]     # the G1's legs are further apart than a scaled human's
  - body: left_ankle_roll_link
    source: LeftAnkle
    position_weight: 10.0
    offset_m: [0.0, 0.04, 0.0]     # feet under the G1's hips (a human walks on a narrower line)
    orientation_weight: [2.0, 0.2, 2.0]   # roll, pitch, yaw: the human foot pitches more than the G1 ankle allows
    orientation: {up: world, forward: [LeftAnkle, LeftToe]}  # flat, yaw from the toe (pitch cost low)
  - body: right_hip_pitch_link
    source: RightHip
    position_weight: 1.0
  - body: right_knee_link
    source: RightKnee
    position_weight: 5.0
    offset_m: [0.0, -0.02, 0.0]     # the G1's legs are further apart than a scaled human's
  - body: right_ankle_roll_link
    source: RightAnkle
    position_weight: 10.0
    offset_m: [0.0, -0.04, 0.0]     # feet under the G1's hips (a human walks on a narrower line)
    orientation_weight: [2.0, 0.2, 2.0]
    orientation: {up: world, forward: [RightAnkle, RightToe]}
  # arms (the G1's arms are shorter than the scaled human's: lower weights towards the hands)
  - body: left_shoulder_roll_link
    source: LeftShoulder
    position_weight: 1.0
  - body: left_elbow_link
    source: LeftElbow
    position_weight: 2.0
  - body: left_wrist_yaw_link
    source: LeftWrist
    position_weight: 1.0
  - body: right_shoulder_roll_link
    source: RightShoulder
    position_weight: 1.0
  - body: right_elbow_link
    source: RightElbow
    position_weight: 2.0
  - body: right_wrist_yaw_link
    source: RightWrist
    position_weight: 1.0

feet:                               # stance: every keypoint within height_m of its rest level and slower than speed
  - {body: left_ankle_roll_link, keypoints: [LeftAnkle, LeftToe]}
  - {body: right_ankle_roll_link, keypoints: [RightAnkle, RightToe]}

stance:
  height_m: 0.05                    # source metres above the keypoint's resting level
  speed_m_s: 0.35                   # source horizontal speed, m/s
  min_stance_s: 0.08
  min_swing_s: 0.08
  weight_scale: 5.0                 # stance foot weights × this: the pin wins over tracking
  swing_orientation_scale: 0.2      # swing foot orientation weights × this (heading unreliable when pointing down)

ik:
  solver: daqp
  iterations: 10
  first_iterations: 60
  tolerance: 1.0e-4
  damping: 0.5
  posture_weight: 0.02              # per rad from the default pose
  smooth_weight: 0.5                # per rad from the previous frame's solution
  joint_limits: soft                # inside the soft limits (hard: inside the hard limits)
  limit_margin_rad: 0.005
  floor_bodies: [left_ankle_roll_link, right_ankle_roll_link, left_knee_link, right_knee_link]  # never below z = 0
  collision_pairs:                  # kept ≥ collision_margin_m apart inside the QP
    - [[left_ankle_roll_link, left_knee_link], [right_ankle_roll_link, right_knee_link]]
    - [[left_elbow_link, left_wrist_pitch_link, left_wrist_yaw_link], [pelvis, torso_link, left_hip_roll_link, left_hip_yaw_link]]
    - [[right_elbow_link, right_wrist_pitch_link, right_wrist_yaw_link], [pelvis, torso_link, right_hip_roll_link, right_hip_yaw_link]]
  collision_margin_m: 0.005
