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


SLIP_WARN_M_S = 0.05
"""``diffwalk train`` notes a commanded reference whose stance feet slide faster than this [m/s]"""


def reference_foot_slip(problem, art, tables: GaitTables, hz: float, seconds: float = 3.0,
                        settle_seconds: float = 1.0, contact_m: float = 0.01) -> list[dict]:
    """How far the commanded reference's stance feet slide: per moving mode of the problem's
    commands and per speed (the low end, middle and high end of its range), the median
    horizontal speed [m/s] of each foot's lowest contact point over the steps where that point
    is within ``contact_m`` of the ground in this step and the one before (the larger of the two
    feet), over ``seconds`` of a constant command after ``settle_seconds``. A reference that
    slides its feet asks the character for what friction does not give: cadence clamped
    (``style.cadence``) below a gait's speed, a direction no gait covers, two gaits of different
    strides blended at one phase (``style.speed_blend: blend``)"""
    import math

    from ..rewards import Skeleton
    from ..rewards.quat import quat_rotate
    from ..sim.model import contact_points
    from .commands import MODE_OFFSET_DEG
    from .reference import CommandedReference

    sk = Skeleton.from_articulation(art)
    feet = [f for f in (sk.foot_l, sk.foot_r) if f is not None]
    modes = [m for m in ("forward", "backward", "left", "right") if problem.commands.modes.get(m, 0) > 0]
    cb, cl, cr = (np.asarray(x) for x in contact_points(art))
    if not feet or not modes or not all((cb == f).any() for f in feet):
        return []
    probes = []
    for m in modes:
        lo, hi = problem.commands.speed.get(m, problem.commands.speed["forward"])
        probes += [(m, float(v)) for v in sorted({lo, 0.5 * (lo + hi), hi}) if v > 0.05]
    W, d = len(probes), torch.float64
    cref = CommandedReference.for_style(art, tables, W, hz, problem.style, dtype=d)
    # the path along +x, the facing turned by each mode's look offset (backwards: 180 deg)
    off = torch.tensor([math.radians(MODE_OFFSET_DEG[m]) for m, _ in probes], dtype=d)
    speed = torch.tensor([v for _, v in probes], dtype=d)
    every = torch.ones(W, dtype=torch.bool)
    cref.command(every, velocity=torch.stack([speed * torch.cos(-off), speed * torch.sin(-off)], -1), facing=off,
                 stand=torch.zeros(W, dtype=torch.bool))
    cref.reset(every, torch.zeros(W, dtype=torch.long), torch.zeros(W, 2, dtype=d))
    n0, n = int(round(settle_seconds * hz)), int(round((settle_seconds + seconds) * hz))
    cref.commit(torch.full((W,), n0, dtype=torch.long))
    q = torch.stack([cref.at(cref.k + i)["q"] for i in range(n - n0 + 1)])  # (T, W, nq): poses only
    kin = cref.kin(q.reshape(-1, q.shape[-1]), None)
    rates = []
    for f in feet:  # the foot's contact points in the world, z above the ground: (T, W, points, 3)
        i = np.flatnonzero(cb == f)
        pos, rot = kin["body_pos"][:, f], kin["body_quat"][:, f]
        loc = torch.tensor(cl[i], dtype=d)
        x = (pos[:, None] + quat_rotate(rot[:, None].expand(-1, len(i), 4), loc[None].expand(len(pos), -1, 3)))
        x = x.reshape(q.shape[0], W, len(i), 3).numpy().copy()
        x[..., 2] -= cr[i]
        low = x[1:, ..., 2].argmin(-1)  # (T-1, W): the lowest point, followed from the step before
        tt, ww = np.meshgrid(np.arange(x.shape[0] - 1), np.arange(W), indexing="ij")
        a, b = x[tt, ww, low], x[tt + 1, ww, low]
        rates.append((np.linalg.norm(b[..., :2] - a[..., :2], axis=-1) * hz,
                      (a[..., 2] < contact_m) & (b[..., 2] < contact_m)))
    out = []
    for w, (m, s) in enumerate(probes):
        per_foot = [float(np.median(v[on[:, w], w])) for v, on in rates if on[:, w].any()]
        out.append({"mode": m, "speed_m_s": s, "stance_foot_speed_m_s": max(per_foot) if per_foot else None})
    return out
