"""What ``diffwalk trajopt`` writes: the Reference, a BVH, plots and the report.

- :func:`gait_reference`: one full cycle (two half cycles) at about the physics rate as a
  :class:`~diffwalk.motion.reference.Reference` (loop: its last frame is the first of the next
  cycle, ``diffwalk.learn.playback``'s convention), with foot contacts from the contact model's
  forces and the solve report in ``info``.
- :func:`contact_timing`: touchdowns, lift-offs, duty factors and the foot-switch period.
- :func:`plot_joint_angles`, :func:`plot_ground_forces`, :func:`plot_contacts`: PNG files
  (matplotlib, Agg), written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..motion.reference import Reference
from .trajectory import GaitTrajectory

CONTACT_THRESHOLD = 0.02
"""a foot is in contact when its normal force exceeds this fraction of the body weight"""


def sample_times(traj: GaitTrajectory, cycles: int = 1, hz: float = 75.0) -> tuple[np.ndarray, float]:
    """``n + 1`` times over ``cycles`` cycles with ``n = round(cycles * period * hz)``, and the
    exact frame rate ``n / (cycles * period)``"""
    span = cycles * traj.period
    n = max(int(round(span * hz)), 4)
    return np.linspace(0.0, span, n + 1), n / span


def contact_labels(traj: GaitTrajectory, t: np.ndarray) -> np.ndarray:
    """(len(t), nfeet) bool: normal force above CONTACT_THRESHOLD of the weight"""
    f = traj.foot_forces(t)
    w = traj.model.total_mass * 9.81
    return f[..., 2] > CONTACT_THRESHOLD * w


def _debounce(c: np.ndarray, n: int) -> np.ndarray:
    """a cyclic bool series without runs (of contact or of flight) shorter than n samples"""
    c = c.copy()
    for value in (False, True):  # close short gaps first, then drop short contacts
        if c.all() or not c.any():
            break
        start = int(np.flatnonzero(c != np.roll(c, 1))[0])  # a run boundary
        r = np.roll(c, -start)
        edges = np.flatnonzero(np.diff(np.concatenate([[not r[0]], r])) != 0)
        bounds = list(edges) + [len(r)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if r[a] == value and b - a < n:
                r[a:b] = not value
        c = np.roll(r, start)
    return c


def contact_timing(traj: GaitTrajectory, hz: float = 1000.0, min_run_s: float = 0.03) -> dict:
    """touchdown and lift-off times of each foot over one cycle (on a fine grid; contact and
    flight runs shorter than ``min_run_s`` are merged away), duty factors and the foot-switch
    period (mean time between a touchdown of one foot and the next touchdown of the other)"""
    t = np.arange(0.0, traj.period, 1.0 / hz)
    raw = contact_labels(traj, t)
    n = max(int(round(min_run_s * hz)), 1)
    c = np.stack([_debounce(raw[:, j], n) for j in range(raw.shape[1])], 1)
    feet = traj.model.contact_feet
    out = {"feet": list(feet), "touchdowns_s": {}, "liftoffs_s": {}, "duty_factor": {}}
    events = []
    for j, f in enumerate(feet):
        cj = c[:, j]
        td = [float(t[i]) for i in range(len(t)) if cj[i] and not cj[i - 1]]
        lo = [float(t[i]) for i in range(len(t)) if not cj[i] and cj[i - 1]]
        out["touchdowns_s"][f] = td
        out["liftoffs_s"][f] = lo
        out["duty_factor"][f] = float(cj.mean())
        events += [(x, f) for x in td]
    events.sort()
    gaps = [(events[(i + 1) % len(events)][0] - events[i][0]) % traj.period
            for i in range(len(events)) if events[(i + 1) % len(events)][1] != events[i][1]]
    out["foot_switch_period_s"] = float(np.mean(gaps)) if gaps else None
    out["double_support_fraction"] = float(np.mean(c.all(axis=1)))
    out["flight_fraction"] = float(np.mean(~c.any(axis=1)))
    out["raw_contact_changes"] = int(np.sum(raw != np.roll(raw, 1, axis=0)))
    return out


def gait_reference(traj: GaitTrajectory, *, source: str = "", info: dict | None = None, hz: float = 75.0,
                   cycles: int = 1) -> Reference:
    t, fps = sample_times(traj, cycles, hz)
    q = traj.q(t)
    qd = traj.v(t)
    pos = traj.body_positions(t)
    contacts = contact_labels(traj, t)
    n = len(t) - 1
    phase = (np.arange(n + 1) / n * cycles) % 1.0
    return Reference(character=traj.model.articulation.name, q=q, qd=qd, body_pos=pos, contacts=contacts,
                     contact_bodies=tuple(traj.model.contact_feet), fps=fps, phase=phase, loop=True,
                     source=source, info=info or {})


# ------------------------------------------------------------------------------------ plots


def _save(fig, path: Path) -> Path:
    from ..rundir import atomic_savefig

    return atomic_savefig(fig, Path(path), dpi=110)


def _figure(*args, **kw):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kw)


def plot_joint_angles(traj: GaitTrajectory, path, clip=None, clip_start: float = 0.0) -> Path:
    """hinge angles over one cycle, one panel per body (optimised solid, the clip dashed)"""
    import matplotlib.pyplot as plt

    art = traj.model.articulation
    t = np.linspace(0.0, traj.period, 400)
    P = traj.p(t)
    ref = None
    if clip is not None:
        # the clip at the same phase (its half period stretched to the solution's)
        th = clip.foot_switch_period() or clip.period / 2
        ref = clip.p(clip_start + t / traj.T * th)
    bodies = [b for b in range(1, art.body_count) if art.body_dof_count[b] > 0]
    ncol = 4
    nrow = int(np.ceil(len(bodies) / ncol))
    fig, axs = _figure(nrow, ncol, figsize=(4 * ncol, 2.4 * nrow), sharex=True, squeeze=False)
    for k, b in enumerate(bodies):
        ax = axs[k // ncol][k % ncol]
        d0 = int(art.body_dof_start[b])
        for d in range(d0, d0 + int(art.body_dof_count[b])):
            line, = ax.plot(t, np.rad2deg(P[:, d]), label=art.dof_names[d].split(":")[1])
            if ref is not None:
                ax.plot(t, np.rad2deg(ref[:, d]), "--", color=line.get_color(), alpha=0.5, lw=1)
        ax.set_title(art.body_names[b], fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.axvline(traj.T, color="0.7", lw=0.8)
    for k in range(len(bodies), nrow * ncol):
        axs[k // ncol][k % ncol].axis("off")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("joint angles [deg] over one cycle" + (" (dashed: retargeted clip)" if ref is not None else ""))
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_ground_forces(traj: GaitTrajectory, path, replay: dict | None = None) -> Path:
    """ground reaction force of each foot over one cycle [body weights]: the optimised forces
    (dots at the collocation points) and, dashed, the vertical force of the Warp replay (the
    contact law at the simulated states; its friction, stiff in the slip velocity and implicit
    in the simulator's step, is not recovered from the states, so the horizontal replay forces
    are not drawn)"""
    import matplotlib.pyplot as plt

    W = traj.model.total_mass * 9.81
    S = traj.scheme
    span = getattr(traj, "span", traj.T)  # the solved span: a half cycle, or the full cycle (symmetry: none)
    tk = S.tau[S.dyn] * span
    if span < traj.period:
        tk = np.concatenate([tk, span + tk])
    fk = traj.foot_forces(tk) / W
    fig, axs = _figure(3, 1, figsize=(8, 7), sharex=True)
    for j, foot in enumerate(traj.model.contact_feet):
        for i, (ax, name) in enumerate(zip(axs, ("fore-aft (x)", "lateral (y)", "vertical (z)"))):
            line, = ax.plot(tk, fk[:, j, i], ".-", ms=3, lw=1, label=f"{foot} optimised")
            if replay is not None and i == 2:
                tr, g = replay["t"], replay["grf_sim"] / W
                sel = tr <= traj.period + 1e-9
                ax.plot(tr[sel], g[sel, j, i], "--", color=line.get_color(), lw=0.8, label=f"{foot} Warp replay")
            ax.set_ylabel(f"{name} [BW]")
    axs[0].legend(fontsize=7)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle("ground reaction forces (dots: collocation points; dashed: vertical force of the Warp replay)")
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_contacts(traj: GaitTrajectory, path, timing: dict, clip=None, clip_start: float = 0.0) -> Path:
    """gait diagram: when each foot is on the ground over one cycle (and the clip's)"""
    import matplotlib.pyplot as plt

    t = np.linspace(0.0, traj.period, 2000)
    c = contact_labels(traj, t)
    feet = traj.model.contact_feet
    rows = [(f"{f} (optimised)", c[:, j]) for j, f in enumerate(feet)]
    if clip is not None:
        ref = clip.reference
        cb = list(ref.contact_bodies)
        th = clip.foot_switch_period() or clip.period / 2
        tc = clip_start + t / traj.T * th
        fr = np.round(tc * ref.fps).astype(int) % clip.n
        for f in feet:
            if f in cb:
                rows.append((f"{f} (clip)", np.asarray(ref.contacts)[fr, cb.index(f)].astype(bool)))
    fig, ax = _figure(figsize=(8, 0.6 * len(rows) + 1.2))
    for i, (name, on) in enumerate(rows):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for s, e in zip(edges[::2], edges[1::2]):
            ax.broken_barh([(t[s], t[min(e, len(t) - 1)] - t[s])], (i - 0.35, 0.7),
                           color="C0" if "optimised" in name else "C1")
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([r[0] for r in rows])
    ax.set_xlim(0, traj.period)
    ax.set_xlabel("t [s]")
    fs = timing.get("foot_switch_period_s")
    ax.set_title(f"contact timing; foot-switch period {fs:.3f} s" if fs else "contact timing")
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out
