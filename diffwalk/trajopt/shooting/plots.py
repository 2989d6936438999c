"""Plots of a shooting run (matplotlib, written atomically)."""

from __future__ import annotations

import numpy as np

from ..outputs import _figure, _save


def _finish(fig, axes, path, grid=True):
    """grid on every axis, tight layout, written atomically, closed"""
    import matplotlib.pyplot as plt

    for a in np.atleast_1d(axes) if grid else ():
        a.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_convergence(history, path):
    fig, ax = _figure(1, 2, figsize=(10, 3.6))
    if history:
        h = np.array(history, dtype=float)
        ax[0].plot(h[:, 0], h[:, 2], lw=1)
        ax[0].set_yscale("symlog", linthresh=1e-3)
        ax[1].semilogy(h[:, 0], np.maximum(h[:, 3], 1e-16), lw=1)
    ax[0].set(xlabel="evaluation (forward + backward pass)", ylabel="objective", title="objective")
    ax[1].set(xlabel="evaluation", ylabel="largest defect / violation", title="constraint violation")
    return _finish(fig, ax, path)


def plot_tracking(tr, rp, rm, path):
    N = tr.N
    t = np.arange(N + 1) * tr.dt
    q = rp["q"][:N + 1]
    ref_q = tr.ref["q"].numpy()
    fig, ax = _figure(1, 3, figsize=(14, 3.8))
    ax[0].plot(t, np.array(rm["posture_error_by_step"]) * 100, label="posture (root-relative bodies)")
    ax[0].plot(t, np.array(rm["root_path_error_by_step"]) * 100, label="root path")
    ax[0].set(xlabel="time [s]", ylabel="error [cm]", title="open-loop Warp replay vs reference")
    ax[0].legend(fontsize=8)
    ax[1].plot(ref_q[:, 0], ref_q[:, 1], "k--", label="reference")
    ax[1].plot(q[:, 0], q[:, 1], label="replay")
    ax[1].set(xlabel="x [m]", ylabel="y [m]", title="root path (top view)")
    ax[1].axis("equal")
    ax[1].legend(fontsize=8)
    ax[2].plot(t, ref_q[:, 2], "k--", label="reference")
    ax[2].plot(t, q[:, 2], label="replay")
    ax[2].set(xlabel="time [s]", ylabel="root height [m]", title="root height")
    ax[2].legend(fontsize=8)
    return _finish(fig, ax, path)


def plot_com(tr, rp, path):
    from ...character.articulation import forward_kinematics

    art = tr.art
    q = rp["q"]
    pos, rot = forward_kinematics(art, q)
    mass = np.asarray(art.body_mass, dtype=float)
    com = ((pos + np.einsum("tbij,bj->tbi", rot, np.asarray(art.body_com, dtype=float))) * mass[None, :, None]).sum(1) \
        / mass.sum()
    t = rp["t"]
    fig, ax = _figure(1, 2, figsize=(10, 3.6))
    ax[0].plot(t, com[:, 2])
    ax[0].axvline(tr.N * tr.dt, color="k", lw=0.8, ls=":", label="end of the horizon")
    ax[0].set(xlabel="time [s]", ylabel="height [m]", title="centre of mass height")
    ax[0].legend(fontsize=8)
    ax[1].plot(com[:, 0], com[:, 2])
    ax[1].set(xlabel="x [m]", ylabel="z [m]", title="centre of mass path (side view)")
    ax[1].axis("equal")
    return _finish(fig, ax, path)


def plot_torques(tr, rp, path):
    """drive torque per hinge over the horizon as the drive law gives it at each step's start
    state (or the torques), relative to the joint's limit"""
    art = tr.art
    N = tr.N
    ctl = rp["controls"]
    q, qd = rp["q"][:N], rp["qd"][:N]
    drv = tr.driven.numpy()
    lim = np.asarray(art.joint_max_force, dtype=float)[np.asarray(art.dof_joint)[drv]]
    if tr.prob.controls.kind == "torque":
        tau = ctl["tau"][:, drv]
    else:
        kp = np.asarray(art.dof_stiffness, dtype=float)[drv]
        kd = np.asarray(art.dof_drive_damping, dtype=float)[drv]
        s = ctl["strength"][:, np.asarray(art.dof_joint)[drv]]
        tau = np.clip(kp * (ctl["target"][:, drv] - q[:, 1 + drv]) - kd * qd[:, drv], -lim * s, lim * s)
    fig, ax = _figure(1, 1, figsize=(10, 4.2))
    im = ax.imshow((tau / lim).T, aspect="auto", cmap="RdBu_r", vmin=-1, vmax=1,
                   extent=[0, N * tr.dt, len(drv) - 0.5, -0.5])
    ax.set_yticks(range(len(drv)))
    ax.set_yticklabels([art.dof_names[d] for d in drv], fontsize=6)
    ax.set(xlabel="time [s]", title="hinge torque / joint limit (drive law at each step's start, clipped)")
    fig.colorbar(im, ax=ax)
    return _finish(fig, ax, path, grid=False)
