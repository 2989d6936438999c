# The Y Bot walking to targets from rewards alone (no clip: the reference only stands and slides
# along the commanded path), as the thesis trained it; without gait priors (the thesis: it galloped).
#   diffwalk train problems/ybot_walk_no_priors.yaml --out runs/ybot_walk_no_priors
# The loss tracks the commanded path's velocity and position (root_vel, root_xy), not a pose.
# Schema: diffwalk/tasks/problem.py (unknown keys are errors).
task: steer
character: ybot
strength: human
method: gradient
commands:
  modes: {forward: 1.0}
  speed: {forward: [1.0, 1.0]}
style:
  gaits: []
  standing: true
  weight: 1.0
loss: {pos: 0.0, rot: 0.05, vel: 0.0, root_height: 0.5, root_vel: 1.0, root_xy: 0.2, action: 0.001}
env: {reset_pose_error_m: 10.0, reset_root_height_m: 0.4}
rewards:
  walker_velocity: 1.0
  look_direction: 0.5
