"""SPEC's observation adapted to imitation, batched and differentiable in torch.

Everything is expressed in the character's *heading frame*: a yaw-only frame at the root whose
x axis is the root's forward (x) axis flattened onto the ground (SPEC's "orientation frame";
for imitation the reference takes the place of the walk target). Per world, in this order:

====================================  ==================  ==================================
group                                 size                what
====================================  ==================  ==================================
root                                  13                  height [m]; root orientation in the
                                                          heading frame (first two columns of
                                                          its matrix, 6); root linear velocity
                                                          [m/s] and angular velocity [rad/s]
                                                          in the heading frame (3 + 3)
per body part (SPEC)                  10 * nb             ground contact (0/1), centre-of-mass
                                                          velocity (3), angular velocity (3),
                                                          position relative to the root (3)
per driven joint (SPEC)               5 * nj              local rotation (quaternion, w >= 0)
                                                          and current strength (0..1)
phase                                 2                   sin, cos of 2 pi phase of the clip (a whole clip: pi phase)
reference's next pose                 3 (nb - 1) + 10     the reference at the end of the
                                      + nh + 2            decision: body positions relative to
                                                          its root (3 per non-root body), its
                                                          root height, orientation (6) and
                                                          velocity (3) in *this* character's
                                                          heading frame, its hinge angles
                                                          (nh), its root's horizontal offset
                                                          from this root (2, clipped)
====================================  ==================  ==================================

(nb bodies, nj driven joints, nh hinge axes; the walker: 13 + 160 + 65 + 2 + 45 + 10 + 26 + 2
= 323.) The SPEC's goal terms (goal velocity, target direction and position) have no meaning
when imitating and are replaced by the reference terms.

On a terrain (``Observer(..., terrain=)``) heights count from the ground: the root heights
(this character's and the reference's) above the mean ground height within 25 cm of the root
(``ground_under``), a part's contact against the ground under its contact points. With
``scan=True`` the observation ends with the ground's shape around the character (``terrain_scan``,
15 + nb values): the ground height at the points ``SCAN_POINTS`` of the heading frame (from 0.3 m
behind to 0.9 m ahead of the root, 0.15 m to either side) and under each body part, each minus
the ground under the root -- so that a policy sees a step before its foot meets it.
"""

from __future__ import annotations

import numpy as np
import torch

from ..character import Articulation
from ..rewards.quat import heading_frame, quat_conj, quat_mul, quat_rotate, rotate_z_inv
from ..sim.model import contact_points
from ..sim.kinematics_op import WarpKinematics


def observation_size(art: Articulation) -> int:
    nb, nj, nh = art.body_count, art.joint_count, art.hinge_count
    return 13 + 10 * nb + 5 * nj + 2 + 3 * (nb - 1) + 10 + nh + 2


def observation_groups(art: Articulation, scan: bool = False) -> list[tuple[str, int]]:
    """(name, size) of the observation's groups, in order (``scan``: with the terrain scan)"""
    nb, nj, nh = art.body_count, art.joint_count, art.hinge_count
    return [("root", 13), ("contact", nb), ("body_vel", 3 * nb), ("body_angvel", 3 * nb), ("body_pos", 3 * nb),
            ("joint_rot", 4 * nj), ("strength", nj), ("phase", 2), ("ref_body_pos", 3 * (nb - 1)),
            ("ref_root", 10), ("ref_hinges", nh), ("ref_root_offset", 2)] + (
        [("terrain_scan", scan_size(art))] if scan else [])


SCAN_POINTS = tuple((x, y) for x in (-0.3, 0.0, 0.3, 0.6, 0.9) for y in (-0.15, 0.0, 0.15))
"""(x, y) [m] in the heading frame where the terrain scan samples the ground"""


def scan_size(art: Articulation) -> int:
    """the terrain scan's size: the points ahead and beside, and one per body part"""
    return len(SCAN_POINTS) + art.body_count


FORWARD = (1.0, 0.0, 0.0)
"""the root's forward axis in its body frame"""


