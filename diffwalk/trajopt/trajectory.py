"""The optimised gait as functions of time over whole cycles.

A :class:`GaitTrajectory` evaluates a solved half cycle (:class:`~diffwalk.trajopt.gait.GaitSolution`)
at any time of the periodic gait: half cycle ``k`` is the solution, mirrored when ``k`` is odd
(:mod:`diffwalk.trajopt.mirror`), moved forward by ``k`` strides. A full-cycle solution
(``symmetry: none``) repeats unmirrored, cycle ``k`` moved by ``k`` times the cycle's
displacement (forward and sideways). Within a span the states follow the collocation
polynomials of the scheme (the cubic of Hermite-Simpson, the quadratic of the trapezoidal
rule, the Radau polynomial) and the torques the scheme's control interpolation.
"""

from __future__ import annotations

import numpy as np

from ..character.articulation import forward_kinematics
from .gaitmodel import GaitModel, p_to_q
from .mirror import MirrorMap


class GaitTrajectory:
    def __init__(self, sol, model: GaitModel, mirror: MirrorMap):
        self.sol = sol
        self.model = model
        self.mirror = mirror
        self.T = float(sol.T)
        """half period [s]"""
        self.segments = int(getattr(sol, "segments", 1))
        self.mirrored = self.segments == 1
        self.span = self.segments * self.T
        """duration of the solved span (a half cycle, or the full cycle without the mirror) [s]"""
        disp = np.array(sol.P[:2, -1] - sol.P[:2, 0], dtype=float)
        if self.mirrored:
            disp[1] = 0.0  # the mirrored half returns sideways
        self.shift = disp
        """root displacement (x, y) per span [m]"""
        self.stride = float(disp[0]) / self.segments
        """forward displacement per half cycle [m]"""
        S = sol.scheme
        self.scheme = S
        T = self.span
        if S.ndyn == S.points:
            self._FP = T * sol.G
            self._FV = T * sol.A
        else:
            self._FP = self._FV = None

    @property
    def period(self) -> float:
        """full cycle [s]"""
        return 2.0 * self.T

    @property
    def displacement(self) -> np.ndarray:
        """root displacement (x, y) over one full cycle [m]"""
        return self.shift * (2 // self.segments)

    @property
    def velocity(self) -> np.ndarray:
        """average root velocity (x, y) over the cycle [m/s]"""
        return self.displacement / self.period

    def _split(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.floor(t / self.span + 1e-12).astype(int)
        tau = t / self.span - k
        # the end of a half cycle is the start of the next: keep tau in [0, 1]
        return k, np.clip(tau, 0.0, 1.0)

    def p(self, t) -> np.ndarray:
        """OCP coordinates (n, nv)"""
        k, tau = self._split(t)
        base = self.scheme.interpolate(self.sol.P, self._FP, tau).T
        if not self.mirrored:
            out = base.copy()
            out[:, :2] += k[:, None] * self.shift[None]
            return out
        out = np.where((k % 2 == 1)[:, None], self.mirror.p(base), base)
        out[:, 0] += k * self.stride
        return out

    def v(self, t) -> np.ndarray:
        """velocities (n, nv) (the simulator's qd)"""
        k, tau = self._split(t)
        base = self.scheme.interpolate(self.sol.V, self._FV, tau).T
        if not self.mirrored:
            return base
        return np.where((k % 2 == 1)[:, None], self.mirror.v(base), base)

    def u(self, t) -> np.ndarray:
        """hinge torques (n, nh) [N m]"""
        k, tau = self._split(t)
        base = self.scheme.interpolate_control(self.sol.U, tau).T
        if not self.mirrored:
            return base
        return np.where((k % 2 == 1)[:, None], self.mirror.u(base), base)

    def q(self, t) -> np.ndarray:
        """simulator coordinates (n, nq), quaternion signs continuous"""
        q = p_to_q(self.p(t))
        for i in range(1, len(q)):
            if np.dot(q[i, 3:7], q[i - 1, 3:7]) < 0:
                q[i, 3:7] *= -1
        return q

    def body_positions(self, t) -> np.ndarray:
        """(n, nb, 3) [m]"""
        pos, _ = forward_kinematics(self.model.articulation, p_to_q(self.p(t)))
        return pos

    def contact_forces(self, t) -> np.ndarray:
        """the contact model's forces along the trajectory, (n, nc, 3) [N]"""
        P, V = self.p(t), self.v(t)
        f = self.model.contact.map(len(P))(P.T, V.T)  # (nc, 3 n)
        f = np.array(f).reshape(self.model.nc, 3, len(P), order="F")  # columns: (x, y, z) per time
        return f.transpose(2, 0, 1)

    def point_forces(self, t) -> np.ndarray:
        """the optimised contact forces (at the collocation points, linear in between; the
        second half cycle mirrored: left and right feet swapped, lateral force negated),
        (n, nc, 3) [N]"""
        k, tau = self._split(t)
        S = self.scheme
        td = S.tau[S.dyn]
        Fd = self.sol.F  # (3 nc, ndyn)
        if S.ndyn < S.points:  # Radau: the start is the (mirrored) end of the span
            td = np.concatenate([[0.0], td])
            Fd = np.concatenate([self._mirror_forces(Fd[:, -1:]) if self.mirrored else Fd[:, -1:], Fd], axis=1)
        base = np.stack([np.interp(tau, td, Fd[i]) for i in range(Fd.shape[0])], 1)  # (n, 3 nc)
        if not self.mirrored:
            return base.reshape(len(tau), -1, 3)
        out = np.where((k % 2 == 1)[:, None], self._mirror_forces(base.T).T, base)
        return out.reshape(len(tau), -1, 3)

    def _mirror_forces(self, F):
        """(3 nc, m) forces of the mirrored motion: each point's force moves to its mirror point"""
        md = self.model
        perm = self._point_mirror()
        Fr = F.reshape(md.nc, 3, -1)
        out = Fr[perm].copy()
        out[:, 1] *= -1.0
        return out.reshape(3 * md.nc, -1)

    def _point_mirror(self):
        if getattr(self, "_pm", None) is None:
            md = self.model
            pos, _ = md.contact_points(np.concatenate([md.articulation.rest_q()[:3], np.zeros(md.nv - 3)]),
                                       np.zeros(md.nv))
            pos = np.array(pos)
            mir = pos * np.array([1.0, -1.0, 1.0])
            self._pm = np.array([int(np.argmin(np.linalg.norm(pos - m, axis=1))) for m in mir])
        return self._pm

    def foot_forces(self, t, model: bool = False) -> np.ndarray:
        """total force on each contact foot, (n, nfeet, 3) [N]: the optimised forces (default),
        or the contact model evaluated along the interpolated trajectory (``model=True``; its
        friction, stiff in the slip velocity, swings between the collocation points)"""
        f = self.contact_forces(t) if (model or getattr(self.sol, "F", None) is None) else self.point_forces(t)
        md = self.model
        out = np.zeros((f.shape[0], len(md.contact_feet), 3))
        for k in range(md.nc):
            out[:, md.contact_foot[k]] += f[:, k]
        return out

    def dynamics_defect(self, t, delta: float = 1e-4) -> np.ndarray:
        """residual of the continuous-time equations of motion along the interpolated
        trajectory, (n, nv) [N, N m] (accelerations by central differences of v(t)): zero at the
        collocation points, and a measure of how physical the motion is in between"""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        P, V, U = self.p(t), self.v(t), self.u(t)
        A = (self.v(t + delta) - self.v(t - delta)) / (2 * delta)
        r = self.model.dynamics.map(len(t))(P.T, V.T, A.T, U.T)
        return np.array(r).T
