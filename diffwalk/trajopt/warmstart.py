"""Initial guesses for the gait problems: a retargeted clip, or the standing pose.

``clip_motion(path, art)`` reads and retargets a clip with ``diffwalk.motion.retarget``
(or loads a saved reference ``.npz``) and returns a :class:`~diffwalk.trajopt.cyclic.CyclicMotion`.

``guess_from_clip``: the OCP points are the clip's poses at the same phase of its half cycle
(starting at the chosen touchdown), the forward position stretched to the problem's stride;
velocities and accelerations by central differences of that motion in the OCP's time; the
torques by inverse dynamics, with the ground force that best explains the root's motion spread
over the sole points of the feet the clip labels in contact (least squares), so the guess is
close to dynamically consistent.

``guess_standing``: the standing pose at the height where the soles carry the weight, moving
forward at the average speed; zero velocities otherwise, torques and ground forces from
inverse dynamics with the weight on the leading foot (both feet during a first double support):
see :meth:`Guesser.walking_stance`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..character.articulation import Articulation
from ..learn.reference import load_reference
from .cyclic import CyclicMotion
from .gaitmodel import GaitModel, p_to_q


def clip_motion(path, art: Articulation) -> tuple[CyclicMotion, str]:
    ref, how = load_reference(path, art)
    return CyclicMotion(ref), how


def clip_start_time(motion: CyclicMotion, start: str) -> float:
    """the clip time [s] where the half cycle starts"""
    if start == "left_touchdown":
        return motion.touchdown("foot_l")
    if start == "right_touchdown":
        return motion.touchdown("foot_r")
    return float(start) * motion.period


class Guesser:
    """builds the unscaled variable vector of a :class:`~diffwalk.trajopt.gait.GaitOCP`"""

    def __init__(self, ocp):
        self.ocp = ocp
        md: GaitModel = ocp.model
        self.md = md
        cd = md.dyn
        nv = md.nv
        q, v, a = ca.SX.sym("q", md.nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv)
        f = ca.SX.sym("f", md.nc, 3)
        full = ca.SX.zeros(cd.ncp, 3)
        for k, i in enumerate(md.contact_index):
            full[int(i), :] = f[k, :]
        tau = cd.inverse_dynamics(q, v, a, full)
        fv = ca.vec(f)
        self._id = ca.Function("id", [q, v, a, fv], [tau, ca.jacobian(tau, fv)])

    def _torques(self, P, V, A, stance) -> np.ndarray:
        """hinge torques by inverse dynamics with least-squares ground forces on the sole points
        of the feet in ``stance`` (bool (nfeet, n))"""
        md = self.md
        nc = md.nc
        U = np.zeros((md.nh, P.shape[1]))
        Fc = np.zeros((3 * nc, P.shape[1]))
        for i in range(P.shape[1]):
            q = p_to_q(P[:, i])
            tau0, J = self._id(q, V[:, i], A[:, i], np.zeros(3 * nc))
            tau0, J = np.array(tau0).ravel(), np.array(J)
            act = np.array([stance[md.contact_foot[k], i] for k in range(nc)])
            cols = [c for c in range(3 * nc) if act[c % nc]]
            if cols:
                Jr = J[:6, cols]
                lam = 1e-6 * np.trace(Jr.T @ Jr) / max(len(cols), 1)
                fsol = -np.linalg.solve(Jr.T @ Jr + lam * np.eye(len(cols)), Jr.T @ tau0[:6])
                tau = tau0 + J[:, cols] @ fsol
                Fc[cols, i] = fsol
            else:
                tau = tau0
            U[:, i] = tau[6:] + np.asarray(md.articulation.dof_damping[6:]) * V[6:, i]
        # f was solved in CasADi's vec order of an (nc, 3) matrix: column-major -> (x, y, z) per point
        Fc = Fc.reshape(3, nc, -1).transpose(1, 0, 2).reshape(3 * nc, -1)
        return U, Fc

    def _kinematics_to_v(self, P, dP):
        """velocities from p and dp/dt (Euler rates -> body angular velocity)"""
        V = dP.copy()
        V[3:6] = self.md.euler_rates_to_body(P.T, dP.T).T
        return V

    def from_clip(self, motion: CyclicMotion, start: float, T: float) -> np.ndarray:
        ocp = self.ocp
        S, pr = ocp.scheme, ocp.problem
        th = ocp.clip_half_period()
        stretch = (pr.speed * T) / max(motion.speed * th, 1e-9) if pr.speed > 0 else 0.0
        ymean = float(np.mean(motion.p(np.linspace(0, motion.period, 60, endpoint=False))[:, 1]))

        def traj(tau):
            t = start + np.asarray(tau) * th
            p = motion.p(t)
            p0 = motion.p(np.array([start]))[0]
            p[:, 0] = (p[:, 0] - p0[0]) * stretch
            p[:, 1] -= ymean
            return p.T

        eps = 1e-3
        tau = S.tau
        P = traj(tau)
        dP = (traj(tau + eps) - traj(tau - eps)) / (2 * eps * T)
        V = self._kinematics_to_v(P, dP)
        Vp = self._kinematics_to_v(traj(tau + eps), (traj(tau + 2 * eps) - traj(tau)) / (2 * eps * T))
        Vm = self._kinematics_to_v(traj(tau - eps), (traj(tau) - traj(tau - 2 * eps)) / (2 * eps * T))
        A = (Vp - Vm) / (2 * eps * T)
        # contacts of the clip at the points
        ref = motion.reference
        fr = ((start + tau * th) * motion.fps).astype(int) % motion.n
        cb = list(ref.contact_bodies)
        stance = np.array([[bool(ref.contacts[k, cb.index(f)]) if f in cb else True for k in fr]
                           for f in self.md.contact_feet])
        # the soles carry the weight a little below the floor
        P[2] -= self.static_depth(2 if stance.all(0).mean() > 0.5 else 1)
        dyn = S.dyn
        U, Fc = self._torques(P[:, dyn], V[:, dyn], A[:, dyn], stance[:, dyn])
        return self._clip_bounds(ocp.pack(T, P, V, A[:, dyn], U, Fc[:ocp.blocks["F"].rows]))

    def standing(self, T: float) -> np.ndarray:
        ocp = self.ocp
        S, pr, md = ocp.scheme, ocp.problem, self.md
        art = md.articulation
        nv = md.nv
        P = np.zeros((nv, S.points))
        P[2] = art.rest_q()[2] - self._sole_height() - self.static_depth(2)
        P[0] = pr.speed * T * S.tau
        V = np.zeros((nv, S.points))
        V[0] = pr.speed
        A = np.zeros((nv, S.ndyn))
        U, Fc = self._torques(P[:, S.dyn], V[:, S.dyn], A, self.walking_stance(S.tau[S.dyn]))
        return self._clip_bounds(ocp.pack(T, P, V, A, U, Fc[:ocp.blocks["F"].rows]))

    def walking_stance(self, tau: np.ndarray, double_support: float = 0.2) -> np.ndarray:
        """(nfeet, len(tau)) which feet the standing guess puts the weight on over the half
        cycle: the leading foot (``GaitOCP.leading_foot``) all along; the swing foot during
        the first ``double_support`` of it, or, with ``limits.swing_clearance``, outside the
        swing window. The pose stays the symmetric standing pose; this asymmetric load breaks
        the symmetry between the feet (with both feet loaded IPOPT converged to a two-footed
        hop on problems/gait_walk.yaml; with this load and no contact-timing limits, to steps
        with extra short taps)."""
        md, pr = self.md, self.ocp.problem
        stance = np.ones((len(md.contact_feet), len(tau)), dtype=bool)
        if len(md.contact_feet) != 2:
            return stance
        swing = self.ocp.swing_foot()
        tau = np.asarray(tau)
        if pr.limits.swing_clearance > 0:
            t0, t1 = pr.limits.swing_window
            stance[swing] = (tau < t0) | (tau > t1)
        else:
            stance[swing] = tau < double_support
        return stance

    def _sole_height(self) -> float:
        """height of the lowest sole point above the ground at the rest pose [m]"""
        md = self.md
        pos, _ = md.contact_points(np.concatenate([md.articulation.rest_q()[:3], np.zeros(md.nv - 3)]),
                                   np.zeros(md.nv))
        return float(np.array(pos)[:, 2].min())

    def static_depth(self, feet: int) -> float:
        """penetration at which ``feet`` flat soles carry the character's weight [m]"""
        md = self.md
        o = md.options
        n = md.nc * feet // max(len(md.contact_feet), 1)
        per = md.total_mass * 9.81 / max(n, 1)
        # ke w softplus(d / w) = per
        y = per / (o.contact_stiffness * o.contact_width)
        return float(o.contact_width * (y + np.log1p(-np.exp(-y))))

    def _clip_bounds(self, x):
        ocp = self.ocp
        return np.clip(x, ocp.x_lb, ocp.x_ub)
