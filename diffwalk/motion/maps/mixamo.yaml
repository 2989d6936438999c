# Mixamo characters (Y Bot and others) exported with the standard "mixamorig:" namespace.
# Without the namespace the names are those of the cmu map, which then applies.
convention: mixamo
description: Mixamo rig (mixamorig:Hips, mixamorig:LeftUpLeg, ...)
joints:
  hips: [mixamorig:Hips]
  spine: [mixamorig:Spine]
  chest: [mixamorig:Spine2, mixamorig:Spine1]
  neck: [mixamorig:Neck]
  head: [mixamorig:Head]
  upper_arm_l: [mixamorig:LeftArm]
  forearm_l: [mixamorig:LeftForeArm]
  hand_l: [mixamorig:LeftHand]
  thigh_l: [mixamorig:LeftUpLeg]
  shin_l: [mixamorig:LeftLeg]
  foot_l: [mixamorig:LeftFoot]
  toe_l: [mixamorig:LeftToeBase]
  upper_arm_r: [mixamorig:RightArm]
  forearm_r: [mixamorig:RightForeArm]
  hand_r: [mixamorig:RightHand]
  thigh_r: [mixamorig:RightUpLeg]
  shin_r: [mixamorig:RightLeg]
  foot_r: [mixamorig:RightFoot]
  toe_r: [mixamorig:RightToeBase]
