"""Run ``--quick`` of every shipped problem and print how long each took.

    python examples/quick_every_problem.py [--only NAME ...] [--out DIR] [--format json]

Each file in problems/ (a command schedule aside) with the command that runs it: a learning
problem (``task: steer | imitate``) by ``diffwalk train FILE --quick``, a trajectory problem by
``diffwalk trajopt FILE --quick``, one at a time into DIR/NAME (default runs/quick/). Printed per
problem: the command, its exit status and wall seconds; the issue's bound is 5 minutes each.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BOUND_S = 300.0


def problems(only=None):
    from diffwalk.problems import kind_of, read_data

    out = []
    for path in sorted((ROOT / "problems").glob("*.yaml")):
        if path.name.startswith("schedule_") or (only and path.stem not in only):
            continue
        kind = kind_of(read_data(path))
        out.append((path, "train" if kind == "learn" else "trajopt"))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", default=None, help="these problems only (file stems)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "quick"), help="parent of the run directories")
    ap.add_argument("--format", choices=("text", "json"), default="text")
    args = ap.parse_args(argv)
    rows = []
    for path, command in problems(args.only):
        cmd = [sys.executable, "-m", "diffwalk.cli", command, str(path), "--quick",
               "--out", str(Path(args.out) / path.stem), "--overwrite"]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        sec = time.perf_counter() - t0
        rows.append({"problem": path.name, "command": f"diffwalk {command} problems/{path.name} --quick",
                     "exit_status": r.returncode, "seconds": round(sec, 1), "within_5_min": sec <= BOUND_S,
                     "last_line": (r.stderr.strip().splitlines() or [""])[-1][:200] if r.returncode else ""})
        if args.format == "text":
            row = rows[-1]
            print(f"{row['problem']:40s} exit {row['exit_status']}  {row['seconds']:7.1f} s"
                  + ("" if row["within_5_min"] else "  OVER 5 MIN") + (f"  {row['last_line']}" if row["last_line"] else ""),
                  flush=True)
    summary = {"problems": rows, "slowest_s": max((r["seconds"] for r in rows), default=0.0),
               "over_5_min": [r["problem"] for r in rows if not r["within_5_min"]]}
    if args.format == "json":
        print(json.dumps(summary, indent=2))
    else:
        print(f"slowest {summary['slowest_s']:.1f} s; over 5 minutes: {', '.join(summary['over_5_min']) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
