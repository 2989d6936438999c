"""Plots of a run: learning curves (pose error vs environment steps and wall time, both methods
in one figure when both ran), per-joint error over the clip, and the preview picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..character import Articulation

COLORS = {"gradient": "tab:blue", "ppo": "tab:red"}
LEVELS = ((0.15, "0.15 m (DiffMimic: high quality)"), (0.03, "0.03 m"))


def _save(fig, path) -> Path:
    import matplotlib.pyplot as plt

    from ..rundir import atomic_savefig

    path = Path(path)
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curves(histories: dict[str, list[dict]], path, title: str = "") -> Path:
    """one colour per method: the validation's pose error (markers: filled where every start
    walked, hollow where one fell) and the training worlds' (thin line) against environment
    steps (left) and wall time (right); the validation's starts without a fall (middle)"""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    for method, hist in histories.items():
        c = COLORS.get(method, None)
        for ax, xkey, scale in ((axes[0], "time/env_steps", 1.0), (axes[2], "time/wall_seconds", 1 / 60.0)):
            tr = [(m[xkey] * scale, m["train/pose_error_m"]) for m in hist if "train/pose_error_m" in m]
            if tr:
                x, y = zip(*tr)
                ax.plot(x, y, color=c, alpha=0.35, linewidth=0.8, label=f"{method}: training worlds")
            ev = [(m[xkey] * scale, m["val/pose_error_m"], m.get("val/starts_without_fall", 0.0) >= 1.0)
                  for m in hist if "val/pose_error_m" in m]
            if ev:
                x, y, ok = zip(*ev)
                ax.plot(x, y, "-", color=c, linewidth=0.8)
                xs = np.array(x)
                ys = np.array(y)
                ok = np.array(ok)
                ax.plot(xs[ok], ys[ok], "o", color=c, markersize=3.5, label=f"{method}: validation, all walk")
                ax.plot(xs[~ok], ys[~ok], "o", markerfacecolor="none", color=c, markersize=3.5,
                        label=f"{method}: validation, a start fell")
        sv = [(m["time/env_steps"], m["val/starts_without_fall"]) for m in hist if "val/starts_without_fall" in m]
        if sv:
            x, y = zip(*sv)
            axes[1].plot(x, np.array(y) * 100, "o-", color=c, markersize=3, linewidth=0.8, label=method)
    for ax, xl in ((axes[0], "environment steps (decisions of one world)"), (axes[2], "wall time [min]")):
        for lvl, lab in LEVELS:
            ax.axhline(lvl, color="0.5", linestyle="--" if lvl > 0.1 else ":", linewidth=0.8)
            ax.text(ax.get_xlim()[0], lvl, " " + lab, fontsize=7, va="bottom", color="0.4")
        ax.set_xlabel(xl)
        ax.set_ylabel("pose error [m]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_xscale("log")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[1].set_xscale("log")
    axes[1].set_ylim(-5, 105)
    axes[1].set_xlabel("environment steps")
    axes[1].set_ylabel("validation starts without a fall [%]")
    axes[1].grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def per_joint_error(art: Articulation, by_phase: np.ndarray, path, title: str = "") -> Path:
    """left: error of every body over the clip's phase (heat map); right: its mean per body"""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.28 * art.body_count + 2), gridspec_kw={"width_ratios": [3, 1]})
    data = np.asarray(by_phase).T * 100.0  # (nb, bins) in cm
    im = axes[0].imshow(data, aspect="auto", cmap="magma_r", extent=(0, 1, art.body_count - 0.5, -0.5),
                        interpolation="nearest")
    axes[0].set_yticks(range(art.body_count), art.body_names, fontsize=8)
    axes[0].set_xlabel("phase of the clip")
    fig.colorbar(im, ax=axes[0], label="root-relative position error [cm]")
    mean = np.nanmean(data, axis=1)
    axes[1].barh(range(art.body_count), mean, color="tab:blue")
    axes[1].set_yticks(range(art.body_count), [])
    axes[1].invert_yaxis()
    axes[1].set_xlabel("mean [cm]")
    axes[1].grid(alpha=0.3, axis="x")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def preview(art: Articulation, q_sim: np.ndarray, q_ref: np.ndarray, path, *, frames: int = 6, hz: float = 75.0,
            seconds: float | None = None, offset: tuple[float, float, float] = (-0.75, 0.0, 0.0)) -> Path:
    """``frames`` poses of the simulated character (orange) beside the reference (grey, moved
    by ``offset`` [m]: behind it along the walk, which is beside it in the picture's view),
    spread over the first ``seconds``"""
    from ..render import render_frames

    n = len(q_sim) if seconds is None else min(len(q_sim), int(seconds * hz) + 1)
    picks = np.linspace(0, n - 1, frames).round().astype(int)
    ref = np.array(q_ref[picks], dtype=float)
    ref[:, :3] += np.asarray(offset)
    return render_frames(art, q_sim[picks], path, reference=ref, titles=[f"t = {i / hz:.2f} s" for i in picks],
                         labels=("simulated", f"reference (drawn {float(np.linalg.norm(offset)):.2f} m beside)"))
