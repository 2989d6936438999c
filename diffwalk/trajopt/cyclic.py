"""A reference motion as a periodic function of time, for warm starts and tracking.

:class:`CyclicMotion` takes a looping :class:`~diffwalk.motion.reference.Reference` (its last
frame is the first of the next cycle: period ``(T - 1) / fps``, ``diffwalk.learn.playback``'s
convention), removes the seam (the mismatch of every coordinate but the forward position is
spread linearly over the cycle, as playback does), and evaluates the OCP coordinates ``p``
(Euler root, :mod:`diffwalk.trajopt.gaitmodel`) at any time: ``p(t + period) = p(t) + stride``.
It also finds the touchdowns of the feet from the reference's contact labels, which give the
clip's foot-switch period.

:func:`reversed_reference` plays a reference backwards in time; ``CyclicMotion(ref,
backwards=True)`` then faces the motion along +x while it travels along -x (a forward walk
played backwards is a backward walk facing forward, its stride negative).
"""

from __future__ import annotations

import numpy as np

from ..motion.reference import Reference
from .gaitmodel import q_to_p


def reversed_reference(ref: Reference) -> Reference:
    """``ref`` played backwards in time: frame i is frame ``T - 1 - i``, velocities negated,
    contacts reversed (a loop stays a loop: its last frame is the first of the next cycle)"""
    return Reference(character=ref.character, q=np.array(ref.q)[::-1], qd=-np.array(ref.qd)[::-1],
                     body_pos=np.array(ref.body_pos)[::-1], contacts=np.array(ref.contacts)[::-1],
                     contact_bodies=ref.contact_bodies, fps=ref.fps, phase=None, loop=ref.loop,
                     source=f"{ref.source} (reversed)", info=dict(ref.info))


class CyclicMotion:
    def __init__(self, ref: Reference, feet: tuple[str, ...] = ("foot_l", "foot_r"), backwards: bool = False):
        self.reference = ref
        p = q_to_p(np.array(ref.q))
        n = len(p) - 1
        if n < 4:
            raise ValueError(f"{ref.source}: a cycle needs at least 5 frames")
        self.period = n / ref.fps
        # heading: rotate so that the cycle's displacement is along +x (backwards: along -x)
        disp = p[-1, :2] - p[0, :2]
        heading = float(np.arctan2(disp[1], disp[0]))
        if backwards:
            heading += np.pi
        c, s = np.cos(-heading), np.sin(-heading)
        xy = (p[:, :2] - p[0, :2]) @ np.array([[c, -s], [s, c]]).T
        p[:, :2] = xy
        p[:, 3] -= heading
        p[:, 3] -= 2 * np.pi * np.round(np.mean(p[:, 3]) / (2 * np.pi))  # facing near yaw 0, not 2 pi off
        # seam: everything but x is made periodic (the mismatch spread over the cycle)
        s_lin = np.arange(n + 1) / n
        mismatch = p[0] - p[-1]
        mismatch[0] = 0.0
        p = p + s_lin[:, None] * mismatch[None]
        self.stride = float(p[-1, 0] - p[0, 0])
        """forward displacement per cycle [m] (negative backwards)"""
        self.backwards = backwards
        self.speed = self.stride / self.period
        self.heading = heading
        self._p = p[:-1]  # one period, n frames
        self.n = n
        self.fps = ref.fps
        # touchdowns per foot (frame where a contact run begins, cyclically)
        self.touchdowns = {}
        cb = list(ref.contact_bodies)
        for f in feet:
            if f not in cb:
                continue
            c = np.array(ref.contacts[:-1, cb.index(f)], dtype=bool)
            starts = [k for k in range(n) if c[k] and not c[k - 1]]
            self.touchdowns[f] = np.array(starts, dtype=float) / ref.fps
        self.feet = feet

    def p(self, t) -> np.ndarray:
        """OCP coordinates at times ``t`` (any reals) [s], shape (len(t), nv); linear
        interpolation between frames (angles are continuous, yaw unwrapped)"""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = t * self.fps
        cyc = np.floor(x / self.n)
        x = x - cyc * self.n
        k = np.floor(x).astype(int) % self.n
        s = (x - np.floor(x))[:, None]
        k1 = (k + 1) % self.n
        p0 = self._p[k]
        p1 = self._p[k1] + np.where(k1[:, None] == 0, self._wrap(), 0.0)
        out = p0 * (1 - s) + p1 * s
        out[:, 0] += cyc * self.stride
        return out

    def _wrap(self) -> np.ndarray:
        w = np.zeros(self._p.shape[1])
        w[0] = self.stride
        return w

    def foot_switch_period(self) -> float | None:
        """mean time between a touchdown of one foot and the next touchdown of the other [s]"""
        if len(self.touchdowns) < 2:
            return None
        events = sorted((float(t), f) for f, ts in self.touchdowns.items() for t in ts)
        if len(events) < 2:
            return None
        gaps = []
        for i in range(len(events)):
            t0, f0 = events[i]
            t1, f1 = events[(i + 1) % len(events)]
            if f1 != f0:
                gaps.append((t1 - t0) % self.period)
        return float(np.mean(gaps)) if gaps else None

    def touchdown(self, foot: str) -> float:
        ts = self.touchdowns.get(foot)
        if ts is None or len(ts) == 0:
            raise ValueError(f"{self.reference.source}: no touchdown of {foot} in the clip's contacts")
        return float(ts[0])
