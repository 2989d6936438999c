# SMPL body model joint names (AMASS and other SMPL motions exported to BVH). An example of a
# user map: retargeting finds it here automatically. SMPL's "left_shoulder" is the upper-arm
# joint (its clavicle is "left_collar"), "left_foot" the ball of the foot.
convention: smpl
description: SMPL joint names (pelvis, left_hip, left_knee, left_ankle, left_foot, ...)
joints:
  hips: pelvis
  spine: spine1
  chest: spine3
  neck: neck
  head: head
  upper_arm_l: left_shoulder
  forearm_l: left_elbow
  hand_l: left_wrist
  thigh_l: left_hip
  shin_l: left_knee
  foot_l: left_ankle
  toe_l: left_foot
  upper_arm_r: right_shoulder
  forearm_r: right_elbow
  hand_r: right_wrist
  thigh_r: right_hip
  shin_r: right_knee
  foot_r: right_ankle
  toe_r: right_foot
