# steer_all with only the trajectory-optimised gaits of mocap/gaits/ as its style (forward walks at
# 0.6, 1.2 and 1.8 m/s, a backward walk at 0.6 m/s, sidesteps left and right at 0.4 m/s), each
# command taking the gait nearest in speed (its cadence scaled, never two gaits blended at one
# phase), and the reference's path pulled towards the character (style.follow_seconds). The
# commanded reference then slides no stance foot (`reference_foot_slip` in gaits.json: at most
# 0.01 m/s over the commanded speeds, where the walk clip's looped cycle slides one by 0.12 m/s).
#   diffwalk train problems/steer_all_trajopt_gaits.yaml --out runs/steer_all_trajopt_gaits
#   (--quick: a smoke run with every output)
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
    - {clip: ../mocap/gaits/walker_forward_0.6.npz, name: forward_0.6}
    - {clip: ../mocap/gaits/walker_forward_1.2.npz, name: forward_1.2}
    - {clip: ../mocap/gaits/walker_forward_1.8.npz, name: forward_1.8}
    - {clip: ../mocap/gaits/walker_backward_0.6.npz, name: backward_0.6}
    - {clip: ../mocap/gaits/walker_left_0.4.npz, name: left_0.4}
    - {clip: ../mocap/gaits/walker_right_0.4.npz, name: right_0.4}
  weight: 1.0
  speed_blend: nearest
  cadence: [0.5, 1.5]
  follow_seconds: 1.0
gradient:
  worlds: 32
  max_env_steps: 3000000
  max_minutes: 60
evaluation:
  test_schedules: 32
  test_seconds: 20
