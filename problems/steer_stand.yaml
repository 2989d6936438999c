# The thesis' first experiment: stand still (target speed 0).
#   diffwalk train problems/steer_stand.yaml --out runs/steer_stand     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {stand: 1.0}
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
