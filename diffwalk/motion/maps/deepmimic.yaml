# DeepMimic's humanoid3d (diffwalk.motion.deepmimic, also mocap/walk.bvh). It has no spine
# joint (the chest hangs from the root) and no separate neck: its "neck" joint carries the
# head. The toes are the End Sites that diffwalk adds at the toe tips of the foot boxes.
convention: deepmimic
description: DeepMimic humanoid3d (root, chest, neck, right_hip, right_knee, ...)
joints:
  hips: [root]
  spine: null
  chest: [chest]
  neck: null
  head: [neck]
  upper_arm_l: [left_shoulder]
  forearm_l: [left_elbow]
  hand_l: [left_wrist]
  thigh_l: [left_hip]
  shin_l: [left_knee]
  foot_l: [left_ankle]
  toe_l: [left_ankle_end]
  upper_arm_r: [right_shoulder]
  forearm_r: [right_elbow]
  hand_r: [right_wrist]
  thigh_r: [right_hip]
  shin_r: [right_knee]
  foot_r: [right_ankle]
  toe_r: [right_ankle_end]
