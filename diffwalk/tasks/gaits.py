"""A gait library: cycles of motion in their own heading frame, for a commanded reference.

A :class:`Gait` is one cycle of a motion at the physics rate with the root expressed relative
to the cycle's mean path: per frame the root's sway from the straight path (2), its height,
its orientation relative to the cycle's mean heading, the hinge angles; and the cycle's
velocity in that heading frame (``velocity``: forward x, left y). A walk clip gives a forward
gait; the same cycle played backwards in time gives a backward one (``reverse``); a trajectory-
optimised reference (``diffwalk trajopt``'s ``reference.npz``) gives a gait in whatever
direction it moves; a single pose gives the standing "gait" (velocity 0).

The frames of a reversed gait are aligned with the forward one's (frame i of the reverse is
frame N - i of the forward), so that blending the two at one phase blends the same stance
events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from ..learn.playback import Playback, _yaw


@dataclass
class Gait:
    """One cycle in its own heading frame (see the module docstring)."""

    name: str
    sway: np.ndarray
    """(N, 2) root position relative to the mean path, in the gait's heading frame [m]"""
    height: np.ndarray
    """(N,) root height [m]"""
    quat: np.ndarray
    """(N, 4) root orientation relative to the mean heading (x, y, z, w), sign-continuous"""
    hinges: np.ndarray
    """(N, nh) hinge angles [rad]"""
    velocity: np.ndarray
    """(2,) mean root velocity in the heading frame [m/s] (x forward, y left)"""
    period: float
    """[s]; 0 for a single pose"""
    source: str = ""

    @property
    def frames(self) -> int:
        return int(len(self.height))

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))

    @property
    def direction_deg(self) -> float | None:
        """direction of travel in the heading frame [deg] (0 forward, 90 left); None standing"""
        if self.speed < 1e-6:
            return None
        return math.degrees(math.atan2(self.velocity[1], self.velocity[0]))

    def reverse(self, name: str) -> "Gait":
        """the cycle played backwards in time (frame i <- frame -i), moving the opposite way"""
        idx = (-np.arange(self.frames)) % self.frames
        q = self.quat[idx].copy()
        for t in range(1, len(q)):
            if np.dot(q[t], q[t - 1]) < 0:
                q[t] *= -1
        return Gait(name, self.sway[idx].copy(), self.height[idx].copy(), q, self.hinges[idx].copy(),
                    -self.velocity, self.period, source=f"{self.source} (reversed)")


def gait_from_playback(pb: Playback, name: str = "forward") -> Gait:
    """A looped playback's cycle in its mean heading frame"""
    q = pb.q.double().numpy()
    N = len(q)
    yaw = _yaw(q[:, 3:7])
    mean = math.atan2(float(np.sin(yaw).mean()), float(np.cos(yaw).mean()))
    c, s = math.cos(-mean), math.sin(-mean)
    R = np.array([[c, -s], [s, c]])
    disp = pb.displacement.double().numpy()[:2]
    path = q[0, :2][None] + np.arange(N)[:, None] / N * disp[None]
    sway = (q[:, :2] - path) @ R.T
    sway -= sway.mean(0, keepdims=True)
    rel = Rotation.from_euler("z", -mean) * Rotation.from_quat(q[:, 3:7])
    quat = rel.as_quat()
    for t in range(1, N):
        if np.dot(quat[t], quat[t - 1]) < 0:
            quat[t] *= -1
    vel = R @ disp / pb.period
    return Gait(name, sway, q[:, 2].copy(), quat, q[:, 7:].copy(), vel, pb.period, source=pb.source)


def standing_gait(q: np.ndarray, name: str = "stand") -> Gait:
    """A single pose (generalized coordinates (nq,)) as the standing gait, facing +x"""
    q = np.asarray(q, dtype=float)
    yaw = float(_yaw(q[None, 3:7])[0])
    rel = (Rotation.from_euler("z", -yaw) * Rotation.from_quat(q[3:7])).as_quat()
    return Gait(name, np.zeros((1, 2)), q[2:3].copy(), rel[None], q[None, 7:].copy(), np.zeros(2), 0.0,
                source="standing pose")


GROUP_DEG = 20.0
"""moving gaits whose directions differ by at most this [deg] are one group (blended by speed)"""


