"""``diffwalk trajopt PROBLEM.yaml --out DIR``: trajectory optimisation from a problem file.

The file's ``method`` picks how: ``collocation`` (the default; a periodic gait by direct
collocation, below) or ``shooting`` / ``multiple_shooting`` (controls optimised through the
Warp simulator itself with nlopt or Adam: :mod:`diffwalk.trajopt.shooting`, whose runner
documents its run directory). ``--compare OTHER.yaml`` solves a second problem too and writes
``compare.md`` / ``compare.json`` side by side (time, tracking error of each Warp replay against
the first problem's reference clip, drift of each replay from its own solution).

Collocation:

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

Every run directory also holds ``problem.json``: the problem as solved (the file with the
command line's overrides), written first. ``--resume`` continues a run that was killed: given
the same problem file and options and the same ``--out``, it solves the problem again into that
directory (the solvers and the Warp simulator on the CPU are deterministic, so the result is
the uninterrupted run's, up to the wall-clock fields; a shooting run that stopped at
``solver.max_seconds`` is the exception: its stop depends on the machine's speed, so a resume,
like a second uninterrupted run, can stop elsewhere). A run whose ``report.json`` (written
last) exists has finished: ``--resume`` reports it and exits as it did. A directory made from a
different problem is refused. Every file is written atomically (:mod:`diffwalk.rundir`), so a
killed run leaves complete files only (and hidden temporary ones, removed by ``--resume``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

from ..errors import UsageError
from ..rundir import is_temp, jsonable, make_run_dir, resume_run_dir, write_json

QUICK_INTERVALS = 10
"""``--quick``: the collocation mesh's intervals at most (per half cycle; the full cycle has twice)"""
QUICK_TOL = 1e-4
"""``--quick``: IPOPT's tolerance at least"""
QUICK_SECONDS = 180.0
"""``--quick``: the solver's wall-clock budget at most [s] (collocation and shooting)"""

RECORD = "problem.json"
"""the run directory's record of the problem it solves (what ``--resume`` checks)"""


def add_arguments(parser) -> None:
    parser.add_argument("problem", help="gait problem file (YAML), e.g. problems/gait_walk.yaml")
    parser.add_argument("--out", default=None, help="run directory (default runs/trajopt-<time>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing --out")
    parser.add_argument("--resume", action="store_true",
                        help="continue a killed run in --out (the same problem and options): solve it again into "
                             "the same directory (deterministic: the uninterrupted run's result); a finished run is "
                             "reported")
    parser.add_argument("--intervals", type=int, default=None, help="override mesh.intervals")
    parser.add_argument("--method", default=None,
                        help="override mesh.method (collocation: trapezoidal | hermite_simpson | radau) or the method "
                             "of a shooting problem (shooting | multiple_shooting)")
    parser.add_argument("--algorithm", default=None,
                        help="shooting problems: override solver.algorithm (alm | lbfgs | mma | slsqp | auglag | adam)")
    parser.add_argument("--segments", type=int, default=None, help="shooting problems: override segments")
    parser.add_argument("--max-seconds", dest="max_seconds", type=float, default=None,
                        help="shooting problems: override solver.max_seconds")
    parser.add_argument("--compare", default=None, metavar="PROBLEM",
                        help="also solve this problem file and write compare.md/json (e.g. problems/gait_walk.yaml)")
    parser.add_argument("--hessian", default=None, help="override solver.hessian (exact | limited-memory)")
    parser.add_argument("--warm-start", dest="warm_start", default=None, choices=("clip", "standing"),
                        help="override warm_start.source")
    parser.add_argument("--quick", action="store_true",
                        help="a short solve to try a problem (a few minutes at most): collocation on a coarser mesh "
                             f"(at most {QUICK_INTERVALS} intervals) to tol {QUICK_TOL:g} within {QUICK_SECONDS:.0f} s; "
                             f"shooting within {QUICK_SECONDS:.0f} s")
    parser.add_argument("--no-replay", action="store_true", help="skip the Warp replay")
    parser.add_argument("--verbose", "-v", action="store_true", help="IPOPT's iteration log")


