# Gait library: sidesteps to the right at 0.4 m/s, facing forward (the root's mean heading is the
# heading frame's x axis): `diffwalk trajopt problems/gait_lib_right_0.4.yaml --out runs/gait_lib/right_0.4`
#
# The mirror image of problems/gait_lib_left_0.4.yaml (velocity, leading foot), solved on its own.
#
# A sidestep is not mirror symmetric (the mirror image of a step to the left is a step to the
# right), so the full cycle is optimised (symmetry: none: both steps as variables, periodic with
# the cycle's displacement of 0.4 m/s x period to the right). Warm start: the standing pose moving
# sideways with the feet stepping (warm_start.source: steps: each foot planted flat for its
# stance, swung to its next footprint in the swing window, the legs by inverse kinematics) and a
# contact-timing template as in gait_walk_standing.yaml, in each half cycle with the feet
# swapped in the second: the right foot carries the weight first while the left one
# swings in (closing), then the left one carries while the right one swings out (opening).
# The walk clip is read only for the foot-switch period prior.
character: walker
velocity: [0.0, -0.4]      # [m/s] in the heading frame: x forward, y left
symmetry: none             # the full cycle (mirror cannot make a sideways velocity)
half_period: [0.4, 0.8]    # foot-switch period [s]: free within these bounds
mesh:
  intervals: 20            # per half cycle (40 over the full cycle)
  method: hermite_simpson
  contact_forces: variables
  friction: explicit
solver:
  hessian: exact
  lbfgs_iterations: 0       # exact from the start (after 60 L-BFGS iterations IPOPT went into restoration)
  homotopy:
    - {contact_width: 0.002, friction_velocity: 0.02}
  tol: 1.0e-6
  warm_mu_init: 1.0e-6
  threads: 2
  constr_viol_tol: 1.0e-10
  max_iter: 3000
warm_start:
  source: steps            # the standing pose, the feet stepping sideways (inverse kinematics)
  clip: ../mocap/walk.bvh  # for the period prior only
  start: right_touchdown   # the right foot leads (the mirror image of the left sidestep)
limits:
  torque: 400              # |hinge torque| [N m], as in the other gait problems
  joint_margin_deg: 0.5
  clearance: 0.01
  swing_clearance: 0.02
  swing_window: [0.05, 0.65]
  stance_height: 0.003
  stance_window: [0.0, 0.75]
  foot_gap: 0.05            # [m] the soles stay 5 cm apart sideways (rest: 8 cm): the closing foot does not cross
cost:
  effort: 1.0
  smoothness: 0.0001
  force_smoothness: 0.1
  period: 30.0             # the foot-switch period near the walk clip's
replay:
  cycles: 1
  control: drive
