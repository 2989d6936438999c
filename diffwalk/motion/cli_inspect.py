"""``diffwalk inspect CLIP``: joints, frames, frame rate, units, convention and motion of a clip.

Examples::

    diffwalk inspect mocap/walk.bvh
    diffwalk inspect clip.bvh --units cmu --format json
"""

from __future__ import annotations

import argparse
import json
import math

from .bvh import UNITS, height_doubt, skeleton_height
from .clip import Clip
from .convention import canonical_joints, detect_convention
from .load import file_format, read
from .summary import motion_summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("clip", help="a BVH file or a DeepMimic motion file (humanoid3d_*.txt)")
    parser.add_argument("--format", choices=("text", "json"), default="text",
                        help="output format (default: text)")
    parser.add_argument("--units", default="auto",
                        help=f"BVH length unit: auto (guess from the skeleton height), "
                             f"{', '.join(UNITS)} or metres per file unit (default: auto)")
    parser.add_argument("--up", choices=("auto", "y", "z"), default="auto",
                        help="BVH up axis (default: auto)")


def _unit_name(scale: float) -> str:
    for name, value in UNITS.items():
        if math.isclose(scale, value, rel_tol=1e-9):
            return name
    return f"{scale:g} m"


def describe(clip: Clip, fmt: str, units: str, up: str) -> dict:
    """The report of ``diffwalk inspect`` as a JSON-ready dict.

    ``fmt``: the file format; ``units`` and ``up``: the options the clip was read with.
    """
    height_m = skeleton_height(clip.world_positions(), 2)
    notes = []
    if fmt == "deepmimic":
        units_how = up_how = "fixed by the format"
    else:
        height = height_m / clip.units_scale
        units_how = (f"guessed from the skeleton height, {height:.4g} file units"
                     if units == "auto" else "given")
        up_how = "detected" if up == "auto" else "given"
        doubt = height_doubt(height_m) if units == "auto" else None
        if doubt:
            notes.append(f"the guessed unit makes {doubt}: pass --units if that is wrong")
    convention = detect_convention(clip.joint_names)
    return {
        "clip": clip.source,
        "format": fmt,
        "joint_count": int(clip.joint_count - clip.end_sites.sum()),
        "end_site_count": int(clip.end_sites.sum()),
        "root": clip.joint_names[0],
        "joints": [{"name": name, "parent": clip.joint_names[p] if p >= 0 else None,
                    "end_site": bool(end)}
                   for name, p, end in zip(clip.joint_names, clip.parents, clip.end_sites)],
        "frames": clip.frame_count,
        "fps": clip.fps,
        "duration_s": clip.duration,
        "units": {"name": _unit_name(clip.units_scale), "metres_per_unit": clip.units_scale,
                  "how": units_how},
        "up_axis": {"axis": clip.up_axis, "how": up_how},
        "skeleton_height_m": height_m,
        "warnings": notes,
        "convention": convention,
        "canonical_joints": canonical_joints(clip.joint_names, convention),
        "motion": motion_summary(clip),
    }


def _tree(report: dict) -> list[str]:
    children: dict[str | None, list[dict]] = {}
    for joint in report["joints"]:
        children.setdefault(joint["parent"], []).append(joint)
    lines = []

    def walk(joint: dict, depth: int) -> None:
        end = " (end site)" if joint["end_site"] else ""
        lines.append(f"    {'  ' * depth}{joint['name']}{end}")
        for child in children.get(joint["name"], []):
            walk(child, depth + 1)

    for root in children[None]:
        walk(root, 0)
    return lines


def format_text(report: dict) -> str:
    """The report as text for people."""
    u, m = report["units"], report["motion"]
    lines = [
        f"clip:        {report['clip']} ({report['format']})",
        f"joints:      {report['joint_count']} and {report['end_site_count']} end sites, "
        f"root {report['root']}",
        f"frames:      {report['frames']} at {report['fps']:.6g} fps, "
        f"{report['duration_s']:.3f} s",
        f"units:       {u['name']} ({u['metres_per_unit']:.6g} m per file unit), {u['how']}",
        f"up axis:     {report['up_axis']['axis']} ({report['up_axis']['how']}), "
        f"converted to Z-up",
        f"height:      {report['skeleton_height_m']:.3f} m (joints, root left out)",
        *(f"warning:     {w}" for w in report["warnings"]),
        f"convention:  {report['convention']}",
        f"motion:      pelvis {m['pelvis_joint']}: path {m['path_length_m']:.3f} m, net "
        f"{m['net_displacement_m']:.3f} m, average speed {m['average_speed_mps']:.3f} m/s",
        f"             heading {m['heading_start_deg']:.1f} deg, change "
        f"{m['heading_change_deg']:+.1f} deg; pelvis height {m['pelvis_height_min_m']:.3f} "
        f"to {m['pelvis_height_max_m']:.3f} m; all joints {m['lowest_point_m']:.3f} to "
        f"{m['highest_point_m']:.3f} m",
        "canonical joints:",
    ]
    lines += [f"    {k:12s} {v}" for k, v in report["canonical_joints"].items()]
    lines.append("skeleton:")
    lines += _tree(report)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    clip = read(args.clip, units=args.units, up=args.up)
    report = describe(clip, file_format(args.clip), args.units, args.up)
    print(json.dumps(report, indent=2) if args.format == "json" else format_text(report))
    return 0
