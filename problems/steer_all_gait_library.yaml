# steer_all with the trajectory-optimised gait library as its style: besides the walk clip, the
# gaits of mocap/gaits/ (each `diffwalk trajopt problems/gait_lib_NAME.yaml`, see
# mocap/gaits/README.md): forward walks at 0.6, 1.2 and 1.8 m/s, a backward walk at 0.6 m/s and
# sidesteps left and right at 0.4 m/s. The commands no clip covers get a stepping gait of their
# own (without the library a sidestep's reference is the standing pose sliding sideways).
#   diffwalk train problems/steer_all_gait_library.yaml --out runs/steer_all_gait_library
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
    - {clip: ../mocap/walk.bvh, name: forward_clip}        # the clip's walk, 1.03 m/s
    - {clip: ../mocap/gaits/walker_forward_0.6.npz, name: forward_0.6}
    - {clip: ../mocap/gaits/walker_forward_1.2.npz, name: forward_1.2}
    - {clip: ../mocap/gaits/walker_forward_1.8.npz, name: forward_1.8}
    - {clip: ../mocap/gaits/walker_backward_0.6.npz, name: backward_0.6}
    - {clip: ../mocap/gaits/walker_left_0.4.npz, name: left_0.4}
    - {clip: ../mocap/gaits/walker_right_0.4.npz, name: right_0.4}
  weight: 1.0
gradient:
  worlds: 32
  max_env_steps: 3000000
  max_minutes: 60
evaluation:
  test_schedules: 32
  test_seconds: 20