def align_phase(g: Gait, ref: Gait, samples: int = 64) -> Gait:
    """``g`` with its frames shifted circularly so that its hinge angles over the cycle best
    match ``ref``'s at the same phase (two clips of one gait start their cycles anywhere; blended
    at one phase they must be at the same point of the stride)"""
    if g.frames < 2 or ref.frames < 2:
        return g
    ph = np.arange(samples) / samples

    def res(x):
        n = len(x)
        src = np.arange(n + 1) / n
        xx = np.concatenate([x, x[:1]], 0)
        return np.stack([np.interp(ph, src, xx[:, j]) for j in range(x.shape[1])], 1)

    a, b = res(g.hinges), res(ref.hinges)
    err = [float(((np.roll(a, -k, 0) - b) ** 2).sum()) for k in range(samples)]
    k = int(np.argmin(err))
    shift = int(round(k / samples * g.frames)) % g.frames
    if shift == 0:
        return g
    r = lambda x: np.roll(x, -shift, 0)  # noqa: E731
    q = r(g.quat)
    for t in range(1, len(q)):
        if np.dot(q[t], q[t - 1]) < 0:
            q[t] *= -1
    return Gait(g.name, r(g.sway), r(g.height), q, r(g.hinges), g.velocity.copy(), g.period, source=g.source)


