"""Simulated motion as a Clip on the character's own skeleton (for BVH, Blender, plots)."""

from __future__ import annotations

import numpy as np

from ..character import Articulation
from ..character.articulation import quat_from_axis_angle, quat_mul
from ..motion.clip import Clip


def clip_from_trajectory(art: Articulation, q: np.ndarray, fps: float, source: str = "diffwalk") -> Clip:
    """q: (frames, nq) generalized coordinates -> a Clip whose joints are the character's
    bodies (joint b's local rotation = its rest rotation times its hinge rotations)."""
    q = np.asarray(q, dtype=float)
    nf, nb = q.shape[0], art.body_count
    rot = np.zeros((nf, nb, 4))
    pos = np.tile(art.body_pos[None], (nf, 1, 1))
    rot[:, 0] = q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    pos[:, 0] = q[:, 0:3]
    for b in range(1, nb):
        for f in range(nf):
            r = art.body_quat[b]
            for d in range(art.body_dof_start[b], art.body_dof_start[b] + art.body_dof_count[b]):
                r = quat_mul(r, quat_from_axis_angle(art.dof_axis[d], q[f, d + 1]))
            rot[f, b] = r
    if np.any(art.dof_anchor[6:] != 0):
        raise ValueError(f"{art.name}: hinge anchors away from the body origin cannot be written as BVH rotations")
    return Clip(joint_names=art.body_names, parents=art.body_parent, offsets=art.body_pos, local_rot=rot,
                local_pos=pos, fps=fps, source=source)
