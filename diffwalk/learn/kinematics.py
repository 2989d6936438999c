"""Forward kinematics with velocities in torch, batched over the bodies of one tree depth.

The same quantities as :class:`diffwalk.sim.torch_bridge.TorchKinematics` (body frame origins
and orientations, centre-of-mass positions and velocities, angular velocities, world frame),
and the same arithmetic, but every body at the same depth of the tree is processed at once:
the walker's 16 bodies and 26 hinges take 5 depth levels and 10 hinge slots instead of 15
bodies and 26 hinges one after the other, which matters because the tensors are small (one
to a few hundred worlds) and torch's per-operation overhead dominates. A body with fewer
hinges than its level's slots gets identity slots (angle and rate 0).
"""

from __future__ import annotations

import numpy as np
import torch

from ..character import Articulation


from ..sim.torch_bridge import _quat_mul  # noqa: E402
from ..sim.torch_bridge import quat_rotate as _rotate  # noqa: E402


class LevelKinematics:
    """World body frames and velocities for batched (q, qd); see the module docstring."""

    def __init__(self, art: Articulation, dtype=torch.float32):
        self.art = art
        self.dtype = dtype
        nb = art.body_count
        parent = np.array(art.body_parent)
        depth = np.zeros(nb, int)
        for b in range(1, nb):
            depth[b] = depth[parent[b]] + 1
        t = lambda x: torch.tensor(np.array(x, dtype=float), dtype=dtype)  # noqa: E731
        self.levels = []
        col = {0: 0}  # body -> column in the running concatenation
        n = 1
        for d in range(1, depth.max() + 1):
            bodies = [b for b in range(nb) if depth[b] == d]
            slots = max(int(art.body_dof_count[b]) for b in bodies)
            dof = np.zeros((len(bodies), slots), int)
            mask = np.zeros((len(bodies), slots), bool)
            axis = np.zeros((len(bodies), slots, 3))
            axis[..., 0] = 1.0
            anchor = np.zeros((len(bodies), slots, 3))
            for i, b in enumerate(bodies):
                s, c = int(art.body_dof_start[b]), int(art.body_dof_count[b])
                for h in range(c):
                    dof[i, h], mask[i, h] = s + h, True
                    axis[i, h] = art.dof_axis[s + h]
                    anchor[i, h] = art.dof_anchor[s + h]
            self.levels.append({
                "bodies": bodies,
                "parent_col": torch.as_tensor([col[int(parent[b])] for b in bodies], dtype=torch.long),
                "body_pos": t(art.body_pos[bodies]), "body_quat": t(art.body_quat[bodies]),
                "slots": slots, "dof": torch.as_tensor(dof, dtype=torch.long), "mask": t(mask),
                "axis": t(axis), "anchor": t(anchor),
            })
            for i, b in enumerate(bodies):
                col[b] = n + i
            n += len(bodies)
        self.perm = torch.as_tensor([col[b] for b in range(nb)], dtype=torch.long)
        self.body_com = t(art.body_com)

    def __call__(self, q: torch.Tensor, qd: torch.Tensor | None = None) -> dict:
        W = q.shape[0]
        pos = q[:, None, 0:3]
        rot = (q[:, 3:7] / q[:, 3:7].norm(dim=-1, keepdim=True))[:, None]
        if qd is not None:
            ang = _rotate(rot, qd[:, None, 3:6])
            lin = qd[:, None, 0:3]
        for L in self.levels:
            pc = L["parent_col"]
            pr, pp = rot[:, pc], pos[:, pc]
            n = len(L["bodies"])
            r = _quat_mul(pr, L["body_quat"].expand(W, n, 4))
            x = pp + _rotate(pr, L["body_pos"].expand(W, n, 3))
            if qd is not None:
                w = ang[:, pc]
                v = lin[:, pc] + torch.cross(w, x - pp, dim=-1)
            for h in range(L["slots"]):
                d = L["dof"][:, h]
                m = L["mask"][:, h]
                a_loc = L["axis"][:, h].expand(W, n, 3)
                an_loc = L["anchor"][:, h].expand(W, n, 3)
                angle = q[:, d + 1] * m
                half = 0.5 * angle[..., None]
                anc = x + _rotate(r, an_loc)
                rq = torch.cat([a_loc * torch.sin(half), torch.cos(half)], -1)
                if qd is not None:
                    ax = _rotate(r, a_loc)
                r = _quat_mul(r, rq)
                x_new = anc - _rotate(r, an_loc)
                if qd is not None:
                    v_anc = v + torch.cross(w, anc - x, dim=-1)
                    w = w + ax * (qd[:, d] * m)[..., None]
                    v = v_anc + torch.cross(w, x_new - anc, dim=-1)
                x = x_new
            pos = torch.cat([pos, x], 1)
            rot = torch.cat([rot, r], 1)
            if qd is not None:
                ang = torch.cat([ang, w], 1)
                lin = torch.cat([lin, v], 1)
        p = self.perm
        out = {"body_pos": pos[:, p], "body_quat": rot[:, p]}
        out["com_pos"] = out["body_pos"] + _rotate(out["body_quat"], self.body_com.expand(W, -1, 3))
        if qd is not None:
            wv = ang[:, p]
            out["body_angvel"] = wv
            out["com_vel"] = lin[:, p] + torch.cross(wv, out["com_pos"] - out["body_pos"], dim=-1)
        return out
