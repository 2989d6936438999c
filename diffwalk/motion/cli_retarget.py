"""``diffwalk retarget CLIP --character walker -o REF.npz``: a clip as a character's reference.

Writes the :class:`~diffwalk.motion.reference.Reference` (``.npz``: q, qd, body positions, foot
contacts, phase, fps, loop flag, source, metrics) and a BVH of the character performing it
(beside the reference, same name with ``.bvh``; for Blender).  Prints the quality numbers
(:mod:`diffwalk.motion.retarget` defines them) as text or, with ``--format json``, as one JSON
object with ``frames``, ``fps``, ``keypoint_error_m`` (mean, max), ``keypoint_error_worst``
(the frame, time and key point of the max), ``limit_violations``, ``foot_skate_m`` (mean, max per
contact frame), ``penetration_m``, ``seconds`` and more.

Examples::

    diffwalk retarget mocap/walk.bvh --character walker -o walk_walker.npz
    diffwalk retarget clip.bvh --character ybot -o ref.npz --map mocap/maps/smpl.yaml --format json

Bad input (a broken clip, joints that cannot be mapped, an existing output without
``--overwrite``) exits with status 2 and writes nothing.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from .bvh import UNITS, write_bvh
from .errors import MotionError
from .load import read
from .retarget import REFERENCE_FPS, RetargetOptions, retarget


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("clip", help="a BVH file or a DeepMimic motion file (humanoid3d_*.txt)")
    parser.add_argument("--character", default="walker",
                        help="built-in character name (walker, ybot) or a character file "
                             "(default: walker)")
    parser.add_argument("-o", "--output", required=True, help="the reference to write (.npz)")
    parser.add_argument("--bvh", default=None,
                        help="where to write the character's BVH (default: the output with .bvh)")
    parser.add_argument("--no-bvh", action="store_true", help="do not write a BVH")
    parser.add_argument("--map", default=None,
                        help="a joint map file (YAML, see mocap/maps/README.md); default: detect "
                             "the convention (user maps in mocap/maps included)")
    parser.add_argument("--fps", type=float, default=REFERENCE_FPS,
                        help=f"frame rate of the reference (default: {REFERENCE_FPS:g}, the "
                             f"simulator's physics rate)")
    parser.add_argument("--swing-clearance", type=float, default=0.0, metavar="M",
                        help="hold a foot that is not in contact at least M metres above the floor "
                             "(a clip whose swing foot skims it; default 0)")
    parser.add_argument("--units", default="auto",
                        help=f"BVH length unit: auto, {', '.join(UNITS)} or metres per unit")
    parser.add_argument("--up", choices=("auto", "y", "z"), default="auto", help="BVH up axis")
    parser.add_argument("--overwrite", "--force", dest="overwrite", action="store_true",
                        help="replace existing outputs (the word every command uses)")
    parser.add_argument("--format", choices=("text", "json"), default="text",
                        help="output format of the report (default: text)")


def report(metrics: dict, outputs: dict) -> dict:
    """the JSON report: the metrics plus the files written"""
    keys = ("frames", "fps", "duration_s", "keypoint_error_m", "limit_violations", "foot_skate_m",
            "penetration_m", "seconds")
    out = {k: metrics[k] for k in keys}
    out.update({k: v for k, v in metrics.items() if k not in out})
    out["outputs"] = outputs
    return out


def format_text(rep: dict) -> str:
    k, s = rep["keypoint_error_m"], rep["foot_skate_m"]
    lines = [
        f"retargeted:   {rep['source_frames']} frames at {rep['source_fps']:.6g} fps "
        f"({rep['convention']}) -> {rep['character']}, {rep['frames']} frames at "
        f"{rep['fps']:g} fps, scale {rep['scale']:.4f}{', loop' if rep['loop'] else ''}",
        f"key points:   error mean {k['mean'] * 100:.2f} cm, max {k['max'] * 100:.2f} cm "
        f"(mid-hip relative, {len(rep['keypoints'])} points)"
        + (f"; max at {w['point']}, frame {w['frame']} ({w['time_s']:.2f} s)"
           if (w := rep.get("keypoint_error_worst")) else ""),
        f"limits:       {rep['limit_violations']} violations",
        f"feet:         skate mean {s['mean'] * 1000:.2f} mm, max {s['max'] * 1000:.2f} mm per "
        f"contact frame; penetration {rep['penetration_m'] * 1000:.2f} mm; contact frames "
        + ", ".join(f"{b} {n}" for b, n in rep["contact_frames"].items()),
        f"time:         {rep['seconds']:.2f} s",
    ]
    lines += [f"note:         {n}" for n in rep.get("notes", [])]
    lines += [f"wrote:        {p}" for p in rep["outputs"].values() if p]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = Path(args.output)
    bvh = None if args.no_bvh else Path(args.bvh) if args.bvh else out.with_suffix(".bvh")
    for path in (out, bvh):
        if path is None:
            continue
        if path.exists() and not args.overwrite:
            raise MotionError(f"{path}: exists; pass --overwrite to replace it")
        if not path.parent.is_dir():
            raise MotionError(f"{path}: no such directory {path.parent}")
    if bvh is not None and bvh.resolve() == out.resolve():
        raise MotionError(f"{out}: the reference and the BVH would be the same file")
    clip = read(args.clip, units=args.units, up=args.up)
    options = RetargetOptions(fps=args.fps, swing_clearance=args.swing_clearance)
    result = retarget(clip, args.character, joint_map=args.map, options=options)
    result.reference.save(out)
    if bvh is not None:
        write_bvh(result.clip, bvh, units="cm", up="y")
    rep = report(result.metrics, {"reference": str(out), "bvh": str(bvh) if bvh else None})
    rep["total_seconds"] = time.perf_counter() - t0
    print(json.dumps(rep, indent=2) if args.format == "json" else format_text(rep))
    return 0
