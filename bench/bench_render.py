"""Rendering speed of ``diffwalk render`` (EXR + PNG frames) beside the project's video renderer.

    python bench/bench_render.py [--frames 1500] [--seconds 20] [--size 640x360] [--peer-frames N]
                                 [--keep DIR] [--format json]

Makes a run directory with 20 s of the walker walking (75 Hz: 1,501 frames; root at 1.2 m/s,
every hinge swinging within its limits; ``motion.bvh`` and a record naming the character),
loads the ray-casting kernel once (``warmup_s``, not timed), then times
``diffwalk render RUN --frames 0:FRAMES --size WxH`` end to end in this process (reading the
BVH, casting, writing every EXR and PNG, render.json): wall and CPU seconds (all threads),
frames per second. The peer, timed in the same run on the same frames: the project's video
renderer (:func:`diffwalk.render.video.render_video`: shapes drawn in 2-D with Pillow, H.264
through ffmpeg) writing ``preview.mp4`` at 640x352 (an mp4's sides are multiples of 16).
``ratio_vs_peer`` is our frames per second over the peer's. The load average before and after
is printed: on a shared machine other processes take cores, and the wall time with them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HZ = 75.0


def walking(art, seconds: float = 20.0) -> np.ndarray:
    """the walker's coordinates (frames, nq): root forward at 1.2 m/s, hinges swinging"""
    t = np.arange(int(round(seconds * HZ)) + 1) / HZ
    q = np.tile(art.rest_q(), (len(t), 1))
    q[:, 0], q[:, 1], q[:, 2] = 1.2 * t, 0.2 * np.sin(0.3 * t), q[0, 2] + 0.02 * np.sin(6 * t)
    yaw = 0.3 * np.sin(0.5 * t)
    q[:, 3:7] = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    rng = np.random.default_rng(0)
    lo, hi = art.dof_lower[6:], art.dof_upper[6:]
    q[:, 7:] = 0.5 * (lo + hi) + 0.4 * (hi - lo) * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.5, 1.5, len(lo))
                                                          + rng.uniform(0, 6, len(lo)))
    return q


def make_run(d: Path, art, q: np.ndarray) -> Path:
    from diffwalk.motion.bvh import write_bvh
    from diffwalk.sim.export import clip_from_trajectory

    d.mkdir(parents=True, exist_ok=True)
    write_bvh(clip_from_trajectory(art, q, HZ, source="bench_render walk"), d / "motion.bvh")
    (d / "metrics.json").write_text(json.dumps({"character": art.name}))
    return d


def _timed(fn):
    import contextlib
    import io

    t0, c0 = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(io.StringIO()):  # the command's own summary line
        fn()
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the walk [s] (default 20: 1,501 frames)")
    ap.add_argument("--size", default="640x360")
    ap.add_argument("--peer-frames", type=int, default=None, help="frames of the peer (default: --frames)")
    ap.add_argument("--keep", default=None, help="render into this directory and keep it (default: a temporary one)")
    ap.add_argument("--format", choices=("text", "json"), default="text")
    args = ap.parse_args(argv)
    if args.frames < 1 or not args.seconds > 0:
        print("bench_render: --frames must be 1 or more and --seconds positive", file=sys.stderr)
        return 2
    from diffwalk.cli import _init_warp_quietly, main as cli
    from diffwalk.character import load_character
    from diffwalk.render.video import render_video

    _init_warp_quietly()
    art = load_character("walker")
    q = walking(art, args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        run = make_run(base / "run", art, q)
        warmup, _ = _timed(lambda: cli(["render", str(run), "--frames", "0:2", "--size", "32x18", "--out",
                                         str(base / "warmup"), "--overwrite", "--no-progress"]))
        out = base / "render"
        load0 = os.getloadavg()
        argv_r = ["render", str(run), "--frames", f"0:{args.frames}", "--size", args.size, "--out", str(out),
                  "--overwrite", "--no-progress"]
        status = []
        wall, cpu = _timed(lambda: status.append(cli(argv_r)))
        load1 = os.getloadavg()
        info = json.loads((out / "render.json").read_text())
        n = info["timings"]["frames"]
        size = sum((out / f"frame_{f['index']:05d}.{ext}").stat().st_size
                   for f in info["streams"][0]["frames"] for ext in ("exr", "png"))
        pn = args.peer_frames or args.frames
        peer = {}
        p_wall, p_cpu = _timed(lambda: peer.update(render_video(art, q[:pn], None, base / "preview.mp4", hz=HZ,
                                                                fps=HZ, size=(640, 352))))
    row = {"command": " ".join(["diffwalk", *argv_r[:1], "RUN", *argv_r[2:]]), "frames": n, "size": info["size"],
           "wall_s": wall, "cpu_s": cpu, "frames_per_s": n / wall, "render_wall_s": info["timings"]["wall_s"],
           "raycast_s": info["timings"]["raycast_s"], "write_thread_s": info["timings"]["write_thread_s"],
           "bytes_per_frame": size / max(n, 1), "warmup_s": warmup, "threads": info["timings"]["threads"],
           "peer": "diffwalk.render.video.render_video: preview.mp4 640x352 (Pillow 2-D, H.264)",
           "peer_frames": peer.get("frames", pn), "peer_wall_s": p_wall, "peer_cpu_s": p_cpu,
           "peer_frames_per_s": peer.get("frames", pn) / p_wall, "cpu_count": os.cpu_count(),
           "load_average_before": list(load0), "load_average_after": list(load1), "target_s": 60.0,
           "rc": status[0]}
    row["ratio_vs_peer"] = row["frames_per_s"] / row["peer_frames_per_s"]
    if args.format == "json":
        print(json.dumps(row, indent=1))
    else:
        print(f"{row['command']}")
        print(f"  {n} frames {info['size'][0]}x{info['size'][1]} EXR+PNG: {wall:.1f} s wall, {cpu:.1f} s CPU, "
              f"{row['frames_per_s']:.1f} frames/s ({row['bytes_per_frame'] / 1024:.0f} KiB/frame); target "
              f"<= {row['target_s']:.0f} s for 1,500 frames")
        print(f"  peer (video renderer, mp4 640x352): {row['peer_frames']} frames, {p_wall:.1f} s wall, "
              f"{p_cpu:.1f} s CPU, {row['peer_frames_per_s']:.1f} frames/s; ratio {row['ratio_vs_peer']:.2f}x")
        print(f"  load average before {load0[0]:.2f}, after {load1[0]:.2f} on {os.cpu_count()} cores; "
              f"kernel load (untimed) {warmup:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
