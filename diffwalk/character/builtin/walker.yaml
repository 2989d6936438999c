# The ML-Agents "Walker" of the thesis (SPEC.md), 16 parts, 109 kg, sized as an adult of 1.8 m.
#
# Frames: Z up, X forward, Y left; every part frame is aligned with the world at rest, its
# origin at the joint. The thesis' (Unity's) joint axes map to ours as: Unity x (lateral,
# flexion) -> y for the legs, spine and head (positive bends the knee and tips the head
# down), -y for the arms (positive raises the arm forward and flexes the elbow);
# Unity y -> -z (twist/turn) for the spine, chest and head, but for the two-axis hips and
# shoulders the second axis is the swing that a walk needs, abduction: x on the left, -x on
# the right (positive moves the limb outwards); Unity z -> -x. Limits are the thesis' in degrees.
#
# Segment sizes (m): pelvis width 0.18 (hip joints at +-0.09), thigh 0.44, shin 0.44,
# ankle height 0.08, foot 0.24 x 0.10 x 0.06, spine 0.20, chest 0.24, neck 0.05,
# head radius 0.11 (top of head at 1.80), shoulders at +-0.20, upper arm 0.29,
# forearm 0.26, hand radius 0.05.
name: walker
defaults:
  drive: {stiffness: 40000, damping: 5000, max_force: 20000}
  armature: 0.01
  damping: 0.5
strength:
  # Drive gains and torque limits by name (``diffwalk imitate --strength NAME``; the drives above are
  # the preset ``file``, the thesis' servos). max_force bounds the norm of a joint's drive torques.
  thesis:
    description: the thesis' slerp drives (spring 40000, damper 5000, max force 20000), near-kinematic servos
    defaults: {stiffness: 40000, damping: 5000, max_force: 20000}
  human:
    description: >-
      human-scale: DeepMimic's humanoid3d (45 kg) gains and torque limits per kg, times 109 kg
      (x 2.42); two spine joints each take humanoid3d's chest. Hip 484 N m (4.4 N m/kg), knee
      363, ankle 218, shoulder 242, elbow 145, chest 484, neck 121.
    parts:
      spine: {stiffness: 2422, damping: 242, max_force: 484}  # chest
      chest: {stiffness: 2422, damping: 242, max_force: 484}  # chest
      head: {stiffness: 242, damping: 24, max_force: 121}  # neck
      upper_arm_l: {stiffness: 969, damping: 97, max_force: 242}  # shoulder
      upper_arm_r: {stiffness: 969, damping: 97, max_force: 242}  # shoulder
      forearm_l: {stiffness: 727, damping: 73, max_force: 145}  # elbow
      forearm_r: {stiffness: 727, damping: 73, max_force: 145}  # elbow
      thigh_l: {stiffness: 1211, damping: 121, max_force: 484}  # hip
      thigh_r: {stiffness: 1211, damping: 121, max_force: 484}  # hip
      shin_l: {stiffness: 1211, damping: 121, max_force: 363}  # knee
      shin_r: {stiffness: 1211, damping: 121, max_force: 363}  # knee
      foot_l: {stiffness: 969, damping: 97, max_force: 218}  # ankle
      foot_r: {stiffness: 969, damping: 97, max_force: 218}  # ankle
parts:
  - name: hips
    parent: null
    mass: 15
    pos: [0, 0, 0.98]
    shape: {type: capsule, radius: 0.10, from: [0, -0.07, 0], to: [0, 0.07, 0]}
  - name: spine
    parent: hips
    mass: 10
    pos: [0, 0, 0.08]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-15, 15]}
    shape: {type: capsule, radius: 0.10, from: [0, 0, 0.06], to: [0, 0, 0.14]}
  - name: chest
    parent: spine
    mass: 8
    pos: [0, 0, 0.20]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-15, 15]}
    shape: {type: capsule, radius: 0.10, from: [0, -0.08, 0.12], to: [0, 0.08, 0.12]}
  - name: head
    parent: chest
    mass: 6
    pos: [0, 0, 0.29]
    joint: {y: [-30, 10], -z: [-20, 20]}
    shape: {type: sphere, radius: 0.11, center: [0, 0, 0.13]}
  - name: upper_arm_l
    parent: chest
    mass: 4
    pos: [0, 0.20, 0.18]
    joint: {-y: [-60, 120], x: [-100, 100]}
    shape: {type: capsule, radius: 0.045, from: [0, 0, -0.04], to: [0, 0, -0.25]}
  - name: forearm_l
    parent: upper_arm_l
    mass: 3
    pos: [0, 0, -0.29]
    joint: {-y: [0, 160]}
    shape: {type: capsule, radius: 0.04, from: [0, 0, -0.03], to: [0, 0, -0.23]}
  - name: hand_l
    parent: forearm_l
    mass: 2
    pos: [0, 0, -0.26]
    shape: {type: sphere, radius: 0.05, center: [0, 0, -0.05]}
  - name: upper_arm_r
    parent: chest
    mass: 4
    pos: [0, -0.20, 0.18]
    joint: {-y: [-60, 120], -x: [-100, 100]}
    shape: {type: capsule, radius: 0.045, from: [0, 0, -0.04], to: [0, 0, -0.25]}
  - name: forearm_r
    parent: upper_arm_r
    mass: 3
    pos: [0, 0, -0.29]
    joint: {-y: [0, 160]}
    shape: {type: capsule, radius: 0.04, from: [0, 0, -0.03], to: [0, 0, -0.23]}
  - name: hand_r
    parent: forearm_r
    mass: 2
    pos: [0, 0, -0.26]
    shape: {type: sphere, radius: 0.05, center: [0, 0, -0.05]}
  - name: thigh_l
    parent: hips
    mass: 14
    pos: [0, 0.09, -0.02]
    joint: {y: [-90, 60], x: [-40, 40]}
    shape: {type: capsule, radius: 0.07, from: [0, 0, -0.06], to: [0, 0, -0.38]}
  - name: shin_l
    parent: thigh_l
    mass: 7
    pos: [0, 0, -0.44]
    joint: {y: [0, 120]}
    shape: {type: capsule, radius: 0.05, from: [0, 0, -0.05], to: [0, 0, -0.39]}
  - name: foot_l
    parent: shin_l
    mass: 5
    pos: [0, 0, -0.44]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-20, 20]}
    shape: {type: box, size: [0.24, 0.10, 0.06], center: [0.05, 0, -0.05]}
  - name: thigh_r
    parent: hips
    mass: 14
    pos: [0, -0.09, -0.02]
    joint: {y: [-90, 60], -x: [-40, 40]}
    shape: {type: capsule, radius: 0.07, from: [0, 0, -0.06], to: [0, 0, -0.38]}
  - name: shin_r
    parent: thigh_r
    mass: 7
    pos: [0, 0, -0.44]
    joint: {y: [0, 120]}
    shape: {type: capsule, radius: 0.05, from: [0, 0, -0.05], to: [0, 0, -0.39]}
  - name: foot_r
    parent: shin_r
    mass: 5
    pos: [0, 0, -0.44]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-20, 20]}
    shape: {type: box, size: [0.24, 0.10, 0.06], center: [0.05, 0, -0.05]}
