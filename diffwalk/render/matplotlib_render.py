"""A simple renderer: the character's shapes drawn with matplotlib (headless, Agg)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..character import Articulation, forward_kinematics
from ..rundir import atomic_savefig
from ..character.articulation import GEOM_BOX, GEOM_CAPSULE, GEOM_SPHERE, quat_to_matrix


def _geom_lines(art: Articulation, pos, rot):
    """line segments (n, 2, 3) and their widths approximating the character's shapes"""
    segs, widths, balls = [], [], []
    for g in range(art.geom_count):
        b = int(art.geom_body[g])
        R = rot[b] @ quat_to_matrix(art.geom_quat[g])
        c = pos[b] + rot[b] @ art.geom_pos[g]
        size = art.geom_size[g]
        t = int(art.geom_type[g])
        if t == GEOM_CAPSULE:
            a = R @ np.array([0, 0, size[1]])
            segs.append((c - a, c + a))
            widths.append(size[0])
        elif t == GEOM_SPHERE:
            balls.append((c, size[0]))
        elif t == GEOM_BOX:
            h = size
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            w = c + corners @ R.T
            for i in range(8):
                for j in range(i + 1, 8):
                    if np.count_nonzero(corners[i] != corners[j]) == 1:
                        segs.append((w[i], w[j]))
                        widths.append(0.01)
    return segs, widths, balls


def render_frames(art: Articulation, qs: np.ndarray, path: str | os.PathLike, *, titles=None,
                  reference: np.ndarray | None = None, size: float = 3.0,
                  labels: tuple[str, str] = ("simulated", "reference")) -> Path:
    """Draw frames side by side (a filmstrip) to a PNG; optional reference poses in grey, then
    with a legend naming the two (``labels``: the character's, the reference's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    qs = np.atleast_2d(qs)
    n = len(qs)
    fig = plt.figure(figsize=(size * n, size * 1.2))
    pt_per_m = size * 72 * 0.75 / 2.0  # the axes span about 2 m
    for i, q in enumerate(qs):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        poses = [(q, "tab:orange")]
        if reference is not None:
            poses.insert(0, (np.atleast_2d(reference)[i], "0.6"))
        for qq, color in poses:
            pos, rot = forward_kinematics(art, qq)
            segs, widths, balls = _geom_lines(art, pos, rot)
            for (a, b), w in zip(segs, widths):
                ax.plot(*zip(a, b), color=color, linewidth=max(1.0, 2 * w * pt_per_m), solid_capstyle="round",
                        alpha=0.9)
            for c, r in balls:
                ax.scatter(*c, s=(2 * r * pt_per_m) ** 2, color=color, alpha=0.9, depthshade=False)
        root = q[:3]
        ax.set_xlim(root[0] - 1, root[0] + 1)
        ax.set_ylim(root[1] - 1, root[1] + 1)
        ax.set_zlim(0, 2)
        xx, yy = np.meshgrid(np.linspace(root[0] - 1, root[0] + 1, 5), np.linspace(root[1] - 1, root[1] + 1, 5))
        ax.plot_wireframe(xx, yy, np.zeros_like(xx), color="0.8", linewidth=0.5)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=10, azim=-75)
        ax.set_axis_off()
        if titles is not None:
            ax.set_title(titles[i], fontsize=9)
    if reference is not None:
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], color="tab:orange", linewidth=4), Line2D([], [], color="0.6", linewidth=4)]
        fig.legend(handles, list(labels), loc="lower center", ncol=2, fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.06 if reference is not None else 0, 1, 1))
    path = Path(path)
    atomic_savefig(fig, path, dpi=80)
    plt.close(fig)
    return path
