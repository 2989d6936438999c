# Walk to a target while looking at a separate direction up to +-90 deg from it, with the thesis'
# curriculum (the bound grows from 5 to 90 deg over the first 500k environment steps).
#   diffwalk train problems/steer_look_90.yaml --out runs/steer_look_90     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {look: 1.0}
  speed: {forward: [0.5, 1.2], look: [0.5, 1.2]}
  look_deg: [5, 90]
  curriculum_steps: 500000
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
