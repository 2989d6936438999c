"""Retargeting speed: seconds of CPU per second of motion (the peer is the clip's own duration).

    python bench/bench_retarget.py [CLIP ...] [--character walker] [--seconds 2] [--format json]

Prints, per clip, the clip's duration and frame rate, the wall and CPU seconds of
``diffwalk.motion.retarget.retarget`` and their ratio to the duration (below 1: faster than
real time). Default clips: mocap/walk.bvh and, where ../shared is beside the project, the
10.4 s CMU walk at 120 fps.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clips", nargs="*")
    ap.add_argument("--character", default="walker")
    ap.add_argument("--seconds", type=float, default=None, help="retarget only the first SECONDS of each clip")
    ap.add_argument("--format", choices=("text", "json"), default="text")
    args = ap.parse_args(argv)
    from diffwalk.motion import read
    from diffwalk.motion.retarget import retarget

    clips = args.clips or [str(ROOT / "mocap" / "walk.bvh")]
    shared = ROOT.parent / "shared" / "mocap" / "cmu_maxfriendly_bvh11" / "scaled_131_02.bvh"
    if not args.clips and shared.is_file():
        clips.append(str(shared))
    rows = []
    for path in clips:
        clip = read(path)
        if args.seconds is not None and clip.duration > args.seconds:
            clip = clip.subclip(0, int(round(args.seconds * clip.fps)) + 1)
        m = retarget(clip, args.character).metrics
        rows.append({"clip": path, "duration_s": clip.duration, "source_fps": clip.fps, "wall_s": m["seconds"],
                     "cpu_s": m["cpu_seconds"], "cpu_per_motion_second": m["cpu_seconds"] / max(clip.duration, 1e-9),
                     "wall_per_motion_second": m["seconds"] / max(clip.duration, 1e-9)})
    if args.format == "json":
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            print(f"{r['clip']}: {r['duration_s']:.2f} s at {r['source_fps']:g} fps: {r['cpu_s']:.2f} CPU s "
                  f"({r['cpu_per_motion_second']:.2f} per second of motion), {r['wall_s']:.2f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
