"""Shooting algorithms side by side on one problem, each with the same wall-clock budget.

    python bench/bench_shooting.py [PROBLEM.yaml] [--seconds 60] [--algorithms alm lbfgs ...]
                                   [--format json]

Every algorithm (nlopt L-BFGS with penalties, MMA, SLSQP, AUGLAG; torch Adam; the augmented
Lagrangian with L-BFGS subproblems) starts from the same guess -- the reference's states as
segment starts, its hinge angles as controls (``solver.window: 0``) -- and gets ``--seconds``;
a last row is the problem as shipped (the sliding-window guess, then its algorithm). Printed
per row: evaluations, backward passes, seconds; the objective and largest defect of the
solver's best point; the objective of the motion returned (that point's controls open loop:
its segments put end to end, or the best point without defects) and its replay's posture and
root path errors; that objective relative to the shipped pipeline's (the peer measured in the
same run). Default problem: problems/walk_cycle.yaml.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_one(prob, label):
    import numpy as np

    from diffwalk.trajopt.shooting.replay import metrics, replay
    from diffwalk.trajopt.shooting.runner import solve_shooting

    tr, res = solve_shooting(prob)
    rm = metrics(tr, replay(tr, res["x"]))
    bwd = res.get("best_with_defects") or {"objective": res["objective"], "max_defect": res["max_defect"]}
    return {"algorithm": label, "evaluations": res["evaluations"], "forward_passes": tr.evaluations,
            "solver_objective": bwd["objective"], "solver_max_defect": bwd["max_defect"],
            "backward_passes": tr.backward_passes, "seconds": res["seconds"], "objective": res["objective"],
            "max_defect": res["max_defect"], "status": str(res["status"]),
            "posture_error_m": rm.get("posture_error_m"), "root_path_error_m": rm.get("root_path_error_m"),
            "root_path_error_max_m": rm.get("root_path_error_max_m"), "finite": bool(np.isfinite(res["objective"]))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("problem", nargs="?", default=str(ROOT / "problems" / "walk_cycle.yaml"))
    ap.add_argument("--seconds", type=float, default=60.0, help="wall-clock budget of each algorithm")
    ap.add_argument("--algorithms", nargs="+", default=["lbfgs", "mma", "slsqp", "auglag", "adam", "alm"])
    ap.add_argument("--format", choices=("text", "json"), default="text")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # a child process: one row as JSON
    args = ap.parse_args(argv)
    if args.one is not None:
        import warp as wp

        wp.config.quiet = True
        from diffwalk.trajopt.problem import load_problem

        base = load_problem(args.problem)
        if args.one == "shipped":
            p, label = base.replace(**{"solver.max_seconds": args.seconds}), \
                f"{base.solver.algorithm} (as shipped: sliding-window guess)"
        else:
            p = base.replace(**{"solver.algorithm": args.one, "solver.max_seconds": args.seconds, "solver.window": 0,
                                "solver.segment_starts": "reference"})
            label = f"{args.one} (reference guess)"
        print(json.dumps(run_one(p, label)))
        return 0
    import subprocess

    rows = []
    for algo in list(args.algorithms) + ["shipped"]:
        # each in its own process: nlopt's SLSQP solves a dense QP per iteration and answers the
        # budget only between them, so a hard limit of three budgets (plus setup) applies
        limit = 3 * args.seconds + 60
        try:
            r = subprocess.run([sys.executable, __file__, args.problem, "--seconds", str(args.seconds), "--one", algo],
                               capture_output=True, text=True, timeout=limit)
            row = json.loads(r.stdout.strip().splitlines()[-1]) if r.returncode == 0 else \
                {"algorithm": algo, "error": r.stderr.strip().splitlines()[-1:]}
        except subprocess.TimeoutExpired:
            row = {"algorithm": f"{algo} (reference guess)", "error": f"no answer within {limit:.0f} s (killed)"}
        rows.append(row)
        print(f"... {row['algorithm']}: {row.get('objective', row.get('error'))}", file=sys.stderr, flush=True)
    peer = rows[-1]
    for r in rows:
        ok = "objective" in r and "objective" in peer and peer["objective"]
        r["objective_vs_shipped"] = r["objective"] / peer["objective"] if ok else None
    if args.format == "json":
        print(json.dumps({"problem": args.problem, "seconds": args.seconds, "rows": rows}, indent=1))
    else:
        print(f"{args.problem}, {args.seconds:g} s each")
        print(f"{'algorithm':44s} {'evals':>6s} {'bwd':>6s} {'s':>6s} {'solver obj':>10s} {'defect':>9s} "
              f"{'returned':>10s} {'posture':>8s} {'root':>7s} {'vs shipped':>10s}")
        for r in rows:
            if "error" in r:
                print(f"{r['algorithm']:44s} {r['error']}")
                continue
            pe = r["posture_error_m"]
            re = r["root_path_error_m"]
            print(f"{r['algorithm']:44s} {r['evaluations']:6d} {r['backward_passes']:6d} {r['seconds']:6.1f} "
                  f"{r['solver_objective']:10.4g} {r['solver_max_defect']:9.2e} {r['objective']:10.4g} "
                  f"{pe if pe is None else round(pe, 4)!s:>8s} {re if re is None else round(re, 4)!s:>7s} "
                  f"{r['objective_vs_shipped']:10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
