# CMU ASF/AMC bone names kept in BVH (root, lfemur, ltibia, lhumerus, ...). Each joint is named
# after the bone it rotates and sits at the bone's start: lradius at the elbow, lwrist at the
# wrist, lfoot at the ankle.
convention: cmu_asf
description: CMU ASF bone names (root, lowerback, lfemur, ltibia, lhumerus, lradius, ...)
joints:
  hips: [root]
  spine: [lowerback]
  chest: [thorax, upperback]
  neck: [lowerneck]
  head: [head]
  upper_arm_l: [lhumerus]
  forearm_l: [lradius]
  hand_l: [lwrist, lhand]
  thigh_l: [lfemur]
  shin_l: [ltibia]
  foot_l: [lfoot]
  toe_l: [ltoes]
  upper_arm_r: [rhumerus]
  forearm_r: [rradius]
  hand_r: [rwrist, rhand]
  thigh_r: [rfemur]
  shin_r: [rtibia]
  foot_r: [rfoot]
  toe_r: [rtoes]
