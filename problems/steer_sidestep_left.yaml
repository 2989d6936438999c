# Sidestep left: the target on the character's left.
#   diffwalk train problems/steer_sidestep_left.yaml --out runs/steer_sidestep_left     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {left: 1.0}
  speed: {forward: [0.5, 1.2], left: [0.2, 0.5]}
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
