"""Solve-time table of the gait problem: ``python -m diffwalk.trajopt.bench [options]``.

Runs ``problems/gait_walk.yaml`` (or ``--problem``) at the given mesh sizes, collocation
methods, Hessians and warm starts, each in a fresh process-local model, and prints one row per
run (seconds, CPU seconds, iterations, share of time in function evaluations, status, largest
constraint violation, Warp replay drift). ``--json FILE`` writes the rows (atomically).
The machine's load matters: CPU seconds are reported beside wall seconds.

Example (the table of the issue)::

    python -m diffwalk.trajopt.bench --intervals 25 50 100 --warm-start clip standing --json runs/bench.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_one(prob, replay: bool = True, log=None) -> dict:
    from .outputs import contact_timing
    from .replay import replay as do_replay
    from .runner import setup, solve_problem
    from .trajectory import GaitTrajectory

    t0 = time.perf_counter()
    prepared = setup(prob, log)
    ocp, sol, (art, model, mirror, motion, start, notes), how = solve_problem(prob, log, prepared)
    r = sol.report
    row = {k: r[k] for k in ("method", "intervals", "hessian", "status", "success", "iterations", "seconds",
                             "cpu_seconds", "function_evaluation_share", "max_constraint_violation", "variables",
                             "constraints")}
    row["warm_start"] = how
    row["half_period_s"] = float(sol.T)
    traj = GaitTrajectory(sol, model, mirror)
    tm = contact_timing(traj)
    row["foot_switch_period_s"] = tm["foot_switch_period_s"]
    row["clip_foot_switch_period_s"] = motion.foot_switch_period() if motion is not None else None
    if replay:
        rp = do_replay(traj, cycles=prob.replay.cycles, control=prob.replay.control)["report"]
        row["replay_max_drift_m"] = rp["max_body_drift_m"]
    row["wall_total_s"] = round(time.perf_counter() - t0, 1)
    return row


def main(argv=None) -> int:
    from ..rundir import write_json
    from .problem import load_problem

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "gait_walk.yaml"))
    ap.add_argument("--intervals", type=int, nargs="+", default=[25])
    ap.add_argument("--method", nargs="+", default=None, help="collocation methods (default: the problem's)")
    ap.add_argument("--hessian", nargs="+", default=None, help="exact and/or limited-memory (default: the problem's)")
    ap.add_argument("--warm-start", dest="warm_start", nargs="+", default=["clip"], choices=("clip", "standing"))
    ap.add_argument("--max-seconds", type=float, default=None, help="wall-clock limit per solve")
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--json", default=None, help="write the rows to this file")
    args = ap.parse_args(argv)
    base = load_problem(args.problem)
    methods = args.method or [base.mesh.method]
    hessians = args.hessian or [base.solver.hessian]
    rows = []
    for n, m, h, w in itertools.product(args.intervals, methods, hessians, args.warm_start):
        ch = {"mesh.intervals": n, "mesh.method": m, "solver.hessian": h, "warm_start.source": w}
        if args.max_seconds:
            ch["solver.max_seconds"] = args.max_seconds
        prob = base.replace(**ch)
        print(f"== {m}, {n} intervals, {h} Hessian, {w} start", file=sys.stderr, flush=True)
        try:
            row = run_one(prob, replay=not args.no_replay, log=lambda s: print("  " + s, file=sys.stderr, flush=True))
        except Exception as e:  # a failed configuration is a row too
            import traceback

            traceback.print_exc()
            row = {"method": m, "intervals": n, "hessian": h, "warm_start": w, "error": f"{type(e).__name__}: {e}"}
        rows.append(row)
        print(json.dumps(row), flush=True)
        if args.json:
            write_json(args.json, {"problem": args.problem, "cpu_count": os.cpu_count(), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
