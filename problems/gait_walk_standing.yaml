# A periodic 3D walk of the Walker at 1.2 m/s from a standing pose:
# `diffwalk trajopt problems/gait_walk_standing.yaml --out DIR`
#
# problems/gait_walk.yaml with the initial guess changed to the standing pose moving at the
# average speed (warm_start.source: standing; the clip is still read for the tracking and
# period terms) and a contact-timing template (limits.swing_clearance / stance_height): over
# the half cycle the leading foot stays flat on the ground for the first 75 %, the other foot
# is at least 2 cm up from 5 % to 65 % (the timing of the clip-started solution). Without the
# template IPOPT converges from this guess to steps with extra short taps (foot-switch period
# 0.21 s) or to a two-footed hop.
#
# Measured on the 2-core development machine, otherwise idle (diffwalk trajopt this file):
# IPOPT success after 425 iterations in 165.1 s (170.5 s in another run), largest constraint
# violation 4.0e-10, foot-switch period 0.626 s (clip 0.627 s); Warp replay within 5.7 cm of
# the optimised body positions over one cycle (3.3 cm with replay.substeps: 16). With the
# stance template up to 70 % of the half cycle: 983 iterations, 744 s, 2.0 cm; up to 85 %:
# 533 iterations, 218 s, 11.8 cm.
character: walker
speed: 1.2                 # average forward speed [m/s]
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
  source: standing         # clip | standing
  clip: ../mocap/walk.bvh  # retargeted with diffwalk.motion.retarget
  start: left_touchdown
limits:
  torque: 400              # |hinge torque| [N m] (the drive's max force is 20000)
  joint_margin_deg: 0.5
  clearance: 0.01
  swing_clearance: 0.02     # [m] every sole point of the swing foot, inside swing_window
  swing_window: [0.05, 0.65]
  stance_height: 0.003      # [m] no sole point of the leading foot higher, inside stance_window
  stance_window: [0.0, 0.75]
cost:
  effort: 1.0              # integral of (u / 100 N m)^2 dt per metre
  smoothness: 0.0001       # torque rates
  force_smoothness: 0.1    # ground reaction force rates: no impulses hidden between points
  tracking: 1.0            # the retargeted clip, same phase
  period: 30.0             # the foot-switch period near the clip's (a gait prior)
replay:
  cycles: 1
  control: drive
