"""``diffwalk imitate CLIP --seeds 0 1 2 --out DIR``: one run per training seed and their
distribution.

Each seed trains in ``DIR/seed-<s>`` exactly as ``diffwalk imitate CLIP --seed s`` would (the
same options otherwise); an interrupted set continues with ``--resume`` (finished seeds are
kept, an unfinished one resumes from its checkpoint). ``DIR/seeds.json`` and ``DIR/seeds.md``
give per seed and over the seeds (mean and worst) the test's pose error, global root error,
starts without a fall, hip torque, the robustness tests and the time.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..rundir import atomic_write_text, jsonable, write_json

HEADLINE = (
    # key, label, worst is the larger (True) or the smaller (False)
    ("test/pose_error_m", "pose error [m]", True),
    ("test/pose_error_worst_m", "pose error, worst start [m]", True),
    ("test/pose_error_raw_m", "pose error vs the raw clip [m]", True),
    ("test/root_error_mean_m", "global root error, mean [m]", True),
    ("test/root_error_worst_m", "global root error, worst start [m]", True),
    ("test/heading_error_mean_deg", "heading error [deg]", True),
    ("test/starts_without_fall", "starts 20 s without a fall", False),
    ("test/hip_peak_Nm_per_kg", "peak hip torque [N m/kg]", True),
    ("test/cost_of_transport", "cost of transport", True),
    ("time/env_steps", "environment steps", True),
    ("time/wall_seconds", "training wall time [s]", True),
)


def _robust_rows(m: dict) -> dict:
    rob = m.get("robustness")
    if not rob:
        return {}
    out = {f"push_{d}_N": p["largest_survived_N"] for d, p in rob.get("pushes", {}).items()}
    for name, t in rob.get("model_tests", {}).items():
        out[f"{name}_falls"] = t["falls"]
    if rob.get("mujoco"):
        out["mujoco_falls"] = rob["mujoco"]["falls"]
        out["mujoco_seconds_without_fall_worst"] = rob["mujoco"]["seconds_without_fall"]["worst"]
    primary = "gradient" if "gradient" in m else "ppo"
    out["last5_validations_pass"] = bool(m.get(primary, {}).get("validation", {}).get("last5_all_pass"))
    return out


def summarise_seeds(runs: dict[int, dict], headline=HEADLINE) -> dict:
    """per seed and mean / worst over the seeds of the ``headline`` keys (and the robustness
    tests where the runs have them)"""
    seeds = sorted(runs)
    rows = {}
    for key, _label, larger_worse in headline:
        vals = [runs[s].get(key) for s in seeds]
        vals = [v for v in vals if v is not None]
        if not vals:
            continue
        rows[key] = {"per_seed": {s: runs[s].get(key) for s in seeds}, "mean": float(np.mean(vals)),
                     "worst": float(np.max(vals) if larger_worse else np.min(vals))}
    rob = {s: _robust_rows(runs[s]) for s in seeds}
    keys = sorted({k for r in rob.values() for k in r})
    for k in keys:
        vals = [rob[s].get(k) for s in seeds if rob[s].get(k) is not None]
        if not vals:
            continue
        if isinstance(vals[0], bool):
            rows[k] = {"per_seed": {s: rob[s].get(k) for s in seeds}, "all": bool(all(vals))}
            continue
        larger_worse = k.endswith("_falls")
        rows[k] = {"per_seed": {s: rob[s].get(k) for s in seeds}, "mean": float(np.mean(vals)),
                   "worst": float(np.max(vals) if larger_worse else np.min(vals))}
    return {"seeds": seeds, "rows": rows}


def markdown(summary: dict, title: str, headline=HEADLINE) -> str:
    seeds = summary["seeds"]
    lines = [f"# {title}", "", "| | " + " | ".join(f"seed {s}" for s in seeds) + " | mean | worst |",
             "|---|" + "---|" * (len(seeds) + 2)]
    labels = {k: lab for k, lab, _ in headline}
    for key, r in summary["rows"].items():
        vals = ["-" if r["per_seed"].get(s) is None else f"{r['per_seed'][s]:.4g}" if not isinstance(
            r["per_seed"][s], bool) else str(r["per_seed"][s]) for s in seeds]
        if "all" in r:
            tail = ["all" if r["all"] else "not all", ""]
        else:
            tail = [f"{r['mean']:.4g}", f"{r['worst']:.4g}"]
        lines.append(f"| {labels.get(key, key)} | " + " | ".join(vals + tail) + " |")
    return "\n".join(lines) + "\n"


def run_seeds(args, run_one, headline=HEADLINE, title=None) -> int:
    """train every seed of ``args.seeds`` into ``args.out/seed-<s>`` with ``run_one(args)``;
    ``title(first_metrics, n) -> str`` names the table (default: an imitation's)"""
    if args.out is None:
        raise UsageError("--seeds needs --out (the directory of the seeds' runs)")
    if args.seed is not None:
        raise UsageError("give --seed or --seeds, not both")
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not (args.resume or args.overwrite):
        raise UsageError(f"{out}: directory exists and is not empty (use --resume to continue, --overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    runs = {}
    for s in args.seeds:
        sub = copy.copy(args)
        sub.seeds = None
        sub.seed = s
        sub.out = str(out / f"seed-{s}")
        done = (Path(sub.out) / "metrics.json").is_file()
        if done and args.resume:
            print(f"seed {s}: finished earlier ({sub.out})", file=sys.stderr)
        else:
            sub.resume = bool(args.resume and (Path(sub.out) / "checkpoint.pt").is_file())
            print(f"seed {s}: {sub.out}", file=sys.stderr)
            rc = run_one(sub)
            if rc:
                return rc
        runs[s] = json.loads((Path(sub.out) / "metrics.json").read_text())
    first = runs[args.seeds[0]]
    if title is None:
        name = (f"{first['character']} ({first['strength']} strength) imitating {first['clip']}: "
                f"{len(runs)} training seeds")
    else:
        name = title(first, len(runs))
    summary = summarise_seeds(runs, headline)
    summary["title"] = name
    write_json(out / "seeds.json", jsonable(summary))
    text = markdown(summary, name, headline)
    atomic_write_text(out / "seeds.md", text)
    print(text)
    return 0
