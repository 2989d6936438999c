"""The gait library of a steering problem: its style section's clips as gait tables."""

from __future__ import annotations

import sys

import numpy as np
import torch

from ..learn.playback import make_playback
from ..learn.reference import load_reference
from ..motion.errors import MotionError
from .gaits import Gait, GaitTables, gait_from_playback, standing_gait

LEG_WORDS = ("thigh", "shin", "foot", "toe", "leg", "knee", "ankle", "hip")


def _direction_name(g: Gait) -> str:
    d = g.direction_deg
    if d is None:
        return "stand"
    for name, ang in (("forward", 0.0), ("left", 90.0), ("backward", 180.0), ("right", -90.0)):
        if abs((d - ang + 180.0) % 360.0 - 180.0) <= 45.0:
            return name
    return f"dir{d:+.0f}"


def standing_pose(art, like: Gait | None) -> np.ndarray:
    """generalized coordinates of a standing pose: legs straight (0), the upper body's hinges
    the mean of ``like``'s cycle (arms hanging as they swing), upright, lowest point 2 mm above
    the ground"""
    from ..trajopt.shooting.setup import _lowest_point

    q = art.rest_q()
    if like is not None:
        names = [art.dof_names[6 + i].lower() for i in range(art.hinge_count)]
        mean = like.hinges.mean(0)
        for i, n in enumerate(names):
            if not any(w in n for w in LEG_WORDS):
                q[7 + i] = mean[i]
    q[2] -= _lowest_point(art, q) - 0.002
    return q


def _aligned(gaits: list[Gait]) -> list[Gait]:
    """every clip gait's phase aligned to the first one of its direction (reversed gaits keep the
    alignment they are made with)"""
    from .gaits import GROUP_DEG, align_phase

    out: list[Gait] = []
    for g in gaits:
        d = g.direction_deg
        first = next((h for h in out if d is not None and h.direction_deg is not None
                      and abs((h.direction_deg - d + 180) % 360 - 180) <= GROUP_DEG), None)
        out.append(g if first is None or "(reversed)" in g.source else align_phase(g, first))
    return out


def build_library(problem, art, hz: float, dtype=torch.float32, log=None) -> tuple[GaitTables, list[dict]]:
    """(tables, a description per gait) of ``problem.style``; a bad clip raises MotionError
    naming it"""
    say = log or (lambda s: print(s, file=sys.stderr))
    gaits: list[Gait] = []
    info = []
    for src in problem.style.gaits:
        path = problem.path(src.clip)
        if not path.is_file():
            raise FileNotFoundError(f"{problem.source or 'problem'}: style.gaits: {src.clip}: no such file")
        ref, how = load_reference(path, art)
        pb = make_playback(ref, art, hz=hz, dtype=torch.float64, episode="loop")
        g = gait_from_playback(pb, src.name or "gait")
        if not src.name:
            g.name = _direction_name(g)
        gaits.append(g)
        if src.reverse:
            gaits.append(g.reverse(src.reverse))
    gaits = _aligned(gaits)
    names = [g.name for g in gaits]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise MotionError(f"{problem.source or 'problem'}: style.gaits: two gaits named {', '.join(dup)} "
                          f"(give each a name)")
    if problem.style.standing or not gaits:
        gaits.append(standing_gait(standing_pose(art, gaits[0] if gaits else None)))
    for g in gaits:
        info.append({"name": g.name, "velocity_m_s": [float(x) for x in g.velocity], "period_s": g.period,
                     "frames": g.frames, "source": g.source})
        say(f"gait {g.name}: {g.speed:.2f} m/s towards {g.direction_deg if g.direction_deg is not None else 0:+.0f} deg"
            f", period {g.period:.2f} s ({g.source})")
    return GaitTables(gaits, dtype=dtype), info
