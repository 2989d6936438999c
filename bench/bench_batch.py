"""Many clips in one command: a ``diffwalk imitate`` batch with N workers (and through a local Ray
cluster) beside the same clips trained one at a time, measured in the same run.

    python bench/bench_batch.py [CLIPS...] [--workers 2] [--ray] [--out DIR] [--format json]
                                [-- IMITATE OPTIONS...]

The peer: each clip singly, ``diffwalk imitate CLIP --out DIR/single/<name> OPTIONS`` (one
process with all the cores), its wall time measured around the process. Then the batch,
``diffwalk imitate CLIPS --out DIR/batch --workers N OPTIONS``, timed the same way; with
``--ray`` the same batch again through a Ray head started here (``ray start --head
--num-cpus=<cores>``, ``--ray 127.0.0.1:PORT``; stopped afterwards). Printed: the sum of the
single wall times, each batch's wall time and ``ratio`` = batch wall / (sum / N) (issue 12's
target: <= 1.15 for the 10 walk clips with 2 workers), and per clip whether the batch's (and
Ray's) test numbers equal the single run's (pose error, root error, falls, environment steps).

The clips default to the 10 walk clips of ``../shared/mocap`` (MANIFEST.md). The options
default to ``--quick --set gradient.max_minutes=60 --no-progress``: the quick run's
environment-step budget alone ends it, so a clip does the same work alone and in the batch (a
wall-clock budget would make the work depend on the load). Any other options after ``--``
replace them (``-- --set gradient.max_env_steps=100000 --set gradient.max_minutes=1000``). The
load average is printed before and after: the ratio means something only on an otherwise idle
machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT.parent / "shared" / "mocap"
WALKS = ["animtk_brynmawr/120_Nikki_FastWalk.bvh", "animtk_brynmawr/AverageWalk_LOOP.bvh",
         "bandai_namco/dataset-1_walk_normal_001.bvh", "bandai_namco/dataset-1_walk_normal_002.bvh",
         "bandai_namco/dataset-2_walk-turn-left_normal_001.bvh", "cmu_maxfriendly_bvh11/131_01.bvh",
         "cmu_maxfriendly_bvh11/scaled_131_02.bvh", "deepmimic/humanoid3d_walk.txt",
         "xia_deepmotionediting/neutral_01_000.bvh", "xia_deepmotionediting/strutting_01_000.bvh"]
DEFAULT_OPTIONS = ["--quick", "--set", "gradient.max_minutes=60", "--no-progress"]
COMPARED = ("test/pose_error_m", "test/root_error_mean_m", "test/starts_without_fall", "time/env_steps")


def diffwalk() -> list[str]:
    exe = Path(sys.executable).with_name("diffwalk")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "diffwalk"]


def timed(cmd: list[str], log: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    with open(log, "w") as f:
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
    return time.perf_counter() - t0, rc


def numbers(run: Path) -> dict | None:
    p = run / "metrics.json"
    if not p.is_file():
        return None
    m = json.loads(p.read_text())
    return {k: m.get(k) for k in COMPARED}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = None
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("clips", nargs="*", help="clip files (default: the 10 walk clips of ../shared/mocap)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ray", action="store_true", help="also run the batch through a local Ray cluster")
    p.add_argument("--out", default=None, help="keep the runs here (default: a temporary directory, removed)")
    p.add_argument("--format", choices=("text", "json"), default="text")
    a = p.parse_args(argv)
    clips = [str(Path(c).absolute()) for c in a.clips] or [str(MOCAP / c) for c in WALKS]
    missing = [c for c in clips if not Path(c).is_file()]
    if missing:
        print(f"bench_batch: no such clip: {missing[0]}", file=sys.stderr)
        return 2
    options = DEFAULT_OPTIONS if extra is None else extra
    import tempfile

    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_batch_"))
    if out.exists() and any(out.iterdir()):
        print(f"bench_batch: {out} is not empty", file=sys.stderr)
        return 2
    (out / "logs").mkdir(parents=True, exist_ok=True)
    say = (lambda s: print(s, file=sys.stderr, flush=True))
    load_before = os.getloadavg()
    sys.path.insert(0, str(ROOT))
    from diffwalk.learn.batch import clip_names

    names = clip_names(clips)  # the batch's own run directory names, DIR/<name>
    single = {}
    for c, n in zip(clips, names):
        wall, rc = timed(diffwalk() + ["imitate", c, "--out", str(out / "single" / n)] + options,
                         out / "logs" / f"single_{n}.log")
        single[n] = {"wall_seconds": wall, "rc": rc, "numbers": numbers(out / "single" / n)}
        say(f"single {n}: {wall:.1f} s (exit {rc})")
    total = sum(s["wall_seconds"] for s in single.values())
    result = {"clips": clips, "options": options, "workers": a.workers, "cpu_count": os.cpu_count(),
              "single": single, "sum_single_wall_seconds": total}

    def batch(name: str, more: list[str]) -> dict:
        d = out / name
        wall, rc = timed(diffwalk() + ["imitate"] + clips + ["--out", str(d), "--workers", str(a.workers)]
                         + more + options, out / "logs" / f"{name}.log")
        s = json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else {}
        per_clip = {}
        for n in single:
            got = numbers(d / n)
            per_clip[n] = {"numbers": got, "equal_to_single": got is not None and got == single[n]["numbers"]}
        r = {"wall_seconds": wall, "rc": rc, "ratio": wall / (total / a.workers) if total > 0 else None,
             "summary_wall_over_ideal": s.get("wall_over_ideal"), "per_clip": per_clip,
             "all_equal_to_single": all(v["equal_to_single"] for v in per_clip.values())}
        say(f"{name}: {wall:.1f} s, ratio {r['ratio']:.3f}, all clips equal to single: {r['all_equal_to_single']}")
        return r

    result["batch"] = batch("batch", [])
    if a.ray:
        ray = Path(sys.executable).with_name("ray")
        port = free_port()
        env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
        subprocess.check_call([str(ray), "start", "--head", f"--port={port}", f"--num-cpus={os.cpu_count()}",
                               "--include-dashboard=false"], env=env, stdout=subprocess.DEVNULL, cwd=ROOT)
        try:
            result["ray"] = batch("ray", ["--ray", f"127.0.0.1:{port}"])
        finally:
            subprocess.call([str(ray), "stop", "--force"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    result["load_average_before"] = load_before
    result["load_average_after"] = os.getloadavg()
    if a.format == "json":
        print(json.dumps(result, indent=1))
    else:
        print(f"{len(clips)} clips, options {' '.join(options)}")
        for n, s in single.items():
            print(f"  {n:45s} single {s['wall_seconds']:7.1f} s")
        print(f"sum of single wall times: {total:.1f} s; ideal with {a.workers} workers: {total / a.workers:.1f} s")
        for k in ("batch", "ray"):
            if k in result:
                r = result[k]
                print(f"{k}: {r['wall_seconds']:.1f} s = {r['ratio']:.3f} x the ideal; "
                      f"every clip's numbers equal to its single run's: {r['all_equal_to_single']}")
        print(f"load average before {load_before[0]:.2f}, after {result['load_average_after'][0]:.2f}")
    if not a.out:
        shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
