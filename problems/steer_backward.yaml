# Walk backwards to random targets (the facing away from the target).
#   diffwalk train problems/steer_backward.yaml --out runs/steer_backward     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {backward: 1.0}
  speed: {forward: [0.5, 1.2], backward: [0.3, 0.8]}
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
