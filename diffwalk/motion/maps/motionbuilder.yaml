# Autodesk MotionBuilder / HumanIK characters with the default "Character1_" prefix.
convention: motionbuilder
description: MotionBuilder HumanIK names (Character1_Hips, Character1_LeftUpLeg, ...)
joints:
  hips: [Character1_Hips]
  spine: [Character1_Spine]
  chest: [Character1_Spine2, Character1_Spine1]
  neck: [Character1_Neck]
  head: [Character1_Head]
  upper_arm_l: [Character1_LeftArm]
  forearm_l: [Character1_LeftForeArm]
  hand_l: [Character1_LeftHand]
  thigh_l: [Character1_LeftUpLeg]
  shin_l: [Character1_LeftLeg]
  foot_l: [Character1_LeftFoot]
  toe_l: [Character1_LeftToeBase]
  upper_arm_r: [Character1_RightArm]
  forearm_r: [Character1_RightForeArm]
  hand_r: [Character1_RightHand]
  thigh_r: [Character1_RightUpLeg]
  shin_r: [Character1_RightLeg]
  foot_r: [Character1_RightFoot]
  toe_r: [Character1_RightToeBase]
