"""Solve the trajectory-optimised gait library: walks for commands that no clip covers.

    python examples/build_gait_library.py                       # all six into runs/gait_lib/
    python examples/build_gait_library.py --out DIR --only left_0.4 right_0.4
    python examples/build_gait_library.py --summary             # only the table of what is there

Each gait is ``diffwalk trajopt problems/gait_lib_NAME.yaml --out DIR/NAME`` (one at a time:
each solve uses both cores): forward walks at 0.6, 1.2 and 1.8 m/s and a backward walk at
0.6 m/s (a mirrored half cycle from the retargeted walk clip, played backwards for the backward
one), sidesteps to the left and to the right at 0.4 m/s (the full cycle, from the standing pose
with the feet stepping sideways). A gait whose ``report.json`` is there already is not solved
again (``--again`` solves it anyway). Then every ``reference.npz`` is measured as the steering
gait library measures it (``diffwalk.tasks.gaits.gait_from_playback``: the mean root velocity in
the cycle's mean heading frame, x forward, y left) and the table (IPOPT status, iterations,
seconds, largest constraint violation, commanded and achieved velocity, foot-switch period,
Warp replay drift) is printed and written to ``DIR/library.md`` and ``DIR/library.json``.

A steering problem takes the gaits as its style term, e.g. with the folder at runs/gait_lib::

    style:
      gaits:
        - {clip: ../runs/gait_lib/forward_1.2/reference.npz}
        - {clip: ../runs/gait_lib/left_0.4/reference.npz}

Solving all six takes about an hour on two otherwise idle cores (the sidesteps most of it).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GAITS = ("forward_0.6", "forward_1.2", "forward_1.8", "backward_0.6", "left_0.4", "right_0.4")


def solve(name: str, out: Path, log) -> int:
    cmd = [sys.executable, "-m", "diffwalk.cli", "trajopt", str(ROOT / "problems" / f"gait_lib_{name}.yaml"),
           "--out", str(out / name), "--overwrite"]
    log(f"{name}: {' '.join(cmd[2:])}")
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT)
    log(f"{name}: exit status {r.returncode} after {time.perf_counter() - t0:.0f} s")
    return r.returncode


def measure(name: str, run: Path) -> dict:
    """one gait's row of the table (from its report.json and reference.npz)"""
    import numpy as np

    from diffwalk.character import load_character
    from diffwalk.learn.playback import make_playback
    from diffwalk.learn.reference import load_reference
    from diffwalk.tasks.gaits import gait_from_playback
    from diffwalk.trajopt.problem import load_problem

    prob = load_problem(ROOT / "problems" / f"gait_lib_{name}.yaml")
    row = {"gait": name, "commanded_m_s": list(prob.travel_velocity()),
           "symmetry": "mirror" if prob.mirrored() else "none"}
    rep_path = run / "report.json"
    if not rep_path.is_file():
        return {**row, "status": "not solved"}
    rep = json.loads(rep_path.read_text())
    s, g = rep["solve"], rep["gait"]
    row.update(status=s["status"], success=s["success"], iterations=s["iterations"], seconds=s["seconds"],
               max_constraint_violation=s["max_constraint_violation"], warm_start=s.get("warm_start"),
               half_period_s=g["half_period_s"], foot_switch_period_s=g["foot_switch_period_s"],
               solution_velocity_m_s=g.get("velocity_m_s"))
    if "replay" in rep:
        row["replay_max_body_drift_m"] = rep["replay"]["max_body_drift_m"]
    art = load_character(prob.character).with_strength("human")
    ref, _ = load_reference(run / "reference.npz", art)
    gait = gait_from_playback(make_playback(ref, art))
    row["achieved_m_s"] = [round(float(x), 4) for x in gait.velocity]
    row["cycle_s"] = float(gait.period)
    row["velocity_error_m_s"] = float(np.linalg.norm(np.asarray(gait.velocity) - np.asarray(row["commanded_m_s"])))
    return row


def table(rows: list[dict]) -> str:
    head = ("| gait | IPOPT status | iterations | seconds | largest violation | commanded [m/s] | achieved [m/s] "
            "| foot-switch period [s] | replay drift [m] |")
    lines = [head, "|" + "---|" * 9]

    def v2(v):
        return "-" if v is None else f"({v[0]:+.3f}, {v[1]:+.3f})"

    for r in rows:
        if "iterations" not in r:
            lines.append(f"| {r['gait']} | {r['status']} | | | | {v2(r['commanded_m_s'])} | | | |")
            continue
        fs = r.get("foot_switch_period_s")
        drift = r.get("replay_max_body_drift_m")
        lines.append(f"| {r['gait']} | {r['status']} | {r['iterations']} | {r['seconds']:.0f} | "
                     f"{r['max_constraint_violation']:.1e} | {v2(r['commanded_m_s'])} | {v2(r.get('achieved_m_s'))} | "
                     f"{'-' if fs is None else f'{fs:.3f}'} | {'-' if drift is None else f'{drift:.3f}'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "gait_lib"), help="library folder (default runs/gait_lib)")
    ap.add_argument("--only", nargs="+", choices=GAITS, default=None, help="these gaits only")
    ap.add_argument("--again", action="store_true", help="solve gaits whose report.json exists again")
    ap.add_argument("--summary", action="store_true", help="solve nothing: the table of what is there")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = args.only or list(GAITS)

    def log(m):
        print(m, file=sys.stderr, flush=True)

    failed = []
    if not args.summary:
        for name in names:
            if (out / name / "report.json").is_file() and not args.again:
                log(f"{name}: solved already ({out / name / 'report.json'}); --again solves it again")
                continue
            if solve(name, out, log) != 0:
                failed.append(name)
    rows = [measure(n, out / n) for n in names]
    md = table(rows)
    print(md)
    (out / "library.md").write_text(md + "\n", encoding="utf-8")
    (out / "library.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    bad = [r["gait"] for r in rows if not r.get("success") or r.get("velocity_error_m_s", 1.0) > 0.03]
    if bad:
        log(f"not usable (unsolved, failed, or off the commanded velocity by more than 3 cm/s): {', '.join(bad)}")
    return 1 if (failed or bad) else 0


if __name__ == "__main__":
    sys.exit(main())
