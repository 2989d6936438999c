# One controller for every command (the thesis' open end): stand, walk forward at 0.5-2.0 m/s,
# backwards, sidestep left and right, walk while looking elsewhere, switching every 3-8 s.
#   diffwalk play runs/steer_all --commands problems/schedule_tour.yaml
#   diffwalk train problems/steer_all.yaml --out runs/steer_all     (--quick: a smoke run with every output)
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: walker
strength: human
method: gradient
commands:
  modes: {forward: 0.35, backward: 0.15, left: 0.125, right: 0.125, look: 0.1, stand: 0.15}
  speed: {forward: [0.5, 2.0], backward: [0.3, 0.8], left: [0.2, 0.5], right: [0.2, 0.5], look: [0.5, 1.2]}
  look_deg: [90, 90]
  switch_seconds: [3, 8]
style:
  gaits:
    - {clip: ../mocap/walk.bvh, reverse: backward}   # forward, and the cycle played backwards
  weight: 1.0
gradient:
  worlds: 32
  max_env_steps: 3000000
  max_minutes: 60
evaluation:
  test_schedules: 32
  test_seconds: 20
