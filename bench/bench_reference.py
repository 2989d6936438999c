"""Imitation of an optimised reference gait against imitation of the raw retargeted clip.

Runs ``diffwalk imitate`` twice with the same configuration and seed, one after the other in
this process' run: once on the reference written by ``diffwalk trajopt`` (``reference.npz``:
dynamically consistent with the simulator) and once on the clip it was warm-started from
(kinematic mocap, retargeted). Each run's pose error is measured to its own reference (the
final evaluation of ``diffwalk imitate``: looped playback from the start pose). Prints one row
per run and the ratio of the clip's pose error to the optimised reference's.

    python bench/bench_reference.py --reference runs/trajopt/reference.npz --clip mocap/walk.bvh \\
        --out runs/bench-reference --format json

Extra ``diffwalk imitate`` arguments follow ``--`` (e.g. ``-- --quick`` or ``-- --set gradient.max_env_steps=50000``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

KEYS = ("eval/pose_error_m", "eval/deepmimic_reward", "eval/seconds_without_fall", "time/env_steps", "time/wall_seconds")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reference", required=True, help="reference.npz of a diffwalk trajopt run")
    p.add_argument("--clip", required=True, help="the clip the trajectory optimisation started from")
    p.add_argument("--character", default=None, help="default: the reference's")
    p.add_argument("--out", required=True, help="directory for the two run directories")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--format", choices=("text", "json"), default="text")
    a = p.parse_args(argv)
    for f in (a.reference, a.clip):
        if not Path(f).is_file():
            print(f"error: {f}: no such file", file=sys.stderr)
            return 2
    from diffwalk.motion.reference import Reference

    character = a.character or Reference.load(a.reference).character
    out = Path(a.out)
    if out.exists() and any(out.iterdir()) and not a.overwrite:
        print(f"error: {out}: directory exists and is not empty (use --overwrite)", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, src in (("optimised_reference", a.reference), ("retargeted_clip", a.clip)):
        run_dir = out / name
        cmd = [sys.executable, "-m", "diffwalk", "imitate", src, "--character", character, "--out", str(run_dir),
               "--no-progress"] + (["--overwrite"] if a.overwrite else []) + extra
        print(f"== {name}: {' '.join(cmd[2:])}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        r = subprocess.run(cmd)
        if r.returncode != 0:
            print(f"error: diffwalk imitate failed on {src} (exit {r.returncode})", file=sys.stderr)
            return 1
        m = json.loads((run_dir / "metrics.json").read_text())
        row = {"run": name, "source": src, "character": character, **{k: m.get(k) for k in KEYS},
               "seconds": round(time.perf_counter() - t0, 1)}
        rows.append(row)
    pe = {r["run"]: r["eval/pose_error_m"] for r in rows}
    result = {"rows": rows,
              "ratio_clip_over_optimised": (pe["retargeted_clip"] / pe["optimised_reference"]
                                            if pe["optimised_reference"] else None),
              "optimised_lower": pe["optimised_reference"] < pe["retargeted_clip"]}
    (out / "bench_reference.json").write_text(json.dumps(result, indent=1) + "\n")
    if a.format == "json":
        print(json.dumps(result, indent=1))
    else:
        for r in rows:
            print(f"{r['run']:20s} pose error {r['eval/pose_error_m']:.4f} m, reward {r['eval/deepmimic_reward']:.3f}, "
                  f"{r['eval/seconds_without_fall']:.1f} s without falling, {r['time/env_steps']} env steps, "
                  f"{r['seconds']:.0f} s")
        print(f"pose error ratio clip / optimised reference: {result['ratio_clip_over_optimised']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