def run(args) -> int:
    from .problem import ProblemError, load_problem

    if getattr(args, "resume", False):  # bad use is found before anything is solved
        if args.out is None:
            raise UsageError("--resume needs --out (the run directory to continue)")
        if not Path(args.out).is_dir():
            raise UsageError(f"{args.out}: no such run directory to resume")
    prob = load_problem(args.problem)
    if args.compare:
        from .compare import run_compare

        return run_compare(args)
    if getattr(prob, "method", "collocation") != "collocation":
        return _run_shooting(prob, args)
    return _run_collocation(prob, args)


def _fingerprint(prob) -> dict:
    """the problem as JSON: every field but where it was read from (``source``; ``base_dir``
    absolute) and the solver's print level"""
    d = json.loads(json.dumps(jsonable(dataclasses.asdict(prob)), default=str))
    d.pop("source", None)
    d["base_dir"] = str(Path(d.get("base_dir") or ".").resolve())
    if isinstance(d.get("solver"), dict):
        d["solver"].pop("print_level", None)
    return d


def _record(args, probs) -> dict:
    return jsonable({"problems": [_fingerprint(p) for p in probs],
                     "options": {"no_replay": bool(getattr(args, "no_replay", False))}})


def finished_run(args, probs, finished: str = "report.json") -> dict | None:
    """with ``--resume``: the contents of ``finished`` (the file a run writes last) when ``--out``
    holds a finished run of the same problems, else None; a directory of another problem or
    command is a :class:`UsageError`. Reads only: call it before anything slow."""
    if not getattr(args, "resume", False):
        return None
    out = Path(args.out)
    saved = out / RECORD
    if not saved.is_file():
        if any(p for p in out.iterdir() if not is_temp(p)):
            raise UsageError(f"{out}: no {RECORD}: not a diffwalk trajopt run directory")
        return None  # killed before it wrote its record: solved from the start
    try:
        old = json.loads(saved.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise UsageError(f"{saved}: not a diffwalk trajopt run record") from None
    new = json.loads(json.dumps(_record(args, probs)))
    if not isinstance(old, dict) or any(old.get(k) != v for k, v in new.items()):
        raise UsageError(f"{out}: its run was made from a different problem or options ({RECORD}); resume with the "
                         f"same ones, or start again with --overwrite")
    if not (out / finished).is_file():
        return None
    print(f"{out}: already finished ({finished}); nothing to resume", file=sys.stderr)
    try:
        return json.loads((out / finished).read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise UsageError(f"{out / finished}: not valid JSON") from None


def open_run_dir(args, probs, prefix: str = "trajopt", finished: str = "report.json") -> Path:
    """the run directory, ``problem.json`` written first. A new run: ``make_run_dir`` (with
    ``--overwrite``, ``finished`` is removed first: a killed overwriting run is not mistaken for
    a finished one); ``--resume`` (after :func:`finished_run`): ``--out``, its temporary files
    removed."""
    if getattr(args, "resume", False):
        out = resume_run_dir(args.out)
    else:
        out = make_run_dir(args.out, prefix, args.overwrite)
        (out / finished).unlink(missing_ok=True)
    write_json(out / RECORD, _record(args, probs))
    return out


def shooting_changes(prob, args, where):
    """the command line's overrides of a shooting problem (checked)"""
    from .problem import ProblemError

    changes = {}
    if args.method is not None:
        changes["method"] = args.method
    if args.algorithm is not None:
        changes["solver.algorithm"] = args.algorithm
    if args.segments is not None:
        changes["segments"] = args.segments
        if args.segments > 1 and args.method is None:
            changes["method"] = "multiple_shooting"
    if args.max_seconds is not None:
        changes["solver.max_seconds"] = args.max_seconds
    if getattr(args, "quick", False):
        changes["solver.max_seconds"] = min(changes.get("solver.max_seconds", prob.solver.max_seconds), QUICK_SECONDS)
    for k in ("intervals", "hessian", "warm_start"):
        if getattr(args, k) is not None:
            raise ProblemError(f"{where}: --{k.replace('_', '-')} is an option of collocation problems, "
                               f"not of method {prob.method}")
    if not changes:
        return prob
    try:
        return prob.replace(**changes).checked(f"{where} (from the command line)")
    except TypeError as e:
        raise ProblemError(f"{where}: {e}") from None


def _run_shooting(prob, args) -> int:
    from .shooting.runner import run_shooting
    from .shooting.setup import make_setup

    prob = shooting_changes(prob, args, args.problem)
    if (rep := finished_run(args, [prob])) is not None:
        s = rep["solve"]
        print(f"{args.out}: {', '.join(rep['files'])}")
        return 0 if s["max_violation"] is not None and s["max_violation"] <= prob.solver.defect_tol \
            and rep["replay"].get("finite") else 1
    log = (lambda m: print(m, file=sys.stderr, flush=True))
    setup = make_setup(prob, log)  # bad input is found before the run directory exists
    out = open_run_dir(args, [prob])
    bar = _Bar(prob.solver)
    try:
        result = run_shooting(prob, out, log=log, tick=bar.tick, setup=setup)
    finally:
        bar.close()
    rep = result["report"]
    s = rep["solve"]
    r = rep["replay"]
    print(f"{out}: {', '.join(rep['files'])}")
    print(f"{prob.method} ({s['algorithm']}): {s['status']}, objective {s['objective']:.5g}, largest defect "
          f"{s['max_defect']:.2e}, constraint violation {s['max_violation']:.2e}; {s['evaluations']} evaluations "
          f"({s['backward_passes']} backward passes) in {s['seconds']:.1f} s")
    if "posture_error_m" in r:
        print(f"open-loop Warp replay: posture error {r['posture_error_m']:.4f} m (max {r['posture_error_max_m']:.4f}), "
              f"root path error {r['root_path_error_m']:.4f} m (max {r['root_path_error_max_m']:.4f}); "
              f"drift from the optimised states {r['drift_max_m']:.2e} m")
    elif r.get("finite"):
        print(f"open-loop Warp replay: centre of mass rise {r['com_rise_m']:.3f} m, travel {r['com_travel_m']:.3f} m; "
              f"drift from the optimised states {r['drift_max_m']:.2e} m")
    return 0 if s["max_violation"] <= prob.solver.defect_tol and r.get("finite") else 1


class _Bar:
    """a progress bar over the solver's wall-clock budget"""

    def __init__(self, solver):
        self.solver = solver
        self.bar = None
        self.t0 = None

    def tick(self, n, f, viol):
        import time as _t

        from tqdm import tqdm

        if self.bar is None:
            self.t0 = _t.perf_counter()
            self.bar = tqdm(total=int(self.solver.max_seconds), unit="s", desc="optimising", leave=False,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s {postfix}")
        el = min(self.bar.total, _t.perf_counter() - self.t0)
        self.bar.n = el
        if n % 5 == 0:
            self.bar.set_postfix_str(f"eval {n}, objective {f:.4g}, defect {viol:.1e}", refresh=False)
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()


def collocation_changes(prob, args) -> dict:
    """the command line's overrides of a collocation problem (``--quick`` last: it only lowers)"""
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
    if getattr(args, "quick", False):
        changes["mesh.intervals"] = min(changes.get("mesh.intervals", prob.mesh.intervals), QUICK_INTERVALS)
        changes["solver.tol"] = max(prob.solver.tol, QUICK_TOL)
        changes["solver.max_seconds"] = min(prob.solver.max_seconds, QUICK_SECONDS)
    return changes


def _run_collocation(prob, args) -> int:
    from .problem import ProblemError
    from .runner import run_problem

    if args.algorithm is not None or args.segments is not None or args.max_seconds is not None:
        raise ProblemError(f"{args.problem}: --algorithm, --segments and --max-seconds are options of shooting "
                           "problems, not of collocation")
    changes = collocation_changes(prob, args)
    if changes:
        prob = _checked(prob.replace(**changes), args.problem)
    # everything that can be wrong with the input is found before the run directory exists
    clip = prob.clip_path()
    if clip is not None and not clip.exists():
        raise ProblemError(f"{args.problem}: warm_start.clip: no such file {clip}")
    if (rep := finished_run(args, [prob])) is not None:
        print(f"{args.out}: {', '.join(rep['files'])}")
        return 0 if rep["solve"]["success"] else 1
    from ..character import CharacterError
    from .runner import setup

    log = (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        prepared = setup(prob, log)
    except CharacterError as e:
        raise ProblemError(f"{args.problem}: character: {e}") from None
    out = open_run_dir(args, [prob])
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
