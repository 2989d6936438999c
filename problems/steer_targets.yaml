# Walk to random targets at a random speed (0.5-2.0 m/s); a reached target moves (the thesis' respawn).
#   diffwalk train problems/steer_targets.yaml --out runs/steer_targets     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {forward: 1.0}
  speed: {forward: [0.5, 2.0]}
  target_distance_m: [3, 10]
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
