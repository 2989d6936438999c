# The Mixamo "Y Bot" of the thesis (SPEC.md), 22 parts, 109 kg, sized as an adult (head top 1.72 m).
# Same frames and axis mapping as walker.yaml: Unity x -> y (legs, spine, head) or -y (arms),
# Unity y -> -z (spine, head) or abduction x / -x (hips, shoulders), Unity z -> -x. Welded parts (spine2, shoulders, neck, hands, toes) have no
# joint. Part names follow Mixamo's bones (mixamorig:Hips -> hips, Spine -> spine1, ...).
#
# Segment sizes (m): pelvis width 0.18, thigh 0.44, shin 0.43, ankle height 0.09, foot 0.20
# (heel 0.06 behind the ankle, 0.14 to the toe joint) + toe 0.08, three spine segments 0.10/0.12/0.14, neck 0.08, head
# (capsule) radius 0.09 with top at 1.72, shoulder (clavicle) 0.14, upper arm 0.28,
# forearm 0.26, hand box 0.18 long.
name: ybot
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
      spine1: {stiffness: 2422, damping: 242, max_force: 484}  # chest
      spine3: {stiffness: 2422, damping: 242, max_force: 484}  # chest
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
    shape: {type: capsule, radius: 0.10, from: [0, -0.07, 0.0], to: [0, 0.07, 0.0]}
  - name: spine1
    parent: hips
    mass: 6
    pos: [0, 0, 0.08]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-15, 15]}
    shape: {type: sphere, radius: 0.09, center: [0, 0, 0.05]}
  - name: spine2
    parent: spine1
    mass: 4
    pos: [0, 0, 0.10]
    shape: {type: sphere, radius: 0.10, center: [0, 0, 0.06]}
  - name: spine3
    parent: spine2
    mass: 3
    pos: [0, 0, 0.12]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-15, 15]}
    shape: {type: sphere, radius: 0.10, center: [0, 0, 0.07]}
  - name: neck
    parent: spine3
    mass: 1
    pos: [0, 0, 0.14]
    shape: {type: sphere, radius: 0.05, center: [0, 0, 0.04]}
  - name: head
    parent: neck
    mass: 6
    pos: [0, 0, 0.08]
    joint: {y: [-30, 10], -z: [-20, 20]}
    shape: {type: capsule, radius: 0.09, from: [0, 0, 0.07], to: [0, 0, 0.13]}
  - name: shoulder_l
    parent: spine3
    mass: 2
    pos: [0, 0.04, 0.11]
    shape: {type: sphere, radius: 0.05, center: [0, 0.08, 0]}
  - name: upper_arm_l
    parent: shoulder_l
    mass: 4
    pos: [0, 0.14, 0]
    joint: {-y: [-60, 120], x: [-100, 100]}
    shape: {type: capsule, radius: 0.045, from: [0, 0, -0.04], to: [0, 0, -0.24]}
  - name: forearm_l
    parent: upper_arm_l
    mass: 3
    pos: [0, 0, -0.28]
    joint: {-y: [0, 160]}
    shape: {type: capsule, radius: 0.04, from: [0, 0, -0.03], to: [0, 0, -0.23]}
  - name: hand_l
    parent: forearm_l
    mass: 2
    pos: [0, 0, -0.26]
    shape: {type: box, size: [0.05, 0.09, 0.18], center: [0, 0, -0.09]}
  - name: shoulder_r
    parent: spine3
    mass: 2
    pos: [0, -0.04, 0.11]
    shape: {type: sphere, radius: 0.05, center: [0, -0.08, 0]}
  - name: upper_arm_r
    parent: shoulder_r
    mass: 4
    pos: [0, -0.14, 0]
    joint: {-y: [-60, 120], -x: [-100, 100]}
    shape: {type: capsule, radius: 0.045, from: [0, 0, -0.04], to: [0, 0, -0.24]}
  - name: forearm_r
    parent: upper_arm_r
    mass: 3
    pos: [0, 0, -0.28]
    joint: {-y: [0, 160]}
    shape: {type: capsule, radius: 0.04, from: [0, 0, -0.03], to: [0, 0, -0.23]}
  - name: hand_r
    parent: forearm_r
    mass: 2
    pos: [0, 0, -0.26]
    shape: {type: box, size: [0.05, 0.09, 0.18], center: [0, 0, -0.09]}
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
    shape: {type: capsule, radius: 0.05, from: [0, 0, -0.05], to: [0, 0, -0.38]}
  - name: foot_l
    parent: shin_l
    mass: 4
    pos: [0, 0, -0.43]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-20, 20]}
    shape: {type: box, size: [0.20, 0.10, 0.07], center: [0.04, 0, -0.055]}
  - name: toe_l
    parent: foot_l
    mass: 1
    pos: [0.14, 0, -0.07]
    shape: {type: box, size: [0.08, 0.09, 0.04], center: [0.04, 0, -0.0]}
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
    shape: {type: capsule, radius: 0.05, from: [0, 0, -0.05], to: [0, 0, -0.38]}
  - name: foot_r
    parent: shin_r
    mass: 4
    pos: [0, 0, -0.43]
    joint: {y: [-20, 20], -z: [-20, 20], -x: [-20, 20]}
    shape: {type: box, size: [0.20, 0.10, 0.07], center: [0.04, 0, -0.055]}
  - name: toe_r
    parent: foot_r
    mass: 1
    pos: [0.14, 0, -0.07]
    shape: {type: box, size: [0.08, 0.09, 0.04], center: [0.04, 0, -0.0]}
