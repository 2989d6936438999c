"""`diffwalk character NAME_OR_FILE [--mjcf OUT.xml] [--format text|json]`

Summarises a character (a built-in name, a YAML or an MJCF file): its parts with parent,
mass, joint axes and limits, the total mass, the sizes of q, qd, the action and the
observation.  ``--mjcf`` also writes it as an MJCF model for MuJoCo.
"""

from __future__ import annotations

import argparse
import json
import math

from .articulation import Articulation
from .spec import builtin_names, load_character


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.split("\n\n", 1)[1]
    parser.add_argument("character", metavar="NAME_OR_FILE",
                        help=f"built-in character ({', '.join(builtin_names())}), YAML or MJCF (.xml) file")
    parser.add_argument("--mjcf", metavar="OUT.xml", help="also write the character as MJCF")
    parser.add_argument("--drives", choices=("position", "none"), default="position",
                        help="actuators in the MJCF: position servos with the drive gains (default), or none")
    parser.add_argument("--format", choices=("text", "json"), default="text", help="output format")


def run(args: argparse.Namespace) -> int:
    art = load_character(args.character)
    if args.mjcf:
        from ..errors import UsageError
        from .mjcf import export_mjcf

        try:
            export_mjcf(art, args.mjcf, drives=args.drives)
        except OSError as e:
            raise UsageError(f"{args.mjcf}: cannot write: {e.strerror or e}") from None
    summary = summarise(art)
    print(json.dumps(summary, indent=2) if args.format == "json" else format_text(summary))
    if args.mjcf and args.format == "text":
        print(f"\nwrote {args.mjcf}")
    return 0


def _deg(x: float) -> float | None:
    return round(math.degrees(x), 6) if math.isfinite(x) else None


def summarise(art: Articulation) -> dict:
    """the summary as plain data (limits in degrees, None where unlimited)"""
    parts = []
    for b, name in enumerate(art.body_names):
        s, c = int(art.body_dof_start[b]), int(art.body_dof_count[b])
        joint = [j for j in range(art.joint_count) if art.joint_body[j] == b]
        parts.append({
            "name": name,
            "parent": None if b == 0 else art.body_names[art.body_parent[b]],
            "mass": float(art.body_mass[b]),
            "joint": "free" if b == 0 else ("welded" if c == 0 else "hinges"),
            "axes": [] if b == 0 else [
                {"name": art.dof_names[d], "axis": [float(x) for x in art.dof_axis[d]],
                 "lower_deg": _deg(art.dof_lower[d]), "upper_deg": _deg(art.dof_upper[d])}
                for d in range(s, s + c)
            ],
            "drive": None if not joint else {
                "stiffness": float(art.dof_stiffness[s]), "damping": float(art.dof_drive_damping[s]),
                "max_force": float(art.joint_max_force[joint[0]]),
            },
        })
    return {
        "name": art.name,
        "parts": parts,
        "part_count": art.body_count,
        "total_mass": art.total_mass,
        "coord_count": art.coord_count,
        "dof_count": art.dof_count,
        "hinge_count": art.hinge_count,
        "driven_joint_count": art.joint_count,
        "action_size": art.action_size,
        "observation_size": art.observation_size,
    }


def format_text(s: dict) -> str:
    lines = [
        f"{s['name']}: {s['part_count']} parts, {s['total_mass']:g} kg, "
        f"{s['hinge_count']} hinge axes in {s['driven_joint_count']} driven joints",
        f"q: {s['coord_count']}  qd: {s['dof_count']}  actions: {s['action_size']}  "
        f"observations: {s['observation_size']}",
        "",
    ]
    w = max(len(p["name"]) for p in s["parts"])
    lines.append(f"{'part':<{w}}  {'parent':<{w}}  {'mass kg':>7}  joint (limits in degrees)")
    for p in s["parts"]:
        if p["axes"]:
            joint = "  ".join(f"{a['name'].split(':', 1)[1]} {_limits(a)}" for a in p["axes"])
        else:
            joint = p["joint"]
        if p["drive"]:
            d = p["drive"]
            joint += f"  (drive {d['stiffness']:g} N m/rad, {d['damping']:g} N m s/rad, max {d['max_force']:g} N m)"
        lines.append(f"{p['name']:<{w}}  {p['parent'] or '-':<{w}}  {p['mass']:>7g}  {joint}")
    return "\n".join(lines)


def _limits(a: dict) -> str:
    if a["lower_deg"] is None or a["upper_deg"] is None:
        return "unlimited"
    return f"[{a['lower_deg']:.4g}, {a['upper_deg']:.4g}]"
