"""Periodic gait by direct collocation: a half cycle, mirrored onto the other half (or the
full cycle, ``symmetry: none``).

The script of the problem, in CasADi's fixed sections (DESIGN.md example 9):

**Variables** (all scaled by their bounds: ``x = centre + half_width * z``, ``z`` in [-1, 1]):
the half period ``T``; at every trajectory point the OCP coordinates ``p`` and velocities
``v`` (:mod:`diffwalk.trajopt.gaitmodel`: Euler-angle root, the simulator's ``qd``); at every
dynamics point the accelerations ``a``, the hinge torques ``u`` and (``mesh.contact_forces:
variables``, the default) the contact forces ``f`` of the sole points.

**Objective**: ``effort`` x integral of sum (u / torque_scale)^2 dt per metre travelled
(per second when standing) + ``smoothness`` (torque rates) + ``force_smoothness`` (ground
force rates: smooth ground reaction forces that the mesh resolves, instead of impulses at
single collocation points that the stiff contact would allow and the simulator cannot
reproduce) + optional ``tracking`` of a retargeted clip (hinges, root height, pitch, roll at
the same phase), the thesis' gait priors ``foot_switch`` and ``energy`` (smoothed clamps), and
``period`` (the foot-switch period near the clip's).

**Dynamics**: the implicit equations of motion ``M(q) a + c(q, v) = [0; u] - damping v +
limits(q, v) + J_c^T f`` at every dynamics point, with ``f`` the simulator's smooth contact law
``f = f_c(q, v)`` (CasadiDynamics, unchanged: no complementarity) as a constraint of its own
(or substituted, ``contact_forces: implicit``), and the collocation defects of
``dp/dt = kinematics(p, v)`` and ``dv/dt = a`` (:mod:`diffwalk.trajopt.collocation`).

**Path constraints**: joint limits (the character's, a margin inside), torque bounds (the
drive force limit), contact points other than the soles above the contact cut-off, optionally
the contact-timing template (``limits.swing_clearance``, ``stance_height``) and a smallest
sideways gap between the feet (``limits.foot_gap``).

**Boundary conditions**: ``p(T) = M p(0) + (vx T, vy T, 0, ...)``, ``v(T) = M v(0)`` (and, for
the schemes with controls at both ends, ``u(T) = M u(0)``) with ``M`` the left/right mirror
(:mod:`diffwalk.trajopt.mirror`): the second half cycle is the first one mirrored, the cycle is
periodic and its average velocity is the problem's ``(vx, 0)``; ``x(0) = 0``. With
``symmetry: none`` (a sideways velocity) the variables span the full cycle (both steps, twice
the mesh intervals, ``T`` the period), ``M`` is the identity, ``x(0) = y(0) = 0``, and the
quadrature mean of the root's yaw over the cycle is zero: the character faces the heading
frame's x axis while it travels along ``(vx, vy)`` (the mirrored cycle's mean yaw is zero by
its symmetry). The contact-timing limits then hold in each half cycle, the feet swapped in the
second.

**Initial guess**: a retargeted clip (played backwards for a backward walk), the standing pose,
or the standing pose with the feet stepping (:mod:`diffwalk.trajopt.warmstart`).

**Solve**: IPOPT with MUMPS. The constraints are linear in the variables and in the values of
one *point function* per dynamics point (every nonlinear term: the dynamics residual, the
contact law, ``T dp/dt``, ``T a``, clearances), so the constraint Jacobian and the Lagrangian
Hessian are assembled from that function's SX Jacobian and Hessian, mapped over the points
(CasADi's own MX derivatives of the mapped function take ~20x longer). Exact Hessian or
L-BFGS, or L-BFGS for the first ``solver.lbfgs_iterations`` and exact after. A contact
homotopy (``solver.homotopy``, :func:`diffwalk.trajopt.runner.solve_problem`) solves with a
smoothed contact first. :meth:`GaitOCP.solve` returns a :class:`GaitSolution` with the report
(status, iterations, seconds, CPU seconds, the share of time in function evaluations, the
largest constraint violation in physical units by kind).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .collocation import Scheme
from .cyclic import CyclicMotion
from .gaitmodel import GaitModel, p_to_q
from .mirror import MirrorMap
from .problem import GaitProblem

SMOOTH_K = 20.0
"""sharpness of the smoothed clamps of the gait priors"""


def smooth_clamp01(x, k=SMOOTH_K):
    """clamp(x, 0, 1), smoothed: softplus(k x)/k - softplus(k (x - 1))/k"""
    def sp(y):
        return ca.fmax(y, 0) + ca.log(1 + ca.exp(-ca.fabs(y)))

    return (sp(k * x) - sp(k * (x - 1))) / k


@dataclass
class Block:
    name: str
    rows: int
    cols: int
    lb: np.ndarray
    ub: np.ndarray
    offset: int = 0

    @property
    def size(self):
        return self.rows * self.cols


@dataclass
class GaitSolution:
    """The solved half cycle and the solve report."""

    problem: GaitProblem
    scheme: Scheme
    T: float
    """half period [s] (the foot-switch period; the optimised span is ``segments`` of them)"""
    tau: np.ndarray
    """normalised times of the points, (points,)"""
    P: np.ndarray
    """OCP coordinates, (nv, points)"""
    V: np.ndarray
    """velocities, (nv, points)"""
    A: np.ndarray
    """accelerations at the dynamics points, (nv, ndyn)"""
    U: np.ndarray
    """hinge torques at the dynamics points [N m], (nh, ndyn)"""
    G: np.ndarray
    """dp/dt at the dynamics points, (nv, ndyn)"""
    report: dict
    F: np.ndarray = None
    """contact forces at the dynamics points (x, y, z per modelled contact point) [N], (3 nc, ndyn)
    (the contact model's at the points when the forces are not variables)"""
    z: np.ndarray = field(repr=False, default=None)
    lam_g: np.ndarray = field(repr=False, default=None)
    lam_x: np.ndarray = field(repr=False, default=None)
    segments: int = 1
    """half cycles the variables span: 1 (a mirrored half cycle) or 2 (the full cycle,
    ``symmetry: none``); ``tau`` and the points' columns run over that span"""

    @property
    def mirrored(self) -> bool:
        return self.segments == 1

    @property
    def stride(self) -> float:
        """forward displacement per half cycle [m]"""
        return float(self.P[0, -1] - self.P[0, 0]) / self.segments


class GaitOCP:
    """The collocation problem of ``problem`` for ``model`` (module docstring).

    ``clip``: the warm start / tracking motion (None: standing start, no tracking).
    """

    def __init__(self, problem: GaitProblem, model: GaitModel, mirror: MirrorMap,
                 clip: CyclicMotion | None = None, clip_start: float = 0.0):
        self.problem = pr = problem
        self.model = model
        self.mirror = mirror
        self.clip = clip
        self.clip_start = clip_start
        self.extra_ipopt = {}
        self.deadline = None
        """time.perf_counter() by which the solve must end (None: solver.max_seconds from each
        IPOPT call's start); set by the runner so that the stages share one budget"""
        """further IPOPT options (experiments)"""
        self.mirrored = pr.mirrored()
        self.segments = 1 if self.mirrored else 2
        """half cycles the variables span (the full cycle without the mirror)"""
        if not self.mirrored:
            self.mirror = MirrorMap.identity(model.nv)
        self.velocity = pr.travel_velocity()
        m = pr.mesh
        self.scheme = Scheme(m.method, m.intervals * self.segments, m.degree)
        self.t_build = time.perf_counter()
        self._bounds()
        self._build()
        self.t_build = time.perf_counter() - self.t_build

    # ------------------------------------------------------------------ variables and bounds
    def half_period_bounds(self) -> tuple[float, float]:
        hp = self.problem.half_period
        if hp == "clip":
            t = self.clip_half_period()
            return t, t
        if isinstance(hp, (tuple, list)):
            return float(hp[0]), float(hp[1])
        return float(hp), float(hp)

    def clip_half_period(self) -> float:
        if self.clip is None:
            raise ValueError("the problem has no clip")
        fs = self.clip.foot_switch_period()
        return fs if fs is not None else self.clip.period / 2

    def _bounds(self):
        pr, md, art = self.problem, self.model, self.model.articulation
        lim = pr.limits
        nv, nh = md.nv, md.nh
        S = self.scheme
        margin = np.deg2rad(lim.joint_margin_deg)
        t_lo, t_hi = self.half_period_bounds()
        self.T_bounds = (t_lo, t_hi)
        """bounds of the half period [s] (the variable T spans ``segments`` half periods)"""
        vx, vy = self.velocity
        seg = self.segments
        dx_hi, dy_hi = vx * seg * t_hi, vy * seg * t_hi  # the largest displacement of the span
        tilt = np.deg2rad(lim.root_tilt_deg)
        p_lo = np.concatenate([[min(0.0, dx_hi) - 0.3, min(0.0, dy_hi) - 0.3, lim.root_height[0], -tilt, -tilt, -tilt],
                               art.dof_lower[6:] + margin])
        p_hi = np.concatenate([[max(0.0, dx_hi) + 0.3, max(0.0, dy_hi) + 0.3, lim.root_height[1], tilt, tilt, tilt],
                               art.dof_upper[6:] - margin])
        v_hi = np.concatenate([[vx + 3.0, vy + 2.0, 2.0, 6.0, 6.0, 6.0], np.full(nh, lim.hinge_speed)])
        v_lo = -v_hi.copy()
        v_lo[0] = vx - 3.0
        v_lo[1] = vy - 2.0
        a_hi = np.concatenate([[60.0, 60.0, 120.0, 200.0, 200.0, 200.0], np.full(nh, 1000.0)])
        fmax = np.array([art.joint_max_force[art.dof_joint[d]] * lim.max_strength if art.dof_joint[d] >= 0 else 0.0
                         for d in range(6, nv)])
        u_hi = np.minimum(fmax, lim.torque)
        if np.any(u_hi <= 0):
            raise ValueError(f"{art.name}: the problem needs every hinge driven")
        self.u_bound = u_hi
        blocks = [Block("T", 1, 1, np.array([seg * t_lo]), np.array([seg * t_hi]))]
        P_lo = np.tile(p_lo[:, None], (1, S.points))
        P_hi = np.tile(p_hi[:, None], (1, S.points))
        P_lo[0, 0] = P_hi[0, 0] = 0.0  # x(0) = 0
        if not self.mirrored:  # the mirror pins the lateral position; without it, y(0) = 0
            P_lo[1, 0] = P_hi[1, 0] = 0.0
        blocks.append(Block("P", nv, S.points, P_lo, P_hi))
        blocks.append(Block("V", nv, S.points, np.tile(v_lo[:, None], (1, S.points)),
                            np.tile(v_hi[:, None], (1, S.points))))
        blocks.append(Block("A", nv, S.ndyn, np.tile(-a_hi[:, None], (1, S.ndyn)), np.tile(a_hi[:, None], (1, S.ndyn))))
        blocks.append(Block("U", nh, S.ndyn, np.tile(-u_hi[:, None], (1, S.ndyn)), np.tile(u_hi[:, None], (1, S.ndyn))))
        self.lifted = pr.mesh.contact_forces == "variables"
        nf = 3 * md.nc if self.lifted else 0
        f_hi = np.tile([1.0, 1.0, 1.0], md.nc) * 2.0 * md.total_mass * 9.81
        f_lo = -f_hi.copy()
        f_lo[2::3] = -10.0  # normal forces are >= 0; a little room keeps them off the bound in flight
        blocks.append(Block("F", nf, S.ndyn, np.tile(f_lo[:nf, None], (1, S.ndyn)), np.tile(f_hi[:nf, None], (1, S.ndyn))))
        self.f_scale = float(md.total_mass * 9.81 / 2)
        off = 0
        for b in blocks:
            b.offset = off
            off += b.size
        self.blocks = {b.name: b for b in blocks}
        self.nz = off
        lb = np.concatenate([b.lb.reshape(-1, order="F") for b in blocks])
        ub = np.concatenate([b.ub.reshape(-1, order="F") for b in blocks])
        self.x_lb, self.x_ub = lb, ub
        self.center = (lb + ub) / 2
        self.scale = np.where(ub > lb, (ub - lb) / 2, np.maximum(np.abs(ub), 1.0))
        fixed = ub <= lb
        self.z_lb = np.where(fixed, 0.0, -1.0)
        self.z_ub = np.where(fixed, 0.0, 1.0)
        # typical sizes for constraint scaling
        self.p_scale = (p_hi - p_lo) / 2
        self.v_scale = v_hi
        self.u_scale = u_hi
        self.force_scale = md.total_mass * 9.81

    def unpack(self, x):
        """(T, P, V, A, U, F) from the unscaled variable vector (numpy or CasADi)"""
        out = []
        for name in ("T", "P", "V", "A", "U", "F"):
            b = self.blocks[name]
            seg = x[b.offset: b.offset + b.size]
            out.append(ca.reshape(seg, b.rows, b.cols) if not isinstance(x, np.ndarray)
                       else seg.reshape(b.rows, b.cols, order="F"))
        T = out[0] if not isinstance(x, np.ndarray) else float(out[0][0, 0])
        return (T,) + tuple(out[1:])

    def pack(self, T, P, V, A, U, F=None) -> np.ndarray:
        if F is None:
            F = np.zeros((self.blocks["F"].rows, self.scheme.ndyn))
        return np.concatenate([np.atleast_1d(float(T))] + [np.asarray(X, dtype=float).reshape(-1, order="F")
                                                          for X in (P, V, A, U, F)])

    def to_z(self, x: np.ndarray) -> np.ndarray:
        z = (x - self.center) / self.scale
        return np.clip(z, self.z_lb, self.z_ub)

    def to_x(self, z: np.ndarray) -> np.ndarray:
        return self.center + self.scale * z

    # ------------------------------------------------------------------ the NLP
    def point_function(self) -> ca.Function:
        """``Q(x, T)`` of one dynamics point, ``x = [p; v; a; u; f]`` (``f``: contact forces when
        they are variables): every nonlinear term of the constraints (dynamics residual,
        ``T dp/dt``, ``T a``, the contact law, clearance heights); the constraints are linear in
        the variables and the columns of Q"""
        md = self.model
        nv, nh = md.nv, md.nh
        nf = self.blocks["F"].rows
        xs = ca.SX.sym("x", 3 * nv + nh + nf)
        T = ca.SX.sym("T")
        p, v, a, u = xs[:nv], xs[nv:2 * nv], xs[2 * nv:3 * nv], xs[3 * nv:3 * nv + nh]
        rows = {}
        parts = []

        def part(name, e):
            n0 = sum(x.shape[0] for x in parts)
            parts.append(e)
            rows[name] = (n0, n0 + e.shape[0])

        if nf:
            f = xs[3 * nv + nh:]
            part("dynamics", md.dynamics_forces(p, v, a, u, f))
            if self.problem.mesh.friction == "implicit":
                part("contact", md.contact_residual(p, v, f))
            else:
                part("contact", f - ca.vec(md.contact(p, v).T))
        else:
            part("dynamics", md.dynamics(p, v, a, u))
        part("Tdp", T * md.kinematics(p, v))
        part("Ta", T * a)
        sel = self._clearance_rows()
        if len(sel):
            part("clearance", md.clearance(p)[[int(i) for i in sel]])
        lim = self.problem.limits
        feet = {}  # sole heights of the contact-timing limits: name -> foot
        if self.mirrored:
            if lim.swing_clearance > 0:
                feet["swing"] = self.swing_foot()
            if lim.stance_height is not None:
                feet["stance"] = self.leading_foot()
        elif lim.swing_clearance > 0 or lim.stance_height is not None:
            # the full cycle: both feet swing and stand, one in each half
            feet["sole_lead"] = self.leading_foot()
            feet["sole_swing"] = self.swing_foot()
        for name, foot in feet.items():
            pts = np.nonzero(md.contact_foot == foot)[0]
            r = ca.DM(md.dyn.cp_radius[md.contact_index[pts]])
            part(name, md.contact_points(p, ca.DM.zeros(nv))[0][[int(i) for i in pts], 2] - r)
        if lim.foot_gap is not None and len(md.contact_feet) == 2:
            # every left sole point's y minus every right one's (radii off): the gap between the feet
            y = md.contact_points(p, ca.DM.zeros(nv))[0][:, 1]
            rad = md.dyn.cp_radius[md.contact_index]
            left = np.nonzero(md.contact_foot == md.left_foot)[0]
            right = np.nonzero(md.contact_foot != md.left_foot)[0]
            part("foot_gap", ca.vertcat(*[y[int(i)] - rad[i] - y[int(j)] - rad[j] for i in left for j in right]))
        self.q_rows = rows
        Q = ca.vertcat(*parts)
        xT = ca.vertcat(xs, T)
        lam = ca.SX.sym("mu", Q.shape[0])
        self._qfun = ca.Function("Q", [xs, T], [Q])
        self._qjac = ca.Function("Q_jac", [xs, T], [ca.jacobian(Q, xT)])
        self._qhess = ca.Function("Q_hess", [xs, T, lam], [ca.triu(ca.hessian(ca.dot(lam, Q), xT)[0])])
        return self._qfun

    def _constraints(self, T, P, V, A, U, F, Q):
        """the constraints as expressions of the variables and the point function's values
        ``Q`` (one column per dynamics point); linear in both. Returns (g, lbg, ubg, scale, names)"""
        pr, md, S, M = self.problem, self.model, self.scheme, self.mirror
        nv = md.nv
        r = self.q_rows
        all_dyn = S.ndyn == S.points
        g, lbg, ubg, gscale, gname = [], [], [], [], []

        def add(name, expr, scale, lo=0.0, hi=0.0):
            expr = ca.vec(expr)
            n = expr.shape[0]
            sc = np.full(n, float(scale)) if np.ndim(scale) == 0 else np.tile(np.asarray(scale, dtype=float), n // len(scale))
            g.append(expr)
            lbg.append(np.broadcast_to(lo, (n,)).astype(float))
            ubg.append(np.broadcast_to(hi, (n,)).astype(float))
            gscale.append(sc)
            gname.extend([name] * n)

        add("dynamics", Q[r["dynamics"][0]:r["dynamics"][1], :], self.force_scale)
        if "contact" in r:
            add("contact", Q[r["contact"][0]:r["contact"][1], :], self.f_scale)
        # h f = (T dp/dt) / N
        add("defect_p", S.defects(P, Q[r["Tdp"][0]:r["Tdp"][1], :], 1.0 / S.N), self.p_scale)
        add("defect_v", S.defects(V, Q[r["Ta"][0]:r["Ta"][1], :], 1.0 / S.N), self.v_scale)
        ex = np.zeros(nv)
        ex[0], ex[1] = self.velocity
        kind = "mirror" if self.mirrored else "periodic"
        add(f"{kind}_p", ca.mtimes(ca.DM(M.matrix_p()), P[:, 0]) + ca.DM(ex) * T - P[:, -1], self.p_scale)
        add(f"{kind}_v", ca.mtimes(ca.DM(M.matrix_v()), V[:, 0]) - V[:, -1], self.v_scale)
        if all_dyn:
            add(f"{kind}_u", ca.mtimes(ca.DM(M.matrix_u()), U[:, 0]) - U[:, -1], self.u_scale)
        if not self.mirrored:  # the mean heading (quadrature over the cycle) is the x axis
            add("heading", ca.mtimes(P[3, :], ca.DM(S.weights_all)), self.p_scale[3])
        c0, c1 = r.get("clearance", (0, 0))
        if c1 > c0:
            lo = max(pr.limits.clearance, md.cutoff)
            add("clearance", Q[c0:c1, :], 0.1, lo, np.inf)
        lim = pr.limits
        if "foot_gap" in r:
            add("foot_gap", Q[r["foot_gap"][0]:r["foot_gap"][1], :], 0.1, lim.foot_gap, np.inf)
        if self.mirrored:
            for name, (t0, t1), lo, hi in (("swing", lim.swing_window, lim.swing_clearance, np.inf),
                                           ("stance", lim.stance_window, -np.inf, lim.stance_height)):
                cols = [j for j, i in enumerate(S.dyn) if t0 <= S.tau[i] <= t1]
                if name in r and cols:
                    add(name, Q[r[name][0]:r[name][1], cols], 0.1, lo, hi)
            return g, lbg, ubg, gscale, gname
        # the full cycle: in the second half the feet change roles; the middle point is the end
        # of the first half and the start of the second
        for name, (t0, t1), lo, hi, on in (
                ("swing", lim.swing_window, lim.swing_clearance, np.inf, lim.swing_clearance > 0),
                ("stance", lim.stance_window, -np.inf, lim.stance_height, lim.stance_height is not None)):
            if not on:
                continue
            for h in range(2):
                part = ("sole_swing", "sole_lead")[h] if name == "swing" else ("sole_lead", "sole_swing")[h]
                cols = [j for j, i in enumerate(S.dyn) if h <= 2 * S.tau[i] <= h + 1 and t0 <= 2 * S.tau[i] - h <= t1]
                if cols:
                    add(name, Q[r[part][0]:r[part][1], cols], 0.1, lo, hi)
        return g, lbg, ubg, gscale, gname

    def _build(self):
        pr, md, S, M = self.problem, self.model, self.scheme, self.mirror
        nv, nh = md.nv, md.nh
        ni = 3 * nv + nh
        self.point_function()
        nQ = self._qfun.size1_out(0)
        dyn = list(S.dyn)
        all_dyn = len(dyn) == S.points
        assert all_dyn or dyn == list(range(dyn[0], S.points))

        # symbolic linear structure: g = L x + E vec(Q) + g0
        xs = ca.MX.sym("x", self.nz)
        Qs = ca.MX.sym("Q", nQ, S.ndyn)
        g_l, lbg, ubg, gscale, gname = self._constraints(*self.unpack(xs), Qs)
        g_l = ca.vertcat(*g_l)
        self.g_names = np.array(gname)
        self.g_scale = np.concatenate(gscale)
        self.lbg = np.concatenate(lbg) / self.g_scale
        self.ubg = np.concatenate(ubg) / self.g_scale
        self.ng = g_l.shape[0]
        lin = ca.Function("glin", [xs, Qs], [g_l, ca.jacobian(g_l, xs), ca.jacobian(g_l, ca.vec(Qs))])
        g0, L, E = lin(np.zeros(self.nz), np.zeros((nQ, S.ndyn)))
        Dg = ca.diag(ca.DM(1.0 / self.g_scale))
        Ds = ca.diag(ca.DM(self.scale))
        self._L = ca.sparsify(ca.mtimes([Dg, L, Ds]))
        self._E = ca.sparsify(ca.mtimes(Dg, E))
        self._g0 = ca.DM(g0) / ca.DM(self.g_scale)

        # the variables and the point function at every dynamics point
        z = ca.MX.sym("z", self.nz)
        x = ca.DM(self.center) + ca.DM(self.scale) * z
        T, P, V, A, U, F = self.unpack(x)
        Pd = P if all_dyn else P[:, dyn[0]:]
        Vd = V if all_dyn else V[:, dyn[0]:]
        Xin = ca.vertcat(Pd, Vd, A, U, F)
        mode = ("thread", pr.solver.threads) if pr.solver.threads > 1 else ("serial",)
        Qm = self._qfun.map(S.ndyn, *mode)
        Q = Qm(Xin, T)
        # L x = L Ds z + L c: the centre folds into the constant
        gc = lin(self.center, np.zeros((nQ, S.ndyn)))[0]
        self._g0 = ca.DM(gc) / ca.DM(self.g_scale)
        g = ca.mtimes(self._L, z) + ca.mtimes(self._E, ca.vec(Q)) + self._g0

        # selection of each point's inputs [x_pt; T] from z (with the variable scaling)
        nf = self.blocks["F"].rows
        ni = ni + nf
        idx = np.zeros((ni + 1, S.ndyn), dtype=int)
        bP, bV, bA, bU, bF = (self.blocks[k] for k in ("P", "V", "A", "U", "F"))
        for j, i in enumerate(dyn):
            idx[:nv, j] = bP.offset + nv * i + np.arange(nv)
            idx[nv:2 * nv, j] = bV.offset + nv * i + np.arange(nv)
            idx[2 * nv:3 * nv, j] = bA.offset + nv * j + np.arange(nv)
            idx[3 * nv:3 * nv + nh, j] = bU.offset + nh * j + np.arange(nh)
            idx[3 * nv + nh:ni, j] = bF.offset + nf * j + np.arange(nf)
            idx[ni, j] = self.blocks["T"].offset
        flat = idx.reshape(-1, order="F")
        sel = ca.DM.triplet(list(range(len(flat))), [int(k) for k in flat], ca.DM(self.scale[flat]),
                            len(flat), self.nz)
        self._sel = sel

        # Jacobian of the constraints: L + E blockdiag(dQ/d[x;T]) sel
        Jm = self._qjac.map(S.ndyn, *mode)(Xin, T)
        sp1 = self._qjac.sparsity_out(0)
        Jbd = ca.MX(ca.diagcat(*[ca.DM(sp1, 1.0)] * S.ndyn).sparsity(), Jm.nz[:])
        jac = self._L + ca.mtimes(self._E, ca.mtimes(Jbd, sel))
        self._jac_fn = ca.Function("jac_g", [z, ca.MX.sym("p", 0)], [g, jac], ["x", "p"], ["g", "jac_g_x"])

        # objective
        J, terms = self._objective(T, P, V, A, U, Pd, Vd, F)
        self.terms = terms
        self.term_fn = ca.Function("terms", [z], [ca.vertcat(*terms.values())]) if terms else None

        # Hessian of the Lagrangian: sigma H_f + sel' blockdiag(hess(mu_pt . Q_pt)) sel
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.ng)
        mu = ca.reshape(ca.mtimes(self._E.T, lam_g), nQ, S.ndyn)
        Hm = self._qhess.map(S.ndyn, *mode)(Xin, T, mu)
        sp2 = self._qhess.sparsity_out(0)
        Hbd = ca.MX(ca.diagcat(*[ca.DM(sp2, 1.0)] * S.ndyn).sparsity(), Hm.nz[:])
        Hbd = Hbd + ca.triu(Hbd, False).T  # full symmetric blocks
        Hg = ca.mtimes([sel.T, Hbd, sel])
        Hf = ca.hessian(J, z)[0]
        H = ca.triu(lam_f * Hf + Hg)
        self._hess_fn = ca.Function("hess_lag", [z, ca.MX.sym("p", 0), lam_f, lam_g], [H],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self.nlp = {"x": z, "f": J, "g": g}
        self.g_fn = ca.Function("g", [z], [g])

    def _objective(self, T, P, V, A, U, Pd, Vd, F=None):
        pr, S, M = self.problem, self.scheme, self.mirror
        nv = self.model.nv
        dyn = list(S.dyn)
        all_dyn = len(dyn) == S.points
        c = pr.cost
        w = ca.DM(S.weights).T  # (1, ndyn)
        us = c.torque_scale
        terms = {}
        if c.effort:
            mean_u2 = ca.mtimes(w, ca.sum1((U / us) ** 2).T)
            speed = pr.travel_speed()
            terms["effort"] = mean_u2 / speed if speed > 0 else mean_u2
        if c.smoothness:
            dU = U[:, 1:] - U[:, :-1]
            dtau = np.diff(S.tau[dyn])
            if not all_dyn:  # across the mirror boundary
                dU = ca.horzcat(dU, U[:, 0] - ca.mtimes(ca.DM(M.matrix_u()), U[:, -1]))
                dtau = np.append(dtau, S.tau[dyn[0]] + 1.0 - S.tau[dyn[-1]])
            rate2 = ca.sum1((dU / us) ** 2) / ca.DM(dtau ** 2).T  # (du/dtau)^2 / us^2
            terms["smoothness"] = ca.mtimes(rate2, ca.DM(dtau)) / T ** 2
        if c.force_smoothness and F is not None and F.shape[0] > 0:
            W = self.model.total_mass * 9.81
            dF = (F[:, 1:] - F[:, :-1]) / (W / 0.1)
            dtau = np.diff(S.tau[dyn])
            rate2 = ca.sum1(dF ** 2) / ca.DM(dtau ** 2).T
            terms["force_smoothness"] = ca.mtimes(rate2, ca.DM(dtau)) / T ** 2
        if c.tracking:
            if self.clip is None:
                raise ValueError(f"{pr.source}: cost.tracking needs a clip (warm_start.source: clip)")
            Pref = self.reference_points()[:, dyn]
            wt = np.zeros(nv)
            wt[6:] = 1.0
            wt[2] = 100.0
            wt[4:6] = 1.0
            err = (Pd - ca.DM(Pref)) ** 2
            terms["tracking"] = ca.mtimes(w, ca.mtimes(ca.DM(wt).T, err).T)
        if c.foot_switch:
            if self.segments == 1:
                t_since = ca.DM(S.tau[dyn]).T * T
            else:  # the time since the start of each half cycle
                x = S.tau[dyn] * self.segments
                t_since = ca.DM(x - np.maximum(np.ceil(x) - 1, 0)).T * (T / self.segments)
            terms["foot_switch"] = ca.mtimes(w, smooth_clamp01(t_since / 4 - 0.3).T)
        if c.energy:
            power = ca.sum1(ca.sqrt((U * Vd[6:, :]) ** 2 + 1.0))
            terms["energy"] = ca.mtimes(w, smooth_clamp01(power / 3000 - 0.05).T)
        if c.period:
            Th = T if self.segments == 1 else T / self.segments
            terms["period"] = (Th / self.clip_half_period() - 1) ** 2
        J = 0
        for k, t in terms.items():
            J = J + getattr(c, k) * t
        return J, terms

    def leading_foot(self) -> int:
        """index into ``model.contact_feet`` of the foot that leads the half cycle (carries the
        weight through it): the right one for ``warm_start.start: right_touchdown``, else the
        left one (``GaitModel.left_foot``)"""
        md = self.model
        if len(md.contact_feet) != 2:
            raise ValueError(f"{md.articulation.name}: a gait needs two feet, got {list(md.contact_feet)}")
        return 1 - md.left_foot if self.problem.warm_start.start == "right_touchdown" else md.left_foot

    def swing_foot(self) -> int:
        """the other foot: the one that swings through the half cycle"""
        return 1 - self.leading_foot()

    def _clearance_rows(self) -> np.ndarray:
        """clearance points worth constraining: not on a contact body, within 0.35 m of the
        ground at rest (the rest are checked after the solve)"""
        md = self.model
        art = md.articulation
        pz = np.array(md.clearance(np.concatenate([art.rest_q()[:3], np.zeros(3), np.zeros(md.nh)]))).ravel()
        body = md.dyn.cp_body[md.clearance_index]
        on_contact_body = np.isin(body, md.contact_body)
        return np.nonzero((~on_contact_body) & (pz < 0.35))[0]

    def reference_points(self) -> np.ndarray:
        """the clip's OCP coordinates at the points' phases, (nv, points) (root x scaled to the
        problem's speed)"""
        S = self.scheme
        c = self.clip
        th = self.clip_half_period()
        t = self.clip_start + S.tau * (th * self.segments)
        p = c.p(t)
        p[:, 0] -= p[0, 0]
        p[:, 1] -= np.mean(c.p(np.linspace(0, c.period, 50, endpoint=False))[:, 1])
        return p.T

    # ------------------------------------------------------------------ solve
    def _wall_budget(self) -> float:
        """IPOPT's max_wall_time for the next call: what is left before ``deadline``"""
        deadline = getattr(self, "deadline", None)
        if deadline is None:
            return float(self.problem.solver.max_seconds)
        import time

        return max(1.0, float(deadline - time.perf_counter()))

    def solver_options(self, hessian: str | None = None) -> dict:
        s = self.problem.solver
        hessian = hessian or s.hessian
        o = {
            "ipopt.linear_solver": "mumps",
            "ipopt.hessian_approximation": hessian,
            "ipopt.max_iter": s.max_iter,
            "ipopt.tol": s.tol,
            "ipopt.constr_viol_tol": s.constr_viol_tol,
            "ipopt.acceptable_iter": s.acceptable_iter,
            "ipopt.mu_strategy": s.mu_strategy,
            "ipopt.mu_init": s.mu_init,
            "ipopt.mumps_pivot_order": s.linear_solver_ordering,
            "ipopt.print_level": s.print_level,
            "ipopt.max_wall_time": self._wall_budget(),
            "ipopt.sb": "yes",
            "print_time": False,
            "jac_g": self._jac_fn,
        }
        if hessian == "exact":
            o["hess_lag"] = self._hess_fn
        else:
            o["ipopt.limited_memory_max_history"] = 20
        o.update({f"ipopt.{k}": v for k, v in {**s.ipopt, **self.extra_ipopt}.items()})
        return o

    def solve(self, x0: np.ndarray, log=None, lam_g0=None, lam_x0=None, plan=None) -> GaitSolution:
        """solve from the unscaled initial guess ``x0`` (see :meth:`pack`).

        With ``solver.hessian: exact`` and ``solver.lbfgs_iterations > 0`` the solve has two
        phases: that many iterations with the L-BFGS Hessian (positive definite, robust far
        from a solution), then the exact Hessian from there (primal-dual warm start,
        quadratic convergence). The report sums both."""
        s = self.problem.solver
        z = self.to_z(x0)
        phases = []
        lam_g, lam_x = lam_g0, lam_x0
        t_setup = 0.0
        if plan is None:
            plan = [(s.hessian, s.max_iter)]
            if s.hessian == "exact" and s.lbfgs_iterations > 0:
                plan = [("limited-memory", s.lbfgs_iterations), ("exact", s.max_iter)]
        for k, (hess, iters) in enumerate(plan):
            t0 = time.perf_counter()
            opts = self.solver_options(hess)
            opts["ipopt.max_iter"] = int(iters)
            if lam_g is not None:
                opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": s.warm_mu_init,
                             "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_bound_frac": 1e-9,
                             "ipopt.warm_start_slack_bound_push": 1e-9, "ipopt.warm_start_slack_bound_frac": 1e-9,
                             "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_strategy": "monotone"})
            solver = ca.nlpsol("gait", "ipopt", self.nlp, opts)
            t_setup += time.perf_counter() - t0
            args = dict(x0=z, lbx=self.z_lb, ubx=self.z_ub, lbg=self.lbg, ubg=self.ubg)
            if lam_g is not None:
                args.update(lam_g0=lam_g, lam_x0=lam_x)
            t1, c1 = time.perf_counter(), time.process_time()
            res = solver(**args)
            wall, cpu = time.perf_counter() - t1, time.process_time() - c1
            st = dict(solver.stats())
            st["_wall"] = wall
            st["_cpu"] = cpu
            st["_hessian"] = hess
            phases.append(st)
            z = np.array(res["x"]).ravel()
            lam_g, lam_x = np.array(res["lam_g"]).ravel(), np.array(res["lam_x"]).ravel()
            if log:
                log(f"  phase {k + 1} ({hess} Hessian): {st.get('return_status')}, {st.get('iter_count')} iterations, "
                    f"{wall:.1f} s")
        x = self.to_x(z)
        report = self._report(phases, z, x, t_setup)
        return self.solution(x, report, z=z, lam_g=lam_g, lam_x=lam_x)

    def solution(self, x: np.ndarray, report: dict | None = None, **kw) -> GaitSolution:
        """a GaitSolution of the unscaled variables ``x``"""
        T, P, V, A, U, F = self.unpack(x)
        S = self.scheme
        dyn = list(S.dyn)
        G = np.array(self.model.kinematics.map(S.ndyn)(P[:, dyn], V[:, dyn]))
        if F.shape[0] == 0:  # forces inside the dynamics: the model's at the points
            f = self.model.contact.map(S.ndyn)(P[:, dyn], V[:, dyn])  # (nc, 3 ndyn)
            F = np.array(f).reshape(self.model.nc, 3, S.ndyn, order="F").transpose(1, 0, 2)
            F = F.transpose(1, 0, 2).reshape(3 * self.model.nc, S.ndyn)
        return GaitSolution(problem=self.problem, scheme=S, T=T / self.segments, tau=S.tau.copy(), P=P, V=V, A=A,
                            U=U, G=G, F=F, report=report or {}, segments=self.segments, **kw)

    def _report(self, phases, z, x, t_setup) -> dict:
        st = phases[-1]
        g = np.array(self.g_fn(z)).ravel()
        viol_scaled = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
        viol = viol_scaled * self.g_scale
        by = {}
        for name in dict.fromkeys(self.g_names):
            sel = self.g_names == name
            by[name] = float(viol[sel].max()) if np.any(sel) else 0.0
        bviol = float(np.max(np.maximum(np.maximum(self.x_lb - x, x - self.x_ub), 0.0)))
        fe = {k: float(sum(p.get(f"t_wall_nlp_{k}", 0.0) for p in phases))
              for k in ("f", "g", "grad_f", "jac_g", "hess_l")}
        total = float(sum(p.get("t_wall_total", p["_wall"]) for p in phases))
        cpu = float(sum(p["_cpu"] for p in phases))
        terms = {}
        if self.term_fn is not None:
            vals = np.array(self.term_fn(z)).ravel()
            terms = {k: float(v) for k, v in zip(self.terms, vals)}
        iters = int(sum(p.get("iter_count", 0) for p in phases))
        obj = None
        if st.get("iterations"):
            obj = float(st["iterations"]["obj"][-1])
        return {
            "status": st.get("return_status", "?"),
            "success": bool(st.get("success", False)),
            "iterations": iters,
            "seconds": round(total, 3),
            "cpu_seconds": round(cpu, 3),
            "phases": [{"hessian": p["_hessian"], "status": p.get("return_status"), "iterations": p.get("iter_count"),
                        "seconds": round(float(p.get("t_wall_total", p["_wall"])), 3)} for p in phases],
            "setup_seconds": round(t_setup + self.t_build, 3),
            "function_evaluation_seconds": {k: round(v, 3) for k, v in fe.items()},
            "function_evaluation_share": round(sum(fe.values()) / total, 3) if total > 0 else None,
            "max_constraint_violation": float(viol.max()) if len(viol) else 0.0,
            "max_constraint_violation_scaled": float(viol_scaled.max()) if len(viol) else 0.0,
            "max_constraint_violation_by_kind": by,
            "max_bound_violation": bviol,
            "objective": obj,
            "cost_terms": terms,
            "variables": int(self.nz),
            "constraints": int(self.ng),
            "method": self.scheme.method,
            "intervals": self.scheme.N,
            "hessian": self.problem.solver.hessian,
            "symmetry": "mirror" if self.mirrored else "none",
            "velocity_m_s": [float(v) for v in self.velocity],
        }
