# CMU motion-capture BVH conversions and other Biovision-style BVH skeletons.
# Each canonical joint lists the joint names to try, first match wins. One map covers:
#   cmuconvert / Daz style (fairmotion 01_01, Xia):  Hips LHipJoint LeftUpLeg LeftLeg LeftFoot
#     LeftToeBase LowerBack Spine Spine1 Neck Neck1 Head LeftShoulder(clavicle) LeftArm
#     LeftForeArm LeftHand
#   3dsMax-friendly (bvh11 131_*):  Hips LHipJoint LeftHip LeftKnee LeftAnkle LeftToe lowerback
#     Chest Chest2 lowerneck Neck Head LeftCollar LeftShoulder(upper arm) LeftElbow LeftWrist
#   Biovision / MocapBank style:  Hips Chest Chest2 Neck Head LeftCollar LeftShoulder LeftElbow
#     LeftWrist LeftHip LeftKnee LeftAnkle (no toes: the ankle's End Site stands in)
#   Hips/Spine1..Spine4 style (animation-toolkit):  the arms hang from the highest SpineN
# A joint is named after the bone it rotates and sits at that bone's start.
convention: cmu
description: CMU BVH conversions and Biovision-style names (LeftUpLeg, LHipJoint, LeftHip)
joints:
  hips: [Hips]
  spine: [LowerBack, lowerback, Spine, Chest]
  chest: [Spine4, Spine3, Spine2, Spine1, Chest2, Chest]
  neck: [lowerneck, Neck]
  head: [Head]
  upper_arm_l: [LeftArm, LeftShoulder]
  forearm_l: [LeftForeArm, LeftElbow]
  hand_l: [LeftHand, LeftWrist]
  thigh_l: [LeftUpLeg, LeftHip]
  shin_l: [LeftLeg, LeftKnee]
  foot_l: [LeftFoot, LeftAnkle]
  toe_l: [LeftToeBase, LeftToe, LeftAnkle_end]
  upper_arm_r: [RightArm, RightShoulder]
  forearm_r: [RightForeArm, RightElbow]
  hand_r: [RightHand, RightWrist]
  thigh_r: [RightUpLeg, RightHip]
  shin_r: [RightLeg, RightKnee]
  foot_r: [RightFoot, RightAnkle]
  toe_r: [RightToeBase, RightToe, RightAnkle_end]
