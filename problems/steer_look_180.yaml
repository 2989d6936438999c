# Walk to a target while looking at a separate direction up to +-180 deg (walking backwards at the
# end), with the curriculum from 5 deg.
#   diffwalk train problems/steer_look_180.yaml --out runs/steer_look_180     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {look: 1.0}
  speed: {forward: [0.5, 1.2], look: [0.3, 0.8]}
  look_deg: [5, 180]
  curriculum_steps: 800000
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