class GaitTables:
    """The library's gaits as torch tables, sampled by phase and blended by weight."""

    def __init__(self, gaits: list[Gait], dtype=torch.float32):
        if not gaits:
            raise ValueError("a gait library needs at least one gait")
        self.gaits = list(gaits)
        self.names = [g.name for g in gaits]
        self.dtype = dtype
        t = lambda x: torch.as_tensor(np.asarray(x), dtype=dtype)  # noqa: E731
        self.sway = [t(g.sway) for g in gaits]
        self.height = [t(g.height) for g in gaits]
        self.quat = [t(g.quat) for g in gaits]
        self.hinges = [t(g.hinges) for g in gaits]
        self.velocity = t(np.stack([g.velocity for g in gaits]))  # (G, 2)
        self.period = t([g.period for g in gaits])
        self.moving = torch.tensor([g.speed > 1e-6 for g in gaits])
        self.direction = t([math.atan2(g.velocity[1], g.velocity[0]) if g.speed > 1e-6 else 0.0 for g in gaits])
        self.speed = torch.linalg.vector_norm(self.velocity, dim=-1)
        # moving gaits in (about) one direction form a group, blended by speed
        self.groups: list[list[int]] = []
        for i in range(len(gaits)):
            if not bool(self.moving[i]):
                continue
            for grp in self.groups:
                if abs(float(_wrap(self.direction[i] - self.direction[grp[0]]))) <= math.radians(GROUP_DEG):
                    grp.append(i)
                    break
            else:
                self.groups.append([i])
        for grp in self.groups:
            grp.sort(key=lambda i: float(self.speed[i]))
        self.group_direction = t([float(self.direction[g[0]]) for g in self.groups]) if self.groups else t([])
        # every gait's frames in one table each (gait g's frames start at row offset[g]): one gather
        # samples all gaits at once
        self._frames = torch.tensor([len(h) for h in self.height], dtype=torch.long)
        self._offset = torch.cumsum(self._frames, 0) - self._frames
        self._flat = {"sway": torch.cat(self.sway), "height": torch.cat(self.height)[:, None],
                      "quat": torch.cat(self.quat), "hinges": torch.cat(self.hinges)}
        self._rate_speed = torch.where(self.moving, self.speed, torch.ones_like(self.speed))
        self._rate_period = torch.where(self.moving, self.period, torch.ones_like(self.period))

    @property
    def count(self) -> int:
        return len(self.gaits)

    def index(self, name: str) -> int | None:
        return self.names.index(name) if name in self.names else None

    def sample(self, phase: torch.Tensor, weights: torch.Tensor) -> dict:
        """the blended pose at ``phase`` (W,) in [0, 1) with ``weights`` (W, G) summing to 1:
        sway (W, 2), height (W,), quat (W, 4), hinges (W, nh) in the heading frame. Every gait is
        interpolated between its two frames either side of the phase; the root orientations are
        blended in the hemisphere of the most weighted gait's and normalised"""
        N = self._frames.to(self.dtype)
        x = phase.to(self.dtype)[:, None] * N[None, :]  # (W, G)
        fl = torch.floor(x)
        i0 = fl.long() % self._frames[None, :]
        i1 = (i0 + 1) % self._frames[None, :]
        a0, a1 = self._offset[None, :] + i0, self._offset[None, :] + i1
        f = (x - fl)[..., None]  # (W, G, 1)
        w = weights.to(self.dtype)[..., None]
        T = self._flat

        def blend(name):  # (W, dims): the weighted sum of each gait's interpolated frames
            return (w * (T[name][a0] * (1 - f) + T[name][a1] * f)).sum(1)

        qa, qb = T["quat"][a0], T["quat"][a1]
        qb = torch.where((qa * qb).sum(-1, keepdim=True) < 0, -qb, qb)
        qg = qa * (1 - f) + qb * f  # (W, G, 4)
        ref_q = qg.gather(1, weights.argmax(1)[:, None, None].expand(-1, 1, 4))
        qg = torch.where((qg * ref_q).sum(-1, keepdim=True) < 0, -qg, qg)
        quat = (w * qg).sum(1)
        quat = quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True).clamp_min(1e-9)
        return {"sway": blend("sway"), "height": blend("height")[:, 0], "quat": quat, "hinges": blend("hinges")}

    def weights_for(self, v_local: torch.Tensor, stand: torch.Tensor, max_angle_deg: float = 60.0,
                    speed_blend: str = "blend") -> torch.Tensor:
        """target blend weights (W, G) for a commanded velocity in the heading frame (W, 2) and a
        stand flag (W,): the standing gait when standing or slower than 0.05 m/s; else the groups
        of moving gaits (gaits within 20 deg of one direction) either side of the commanded
        direction, interpolated in angle, and within a group the two gaits either side of the
        commanded speed, interpolated in speed (clamped at the group's slowest and fastest); a
        direction with no group within ``max_angle_deg`` takes the standing gait (or the nearest
        group when the library has no standing gait). ``speed_blend`` ``nearest``: within a group
        only the gait nearest in speed (by ratio), its cadence scaled to the speed -- two gaits
        blended at one phase slide their stance feet where their strides differ"""
        W = v_local.shape[0]
        G = self.count
        v_local = v_local.to(self.dtype)
        out = torch.zeros(W, G, dtype=self.dtype)
        stand_i = next((i for i in range(G) if not bool(self.moving[i])), None)
        speed = torch.linalg.vector_norm(v_local, dim=-1)
        ang = torch.atan2(v_local[:, 1], v_local[:, 0])
        if self.groups:
            d = _wrap(self.group_direction[None, :] - ang[:, None])  # (W, J) signed
            big = torch.full_like(d, 1e9)
            pos = torch.where(d >= 0, d, big)
            neg = torch.where(d < 0, -d, big)
            ip, dp = pos.argmin(1), pos.min(1).values
            ineg, dn = neg.argmin(1), neg.min(1).values
            lim = math.radians(max_angle_deg)
            okp, okn = dp <= lim, dn <= lim
            both = okp & okn
            wp_ = torch.where(both, dn / (dp + dn).clamp_min(1e-9), okp.to(self.dtype))
            wn_ = torch.where(both, 1.0 - wp_, (okn & ~okp).to(self.dtype))
            none = ~(okp | okn)
            if stand_i is None:  # the nearest group takes it all
                near_pos = dp <= dn
                wp_ = torch.where(none & near_pos, torch.ones_like(wp_), wp_)
                wn_ = torch.where(none & ~near_pos, torch.ones_like(wn_), wn_)
            for j, grp in enumerate(self.groups):
                wg = torch.where(ip == j, wp_, torch.zeros_like(wp_)) + torch.where(ineg == j, wn_, torch.zeros_like(wn_))
                if len(grp) == 1:
                    out[:, grp[0]] += wg
                    continue
                sp = self.speed[grp]
                gi = torch.tensor(grp)
                if speed_blend == "nearest":
                    near = torch.log(speed.clamp_min(1e-6)[:, None] / sp[None, :]).abs().argmin(1)
                    out.scatter_add_(1, gi[near][:, None], wg[:, None])
                    continue
                hi = torch.searchsorted(sp.contiguous(), speed.contiguous()).clamp(1, len(grp) - 1)
                lo = hi - 1
                f = ((speed - sp[lo]) / (sp[hi] - sp[lo]).clamp_min(1e-9)).clamp(0.0, 1.0)
                out.scatter_add_(1, gi[lo][:, None], (wg * (1 - f))[:, None])
                out.scatter_add_(1, gi[hi][:, None], (wg * f)[:, None])
        still = stand | (speed < 0.05) | (out.sum(1) <= 0)  # no moving gait at all: the standing one
        if stand_i is not None:
            out[still] = 0.0
            out[still, stand_i] = 1.0
        elif not self.groups:
            out[:] = 1.0 / G
        return out

    def phase_rate(self, weights: torch.Tensor, speed: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
        """cycles per second (W,) of the blend: each moving gait at ``speed / its speed``
        (clamped to [lo, hi]) of its own rate; the standing gait adds nothing"""
        s = (speed.to(self.dtype)[:, None] / self._rate_speed[None, :]).clamp(lo, hi)
        rate = weights.to(self.dtype) * s / self._rate_period[None, :]
        return torch.where(self.moving[None, :], rate, torch.zeros_like(rate)).sum(1)


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))
