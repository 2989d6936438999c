"""Dynamics terms (mass matrix, bias forces) of the simulator, read off its own step.

With contact, limits, drives and damping off, one substep of length h solves
``M (qd' - qd) = h (tau - c(q, qd))``. Stepping nv + 1 copies of a state, with tau = 0 and
tau = e_i, gives ``M^-1`` column by column and ``c``; so these are exactly the terms the step
integrates, which is what a comparison with another engine must check.
"""

from __future__ import annotations

import numpy as np

from ..character import Articulation
from .model import Model, SimOptions, Simulator


def passive_articulation(art: Articulation) -> Articulation:
    """the same character without drives and joint damping (armature kept)"""
    return art.replace(dof_stiffness=np.zeros(art.dof_count), dof_drive_damping=np.zeros(art.dof_count),
                       dof_damping=np.zeros(art.dof_count))


def dynamics_terms(art: Articulation, q: np.ndarray, qd: np.ndarray, gravity=(0.0, 0.0, -9.81)
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(M + armature (nv, nv), bias c (nv,)) at one state, in float64.

    ``M qdd + c = tau`` with MuJoCo's conventions (its ``qM`` and ``qfrc_bias``).
    """
    opts = SimOptions(gravity=tuple(gravity), contact=False, limit_stiffness=0.0, limit_damping=0.0)
    model = Model(passive_articulation(art), options=opts, dtype="float64")
    sim = Simulator(model)
    nv = art.dof_count
    W = nv + 1
    s_in = model.state(W)
    s_out = model.state(W)
    c = model.control(W)
    s_in.q.assign(np.tile(q, (W, 1)))
    s_in.qd.assign(np.tile(qd, (W, 1)))
    c.strength.zero_()
    tau = np.zeros((W, nv))
    tau[1:] = np.eye(nv)
    c.tau.assign(tau)
    h = 1.0
    sim.step(s_in, s_out, c, h)
    dv = (s_out.qd.numpy() - s_in.qd.numpy()) / h
    minv = (dv[1:] - dv[0][None]).T
    M = np.linalg.inv(minv)
    M = 0.5 * (M + M.T)
    bias = -M @ dv[0]
    return M, bias
