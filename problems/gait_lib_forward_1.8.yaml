# Gait library: a forward walk at 1.8 m/s:
# `diffwalk trajopt problems/gait_lib_forward_1.8.yaml --out runs/gait_lib/forward_1.8`
#
# problems/gait_walk.yaml (a mirrored half cycle from the retargeted walk clip, its hinge angles
# tracked) at 1.8 m/s, the foot-switch period free in [0.4, 0.6] s without the clip's period prior
# (the clip walks at 1.03 m/s). examples/build_gait_library.py solves the whole library.
character: walker
velocity: [1.8, 0.0]       # [m/s] in the heading frame: x forward, y left
half_period: [0.4, 0.6]    # foot-switch period [s]: free within these bounds (a fast walk steps faster)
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
  start: left_touchdown
limits:
  torque: 400              # |hinge torque| [N m] (the drive's max force is 20000)
  joint_margin_deg: 0.5
  clearance: 0.01
cost:
  effort: 1.0              # integral of (u / 100 N m)^2 dt per metre
  smoothness: 0.0001       # torque rates
  force_smoothness: 0.1    # ground reaction force rates: no impulses hidden between points
  tracking: 1.0            # the retargeted clip, same phase
  period: 0.0              # off: the clip's period (0.627 s at 1.03 m/s) made 1.13 m steps with a hop mid-stance
replay:
  cycles: 1
  control: drive
