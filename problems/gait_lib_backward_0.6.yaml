# Gait library: a backward walk at 0.6 m/s, facing forward:
# `diffwalk trajopt problems/gait_lib_backward_0.6.yaml --out runs/gait_lib/backward_0.6`
#
# problems/gait_walk.yaml with the velocity pointing backwards: a backward walk is mirror
# symmetric like a forward one (a mirrored half cycle). The warm start and the tracked clip are
# the retargeted walk clip played backwards in time (a backward walk facing forward, its
# touchdowns the forward walk's lift-offs). A light contact-timing template (the swing foot up
# in the middle of the step) keeps the lifting foot from tapping the ground again.
character: walker
velocity: [-0.6, 0.0]      # [m/s] in the heading frame: x forward, y left (backwards)
half_period: [0.45, 0.9]   # foot-switch period [s]: free within these bounds
mesh:
  intervals: 25            # per half cycle
  method: hermite_simpson  # trapezoidal | hermite_simpson | radau
  contact_forces: variables
  friction: explicit
solver:
  hessian: exact           # exact | limited-memory
  lbfgs_iterations: 60     # exact Hessian after 60 L-BFGS iterations
  homotopy:                # first with a smoothed contact, then the simulator's
    - {contact_width: 0.002, friction_velocity: 0.02}
  tol: 1.0e-6
  warm_mu_init: 1.0e-6     # barrier parameter of the warm-started solves (measured: 179 iterations, 1e-4: 202, 1e-8: 254)
  threads: 2               # the trajectory points are evaluated on both cores (MUMPS' BLAS uses them too)
  constr_viol_tol: 1.0e-10
warm_start:
  source: clip             # clip | standing
  clip: ../mocap/walk.bvh  # retargeted with diffwalk.motion.retarget
  reverse: true            # played backwards in time (the default for vx < 0; written out here)
  start: left_touchdown    # the reversed clip's left touchdown: the forward walk's left toe-off
limits:
  torque: 400              # |hinge torque| [N m] (the drive's max force is 20000)
  joint_margin_deg: 0.5
  clearance: 0.01
  swing_clearance: 0.02    # [m] the swing foot's soles stay up inside swing_window: without it the
  swing_window: [0.1, 0.6] #   foot that lifts off taps the ground again (foot-switch period 0.23 s)
cost:
  effort: 1.0              # integral of (u / 100 N m)^2 dt per metre
  smoothness: 0.0001       # torque rates
  force_smoothness: 0.1    # ground reaction force rates: no impulses hidden between points
  tracking: 1.0            # the reversed clip, same phase
  period: 30.0             # the foot-switch period near the clip's (a gait prior)
replay:
  cycles: 1
  control: drive
