# Bandai Namco Research Motiondataset. joint_Root is a floor-level root above Hips; the bones
# point along their local X, so the rest pose is not upright (the rotations stand it up).
convention: bandai_namco
description: Bandai Namco Research Motiondataset (joint_Root, UpperLeg_L, LowerArm_R, ...)
joints:
  hips: [Hips]
  spine: [Spine]
  chest: [Chest]
  neck: [Neck]
  head: [Head]
  upper_arm_l: [UpperArm_L]
  forearm_l: [LowerArm_L]
  hand_l: [Hand_L]
  thigh_l: [UpperLeg_L]
  shin_l: [LowerLeg_L]
  foot_l: [Foot_L]
  toe_l: [Toes_L]
  upper_arm_r: [UpperArm_R]
  forearm_r: [LowerArm_R]
  hand_r: [Hand_R]
  thigh_r: [UpperLeg_R]
  shin_r: [LowerLeg_R]
  foot_r: [Foot_R]
  toe_r: [Toes_R]
