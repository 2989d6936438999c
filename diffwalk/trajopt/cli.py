"""``diffwalk trajopt PROBLEM.yaml --out DIR``: a periodic gait by direct collocation.

Reads the problem file (:mod:`diffwalk.trajopt.problem`), builds the warm start (a retargeted
clip or the standing pose), solves the collocation problem with IPOPT
(:mod:`diffwalk.trajopt.gait`), replays the optimised torques in the Warp simulator
(:mod:`diffwalk.trajopt.replay`) and writes into DIR:

- ``reference.npz``: the optimised cycle as a Reference (``diffwalk imitate DIR/reference.npz``)
- ``solution.npz``: the collocation variables and multipliers (a warm start for a next solve)
- ``gait.bvh``: the optimised motion on the character's skeleton (two cycles)
- ``replay.bvh``: the Warp replay of the optimised controls
- ``joint_angles.png``, ``ground_forces.png``, ``contacts.png``
- ``report.json``: solve status, iterations, seconds, the share of time in function
  evaluations, the largest constraint violation, replay drift, contact timing, the files

Bad input (a problem file with a typo, a clip that cannot be read) exits with status 2 and
one line; a solve that does not succeed still writes everything and exits with status 1.
"""

from __future__ import annotations

import sys
import time

from ..rundir import make_run_dir, write_json


def add_arguments(parser) -> None:
    parser.add_argument("problem", help="gait problem file (YAML), e.g. problems/gait_walk.yaml")
    parser.add_argument("--out", default=None, help="run directory (default runs/trajopt-<time>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing --out")
    parser.add_argument("--intervals", type=int, default=None, help="override mesh.intervals")
    parser.add_argument("--method", default=None, help="override mesh.method")
    parser.add_argument("--hessian", default=None, help="override solver.hessian (exact | limited-memory)")
    parser.add_argument("--warm-start", dest="warm_start", default=None, choices=("clip", "standing"),
                        help="override warm_start.source")
    parser.add_argument("--no-replay", action="store_true", help="skip the Warp replay")
    parser.add_argument("--verbose", "-v", action="store_true", help="IPOPT's iteration log")


def run(args) -> int:
    from .problem import ProblemError, load_problem
    from .runner import run_problem

    prob = load_problem(args.problem)
    changes = {}
    if args.intervals is not None:
        changes["mesh.intervals"] = args.intervals
    if args.method is not None:
        changes["mesh.method"] = args.method
    if args.hessian is not None:
        changes["solver.hessian"] = args.hessian
    if args.warm_start is not None:
        changes["warm_start.source"] = args.warm_start
    if args.verbose:
        changes["solver.print_level"] = 5
    if changes:
        prob = _checked(prob.replace(**changes), args.problem)
    # everything that can be wrong with the input is found before the run directory exists
    clip = prob.clip_path()
    if clip is not None and not clip.exists():
        raise ProblemError(f"{args.problem}: warm_start.clip: no such file {clip}")
    from ..character import CharacterError
    from .runner import setup

    log = (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        prepared = setup(prob, log)
    except CharacterError as e:
        raise ProblemError(f"{args.problem}: character: {e}") from None
    out = make_run_dir(args.out, "trajopt", args.overwrite)
    t0 = time.perf_counter()
    result = run_problem(prob, out, replay=not args.no_replay, log=log, prepared=prepared)
    rep = result["report"]
    s = rep["solve"]
    print(f"{out}: {', '.join(rep['files'])}")
    print(f"IPOPT {s['status']} after {s['iterations']} iterations in {s['seconds']:.1f} s "
          f"({100 * (s['function_evaluation_share'] or 0):.0f}% in function evaluations); largest constraint "
          f"violation {s['max_constraint_violation']:.2e}; total {time.perf_counter() - t0:.1f} s")
    g = rep["gait"]
    print(f"half period {g['half_period_s']:.3f} s, stride {g['stride_m']:.3f} m, speed {g['speed_m_s']:.3f} m/s; "
          f"foot-switch period {g['foot_switch_period_s']}"
          + (f" (clip {g['clip_foot_switch_period_s']:.3f} s)" if g.get("clip_foot_switch_period_s") else ""))
    if "replay" in rep:
        r = rep["replay"]
        print(f"Warp replay ({r['control']}): largest body drift {r['max_body_drift_m']} m over {r['duration_s']} s")
    return 0 if s["success"] else 1


def _checked(prob, where):
    from .problem import ProblemError

    def err(key, msg):
        raise ProblemError(f"{where}: {key} {msg} (from the command line)")

    prob.check(err)
    return prob