class Observer:
    """Kinematics, contacts and observations of one character (see the module docstring)."""

    def __init__(self, art: Articulation, dtype=torch.float32, contact_height_m: float = 0.01,
                 contact_allowed: tuple[str, ...] | None = None, root_offset_clip_m: float = 0.5,
                 terrain=None, scan: bool = True):
        """``contact_allowed``: name fragments of the parts that may touch the ground (None: the
        character's fall-contact flags, else feet, shins and toes); ``root_offset_clip_m`` 0:
        the offset to the reference's root is observed as zero; ``terrain``: a
        ``diffwalk.sim.terrain.TerrainSet`` (None: the plane z = 0), each world on the one
        ``terrain_index`` names; ``scan``: on a terrain, observe the ground around the character
        (the ``terrain_scan`` group)"""
        self.art = art
        self.dtype = dtype
        self.kin = WarpKinematics(art, dtype=dtype)
        cb, cl, cr = contact_points(art)
        self.cp_body = torch.as_tensor(cb, dtype=torch.long)
        self.cp_local = torch.tensor(cl, dtype=dtype)
        self.cp_radius = torch.tensor(cr, dtype=dtype)
        self.contact_height_m = contact_height_m
        self.parent = torch.as_tensor(np.array(art.body_parent), dtype=torch.long)
        self.joint_body = torch.as_tensor(np.array(art.joint_body), dtype=torch.long)
        if contact_allowed is None:
            self.allowed = torch.as_tensor(~art.fall_contact_mask())
        else:
            self.allowed = torch.tensor([any(f in n for f in contact_allowed) for n in art.body_names])
        self.mass = torch.tensor(np.asarray(art.body_mass), dtype=dtype)
        self.root_offset_clip_m = root_offset_clip_m
        self.terrain = terrain
        self.scan = bool(scan) and terrain is not None
        """the observation ends with the terrain scan"""
        self.size = observation_size(art) + (scan_size(art) if self.scan else 0)
        self.scan_points = torch.tensor(SCAN_POINTS, dtype=dtype)
        self.terrain_index: torch.Tensor | None = None
        """(W,) long: each world's terrain (set by the environment)"""

    # ------------------------------------------------------------------------------------
    def ground(self, x: torch.Tensor, y: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        """ground height [m] at points (x, y) of shape (W, ...), differentiable in x and y;
        ``index`` (W,): the worlds' terrains (default ``terrain_index``)"""
        if self.terrain is None:
            return torch.zeros_like(x)
        idx = self.terrain_index if index is None else index
        if idx is None or idx.shape[0] != x.shape[0]:
            raise ValueError(f"ground: {x.shape[0]} worlds, but terrain indices for "
                             f"{None if idx is None else idx.shape[0]}")
        return self.terrain.torch_height(idx.reshape((-1,) + (1,) * (x.dim() - 1)).expand(x.shape), x, y)

    def ground_under(self, xy: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        """(W,) the mean ground height at a root position xy (W, 2) and 4 points 25 cm from it (a
        smooth reference level over steps)"""
        if self.terrain is None:
            return torch.zeros_like(xy[:, 0])
        d = torch.tensor([[0.0, 0.0], [0.25, 0.0], [-0.25, 0.0], [0.0, 0.25], [0.0, -0.25]], dtype=xy.dtype)
        p = xy[:, None, :] + d[None]
        return self.ground(p[..., 0], p[..., 1], index).mean(1)

    # ------------------------------------------------------------------------------------
    def kinematics(self, q: torch.Tensor, qd: torch.Tensor) -> dict[str, torch.Tensor]:
        """body_pos, body_quat, com_pos, com_vel (per body), body_angvel, world frame"""
        return self.kin(q, qd)

    def lowest_point(self, k: dict[str, torch.Tensor], index: torch.Tensor | None = None) -> torch.Tensor:
        """height of each body's lowest contact point above the ground under it [m], (W, nb);
        +inf for bodies without any; ``index``: the worlds' terrains (see ``ground``)"""
        pos = k["body_pos"][:, self.cp_body]  # (W, ncp, 3)
        rot = k["body_quat"][:, self.cp_body]
        pts = pos + quat_rotate(rot, self.cp_local.expand_as(pos))
        z = pts[..., 2] - self.cp_radius
        if self.terrain is not None:
            z = z - self.ground(pts[..., 0], pts[..., 1], index)
        W, nb = pos.shape[0], self.art.body_count
        out = torch.full((W, nb), float("inf"), dtype=z.dtype)
        return out.scatter_reduce(1, self.cp_body.expand(W, -1), z, reduce="amin", include_self=True)

    def clip_contact_parts(self, q: torch.Tensor, height_m: float) -> list[str]:
        """the parts of states ``q`` (T, nq) (a reference, on flat ground) whose lowest point is
        below ``height_m`` in some state"""
        with torch.no_grad():
            k = self.kinematics(q.to(self.dtype), None)
            pos = k["body_pos"][:, self.cp_body]
            rot = k["body_quat"][:, self.cp_body]
            z = (pos + quat_rotate(rot, self.cp_local.expand_as(pos)))[..., 2] - self.cp_radius
            low = torch.full((self.art.body_count,), float("inf"), dtype=z.dtype)
            low = low.scatter_reduce(0, self.cp_body, z.min(0).values, reduce="amin", include_self=True)
        return [n for n, h in zip(self.art.body_names, low.tolist()) if h < height_m]

    def allow(self, names) -> list[str]:
        """let the parts ``names`` touch the ground too; returns those that were not allowed"""
        want = torch.tensor([n in set(names) for n in self.art.body_names])
        added = [n for n, new in zip(self.art.body_names, (want & ~self.allowed).tolist()) if new]
        self.allowed = self.allowed | want
        return added

    def contacts(self, k: dict[str, torch.Tensor], index: torch.Tensor | None = None) -> torch.Tensor:
        """(W, nb) 1.0 where the body touches the ground (no gradient)"""
        with torch.no_grad():
            return (self.lowest_point(k, index) < self.contact_height_m).to(self.dtype)

    def bad_contact(self, k: dict[str, torch.Tensor], index: torch.Tensor | None = None) -> torch.Tensor:
        """(W,) bool: a part that may not touch the ground does (SPEC's early termination)"""
        c = self.contacts(k, index) > 0
        return (c & ~self.allowed[None]).any(1)

    def terrain_scan(self, k: dict[str, torch.Tensor], c: torch.Tensor, s: torch.Tensor,
                     under: torch.Tensor | None = None) -> torch.Tensor:
        """(W, 15 + nb) the ground at the scan points (heading frame of cos/sin ``c, s``) and under
        each body part, relative to the ground under the root [m] (``under``: that, if known)"""
        root = k["body_pos"][:, 0]
        if under is None:
            under = self.ground_under(root[:, :2])
        px, py = self.scan_points[:, 0].to(root.dtype), self.scan_points[:, 1].to(root.dtype)
        x = root[:, 0:1] + c[:, None] * px[None] - s[:, None] * py[None]
        y = root[:, 1:2] + s[:, None] * px[None] + c[:, None] * py[None]
        bx, by = k["body_pos"][..., 0], k["body_pos"][..., 1]
        g = self.ground(torch.cat([x, bx], 1), torch.cat([y, by], 1))
        return g - under[:, None]

    # ------------------------------------------------------------------------------------
    def __call__(self, q: torch.Tensor, qd: torch.Tensor, strength: torch.Tensor, k: dict[str, torch.Tensor],
                 ref: dict[str, torch.Tensor], phase: torch.Tensor) -> torch.Tensor:
        """The observation (W, size). ``k``: this state's kinematics; ``ref``: the reference at the
        end of the decision (Playback.at); ``phase`` (W,) in [0, 1)."""
        W = q.shape[0]
        root_q = k["body_quat"][:, 0]
        c, s = heading_frame(root_q, FORWARD)
        root_pos = k["body_pos"][:, 0]

        def h(v):  # world vector -> heading frame
            return rotate_z_inv(c, s, v)

        def orient6(quat):
            ex = torch.tensor([1.0, 0.0, 0.0], dtype=quat.dtype).expand(quat.shape[:-1] + (3,))
            ey = torch.tensor([0.0, 1.0, 0.0], dtype=quat.dtype).expand(quat.shape[:-1] + (3,))
            return torch.cat([h(quat_rotate(quat, ex)), h(quat_rotate(quat, ey))], -1)

        root_vel = h(qd[:, 0:3])
        root_angvel = h(k["body_angvel"][:, 0])
        root_h = root_pos[:, 2:3]
        under = None
        if self.terrain is not None:
            under = self.ground_under(root_pos[:, :2])
            root_h = root_h - under[:, None]
        parts = [root_h, orient6(root_q), root_vel, root_angvel]
        parts.append(self.contacts(k))
        parts.append(h(k["com_vel"]).reshape(W, -1))
        parts.append(h(k["body_angvel"]).reshape(W, -1))
        parts.append(h(k["body_pos"] - root_pos[:, None]).reshape(W, -1))
        bq = k["body_quat"]
        jb = self.joint_body
        local = quat_mul(quat_conj(bq[:, self.parent[jb]]), bq[:, jb])
        local = torch.where(local[..., 3:4] < 0, -local, local)
        parts.append(local.reshape(W, -1))
        parts.append(strength)
        ang = 2 * np.pi * phase.to(q.dtype)
        parts.append(torch.stack([torch.sin(ang), torch.cos(ang)], -1))
        rpos = ref["body_pos"]
        parts.append(h(rpos[:, 1:] - rpos[:, :1]).reshape(W, -1))
        rq = ref["q"]
        parts.append(rq[:, 2:3] if self.terrain is None else rq[:, 2:3] - self.ground_under(rq[:, :2])[:, None])
        parts.append(orient6(ref["body_quat"][:, 0]))
        parts.append(h(ref["qd"][:, 0:3]))
        parts.append(rq[:, 7:])
        off = h(rpos[:, 0] - root_pos)[:, :2]
        lim = self.root_offset_clip_m
        if lim > 0:
            n = off.norm(dim=-1, keepdim=True)
            parts.append(off * torch.clamp(lim / (n + 1e-9), max=1.0))
        else:  # the root path is not tracked
            parts.append(torch.zeros_like(off))
        if self.scan:
            parts.append(self.terrain_scan(k, c, s, under))
        obs = torch.cat(parts, -1)
        assert obs.shape[1] == self.size, (obs.shape, self.size)
        return obs
