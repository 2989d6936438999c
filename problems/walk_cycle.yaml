# A physics-consistent walk cycle from mocap/walk.bvh, optimised through the Warp simulator
# itself by multiple shooting: `diffwalk trajopt problems/walk_cycle.yaml --out DIR`
#
# One cycle of the clip (94 physics steps at 75 Hz) in 8 segments simulated side by side as
# batched worlds; the drive targets of every hinge per physics step (human strength: the
# drives' own gains and torque limits) and the segments' start states are the variables. The
# objective tracks the retargeted clip (posture: root-relative body positions, 1 cm counts 1;
# root path, 2 cm counts 1). A sliding window of single shooting makes the first guess, the
# augmented Lagrangian (nlopt L-BFGS subproblems) then optimises the whole cycle.
# Schema: diffwalk/trajopt/shooting/problem.py (unknown keys are errors).
method: multiple_shooting
character: walker
strength: human
reference: {clip: ../mocap/walk.bvh}
horizon: {cycles: 1}
segments: 8
controls: {kind: targets, hold: 1}
objective:
  track: {weight: 1.0, posture_m: 0.01, root_m: 0.02}
  effort: 0.01
solver:
  algorithm: alm
  max_seconds: 55          # the solve ends within 60 s (retargeting and outputs come on top)
