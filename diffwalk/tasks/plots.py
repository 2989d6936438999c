"""Plots of a steering run: learning curves of both methods, commanded against achieved
velocity and facing, the feet's ground contacts, mechanical power."""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLORS = {"gradient": "tab:orange", "ppo": "tab:blue"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    from ..rundir import atomic_savefig

    try:
        return atomic_savefig(fig, Path(path), dpi=110, bbox_inches="tight")
    finally:
        _plt().close(fig)


def learning_curves(histories: dict[str, list[dict]], path, title: str = "") -> Path:
    """validation velocity error and the share of schedules without a fall against environment
    steps, one colour per method (log steps: the methods need very different budgets)"""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    for method, h in histories.items():
        c = COLORS.get(method, None)
        v = [m for m in h if "val/score" in m]
        if v:
            s = [m["time/env_steps"] for m in v]
            ax[0].plot(s, [m.get("val/moving_velocity_error_m_s", np.nan) for m in v], "o-", color=c, ms=3,
                       label=method)
            ax[1].plot(s, [m.get("val/moving_facing_error_deg", np.nan) for m in v], "o-", color=c, ms=3,
                       label=method)
            ax[2].plot(s, [100 * m.get("val/schedules_without_fall", np.nan) for m in v], "o-", color=c, ms=3,
                       label=method)
    ax[0].axhline(0.2, color="grey", lw=0.8, ls="--", label="0.2 m/s")
    ax[0].axhline(0.1, color="grey", lw=0.8, ls=":", label="0.1 m/s")
    ax[0].set_ylabel("velocity error of moving segments [m/s]")
    ax[1].set_ylabel("facing error [deg]")
    ax[2].set_ylabel("validation schedules without a fall [%]")
    for a in ax:
        a.set_xlabel("environment steps")
        a.set_xscale("symlog", linthresh=1000)
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title or "validation during training")
    return _save(fig, path)


def command_tracking(trace: dict, worlds: list[int], path, title: str = "") -> Path:
    """per world: commanded and achieved speed along the command (stride-averaged), and facing"""
    plt = _plt()
    n = len(worlds)
    fig, ax = plt.subplots(2, n, figsize=(6 * n, 7), squeeze=False)
    t = trace["t"]
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    per_s = max(1, int(round(1.0 / dt)))
    for j, w in enumerate(worlds):
        xy = trace["xy"][:, w]
        v = np.full_like(xy, np.nan)
        v[per_s:] = (xy[per_s:] - xy[:-per_s]) / (per_s * dt)
        cv = trace["cmd_v"][:, w]
        a = ax[0, j]
        a.plot(t, cv[:, 0], color="k", lw=1, ls="--", label="commanded vx")
        a.plot(t, cv[:, 1], color="grey", lw=1, ls="--", label="commanded vy")
        a.plot(t, v[:, 0], color="tab:orange", label="achieved vx (1 s mean)")
        a.plot(t, v[:, 1], color="tab:red", label="achieved vy (1 s mean)")
        a.set_ylabel("world velocity [m/s]")
        a.set_title(f"schedule {w}")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
        b = ax[1, j]
        b.plot(t, trace["cmd_facing"][:, w], "k--", lw=1, label="commanded facing")
        b.plot(t, _unwrap_near(trace["yaw"][:, w], trace["cmd_facing"][:, w]), color="tab:orange", label="root yaw")
        if "head_yaw" in trace:
            b.plot(t, _unwrap_near(trace["head_yaw"][:, w], trace["cmd_facing"][:, w]), color="tab:green", lw=0.8,
                   label="head yaw (look)")
        fell = trace["fell"][:, w]
        if fell.any():
            for a_ in (a, b):
                a_.axvline(t[int(np.argmax(fell))], color="r", lw=1.5, label="fall")
        b.set_xlabel("time [s]")
        b.set_ylabel("[deg]")
        b.legend(fontsize=7)
        b.grid(alpha=0.3)
    fig.suptitle(title or "commands and what the character did")
    return _save(fig, path)


def _unwrap_near(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return ref + (a - ref + 180.0) % 360.0 - 180.0


def foot_contacts(trace: dict, world: int, path, title: str = "") -> Path:
    """the feet's ground contact over time (a gait diagram: alternating bars walk, synchronous
    ones gallop or hop), with the commanded speed"""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(12, 4), sharex=True, gridspec_kw={"height_ratios": [1, 1.2]})
    t = trace["t"]
    for i, (k, lab, c) in enumerate((("contact_l", "left foot", "tab:blue"), ("contact_r", "right foot", "tab:red"))):
        if k not in trace:
            continue
        on = trace[k][:, world].astype(bool)
        ax[0].fill_between(t, i + 0.1, i + 0.9, where=on, step="mid", color=c, label=lab)
    ax[0].set_yticks([0.5, 1.5])
    ax[0].set_yticklabels(["left", "right"])
    ax[0].set_title("ground contact of the feet")
    sp = np.linalg.norm(trace["cmd_v"][:, world], axis=-1)
    ax[1].plot(t, sp, "k--", label="commanded speed [m/s]")
    ax[1].plot(t, trace["stand"][:, world].astype(float), color="grey", lw=0.8, label="stand command")
    ax[1].set_xlabel("time [s]")
    ax[1].legend(fontsize=8)
    ax[1].grid(alpha=0.3)
    fig.suptitle(title or f"schedule {world}")
    return _save(fig, path)


def power(trace: dict, worlds: list[int], path, title: str = "") -> Path:
    """mechanical power of the drives (sum over joints of |tau . omega|) per decision"""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 3.5))
    t = trace["t"]
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    for w in worlds:
        wk = trace["work"][:, w]
        p = np.diff(np.concatenate([[0.0], wk])) / dt
        ax.plot(t, p, lw=0.8, label=f"schedule {w}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("mechanical power [W]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "mechanical power of the drives")
    return _save(fig, path)
