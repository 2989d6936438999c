"""Planar five-link biped walking: the calibration problem of the trajectory optimizer.

Run it with::

    .venv/bin/python examples/example_biped5.py            # solve, print, write biped5.png
    .venv/bin/python examples/example_biped5.py --test     # headless, checks the result
    .venv/bin/python examples/example_biped5.py --method hermite_simpson --intervals 15

The classic direct-collocation example of Kelly (2017), "An Introduction to Trajectory
Optimization: How to Do Your Own Direct Collocation", SIAM Review 59(4), section 7 and
appendix: the five-link biped with RABBIT's parameters (Westervelt, Grizzle and Koditschek
2003; tibia 3.2 kg / 0.4 m, femur 6.8 kg / 0.4 m, torso 20 kg / 0.625 m), point feet, one
single-stance step of ``T = 0.7 s`` and step length ``D = 0.5 m`` ended by an impulsive heel
strike that swaps the legs (the periodicity constraint), torques bounded by 100 N m, knees
that do not hyperextend, the swing foot above the ground, cost = the integral of the
squared torques. Kelly reports that it solves in about one second (trapezoidal collocation).

The model is its own small CasADi model (absolute link angles from the vertical, as in
Kelly's derivation), not the Warp simulator's: the example calibrates the solver set-up
(trapezoidal or Hermite-Simpson collocation, IPOPT with MUMPS, exact Hessian) against a
published problem and time. It prints the solve time beside the published ~1 s.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import casadi as ca
import numpy as np

PUBLISHED_SECONDS = 1.0
"""Kelly (2017): the five-link biped solves in about a second"""


class Biped5:
    """The model, the collocation problem, its solution and plots (Newton-style example class:
    ``step`` solves, ``render`` plots, ``check_grad`` checks the model, ``test_final`` asserts)."""

    # RABBIT (Westervelt et al. 2003), as in Kelly (2017)
    m = np.array([3.2, 6.8, 20.0, 6.8, 3.2])
    """link masses: stance tibia, stance femur, torso, swing femur, swing tibia [kg]"""
    I = np.array([0.93, 1.08, 2.22, 1.08, 0.93])
    """moments of inertia about the link centres of mass [kg m^2]"""
    l = np.array([0.4, 0.4, 0.625, 0.4, 0.4])
    """link lengths [m]"""
    c = np.array([0.128, 0.163, 0.2, 0.163, 0.128])
    """distance from the link's joint (knee, hip, shoulder, hip, knee) to its centre of mass [m]"""
    g = 9.81
    step_time = 0.7
    step_length = 0.5
    u_max = 100.0

    def __init__(self, method: str = "trapezoidal", intervals: int = 25):
        if method not in ("trapezoidal", "hermite_simpson"):
            raise ValueError(f"method must be trapezoidal or hermite_simpson, got {method!r}")
        self.method, self.N = method, int(intervals)
        self._model()
        self.result = None

    # ------------------------------------------------------------------------------ model
    def _points(self, q, base=(0.0, 0.0)):
        """joint positions P1..P5 and centres of mass G1..G5 (2-vectors) for absolute angles q"""
        def e(a):  # unit vector at angle a from the vertical (positive: leaning back, -x)
            return ca.vertcat(-ca.sin(a), ca.cos(a))

        l, c = self.l, self.c
        P0 = ca.vertcat(base[0], base[1])
        P1 = P0 + l[0] * e(q[0])
        P2 = P1 + l[1] * e(q[1])
        P3 = P2 + l[2] * e(q[2])
        P4 = P2 - l[3] * e(q[3])
        P5 = P4 - l[4] * e(q[4])
        G = [P1 - c[0] * e(q[0]), P2 - c[1] * e(q[1]), P3 - c[2] * e(q[2]), P2 - c[3] * e(q[3]),
             P4 - c[4] * e(q[4])]
        return [P1, P2, P3, P4, P5], G

    def _model(self):
        SX = ca.SX
        q, dq, ddq, u = SX.sym("q", 5), SX.sym("dq", 5), SX.sym("ddq", 5), SX.sym("u", 5)
        # Lagrangian with the stance foot pinned at the origin
        P, G = self._points(q)
        vG = [ca.jtimes(Gi, q, dq) for Gi in G]
        KE = sum(0.5 * self.m[i] * ca.dot(vG[i], vG[i]) + 0.5 * self.I[i] * dq[i] ** 2 for i in range(5))
        PE = sum(self.m[i] * self.g * G[i][1] for i in range(5))
        M = ca.hessian(KE, dq)[0]
        p_mom = ca.gradient(KE, dq)
        bias = ca.jtimes(p_mom, q, dq) - ca.gradient(KE - PE, q)
        # joint torques: u1 ground->stance tibia, u2 tibia->femur, u3 femur->torso,
        # u4 torso->swing femur, u5 swing femur->swing tibia (power = sum u_j * relative rate)
        Q = ca.vertcat(u[0] - u[1], u[1] - u[2], u[2] - u[3], u[3] - u[4], u[4])
        self.dynamics_residual = ca.Function("res", [q, dq, ddq, u], [ca.mtimes(M, ddq) + bias - Q])
        self.forward = ca.Function("fwd", [q, dq, u], [ca.solve(M, Q - bias)])
        self.energy = ca.Function("energy", [q, dq], [KE + PE])
        self.points = ca.Function("points", [q], [ca.horzcat(*P), ca.horzcat(*G)])
        com = sum(self.m[i] * G[i] for i in range(5)) / self.m.sum()
        self.com = ca.Function("com", [q], [com])
        # heel strike: the floating model (stance foot at x0) hits the ground with the swing
        # foot; an impulse there, none at the old stance foot: [M -J'; J 0] [dq+; F] = [M dq-; 0]
        x0 = SX.sym("x0", 2)
        qe, dqe = ca.vertcat(x0, q), SX.sym("dqe", 7)
        Pe, Ge = self._points(q, (x0[0], x0[1]))
        vGe = [ca.jtimes(Gi, qe, dqe) for Gi in Ge]
        KEe = sum(0.5 * self.m[i] * ca.dot(vGe[i], vGe[i]) + 0.5 * self.I[i] * dqe[2 + i] ** 2 for i in range(5))
        Me = ca.hessian(KEe, dqe)[0]
        J = ca.jacobian(Pe[4], qe)
        K = ca.vertcat(ca.horzcat(Me, -J.T), ca.horzcat(J, SX.zeros(2, 2)))
        rhs = ca.vertcat(ca.mtimes(Me, ca.vertcat(0, 0, dq)), 0, 0)
        sol = ca.solve(K, rhs)
        dq_plus = sol[2:7]
        swap = [4, 3, 2, 1, 0]
        qs = ca.vertcat(*[q[i] for i in swap])
        dqs = ca.vertcat(*[dq_plus[i] for i in swap])
        self.heel_strike = ca.Function("heel_strike", [q, dq], [qs, dqs])

    # ------------------------------------------------------------------------------ problem
    def build(self):
        N, h = self.N, self.step_time / self.N
        hs = self.method == "hermite_simpson"
        npts = 2 * N + 1 if hs else N + 1
        opti = ca.Opti()
        # variables (scaled by their bounds: angles by pi/2, rates by 10, torques by u_max)
        zq, zdq, zu = opti.variable(5, npts), opti.variable(5, npts), opti.variable(5, npts)
        q, dq, u = (np.pi / 2) * zq, 10.0 * zdq, self.u_max * zu
        for z in (zq, zdq, zu):
            opti.subject_to(opti.bounded(-1, ca.vec(z), 1))
        # objective: integral of the squared torques (trapezoid or Simpson quadrature)
        if not hs:
            w = np.full(npts, h)
            w[0] = w[-1] = h / 2
        else:
            w = np.zeros(npts)
            w[0::2] = 2 * h / 6
            w[1::2] = 4 * h / 6
            w[0] = w[-1] = h / 6
        opti.minimize(ca.sum2(ca.sum1(u ** 2) * ca.DM(w).T))
        # dynamics: dq/dt = dq, d dq/dt = forward(q, dq, u)
        F = self.forward.map(npts)
        acc = F(q, dq, u)
        if not hs:
            opti.subject_to(q[:, 1:] - q[:, :-1] == h / 2 * (dq[:, 1:] + dq[:, :-1]))
            opti.subject_to(dq[:, 1:] - dq[:, :-1] == h / 2 * (acc[:, 1:] + acc[:, :-1]))
        else:
            for X, Fx in ((q, dq), (dq, acc)):
                x0, xm, x1 = X[:, 0:-1:2], X[:, 1::2], X[:, 2::2]
                f0, fm, f1 = Fx[:, 0:-1:2], Fx[:, 1::2], Fx[:, 2::2]
                opti.subject_to(xm == (x0 + x1) / 2 + h / 8 * (f0 - f1))
                opti.subject_to(x1 - x0 == h / 6 * (f0 + 4 * fm + f1))
        # path: no knee hyperextension, the swing foot above the ground between the strikes
        opti.subject_to(ca.vec(q[0, :] - q[1, :]) <= 0)
        opti.subject_to(ca.vec(q[4, :] - q[3, :]) <= 0)
        Pm = self.points.map(npts)
        pts = Pm(q)[0]  # (2, 5 npts): P1..P5 of every point
        foot_y = pts[1, 4::5]
        opti.subject_to(ca.vec(foot_y[1:-1]) >= 0)
        # boundary: the swing foot lands a step length ahead; the heel strike maps the end
        # of the step onto its start with the legs swapped (a periodic gait)
        pend = self.points(q[:, -1])[0]
        opti.subject_to(pend[0, 4] == self.step_length)  # x of the swing foot (walking toward +x)
        opti.subject_to(pend[1, 4] == 0)
        qn, dqn = self.heel_strike(q[:, -1], dq[:, -1])
        opti.subject_to(q[:, 0] == qn)
        opti.subject_to(dq[:, 0] == dqn)
        # initial guess (Kelly's): straight lines from a start pose to its heel-strike image
        q0 = np.array([-0.3, 0.7, 0.0, -0.5, -0.6])
        qF = np.array(self.heel_strike(q0, np.zeros(5))[0]).ravel()
        s = np.linspace(0, 1, npts)
        qg = q0[:, None] * (1 - s) + qF[:, None] * s
        opti.set_initial(zq, qg / (np.pi / 2))
        opti.set_initial(zdq, np.tile(((qF - q0) / self.step_time)[:, None], (1, npts)) / 10.0)
        opti.set_initial(zu, 0.0)
        self.opti, self.vars = opti, (q, dq, u)
        self.npts = npts
        # the solver itself (derivatives generated here, not in the timed solve)
        self.solver = ca.nlpsol("biped5", "ipopt", {"x": opti.x, "f": opti.f, "g": opti.g},
                                {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                 "ipopt.linear_solver": "mumps", "ipopt.tol": 1e-8, "expand": True})
        self.x0 = np.array(opti.debug.value(opti.x, opti.initial()))
        self.lbg = np.array(opti.debug.value(opti.lbg))
        self.ubg = np.array(opti.debug.value(opti.ubg))

    def step(self) -> dict:
        """build and solve; returns the result (also in ``self.result``)"""
        t0 = time.perf_counter()
        self.build()
        t_build = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = self.solver(x0=self.x0, lbg=self.lbg, ubg=self.ubg)
        t_solve = time.perf_counter() - t1
        st = self.solver.stats()
        ok = bool(st["success"])
        xs = np.array(res["x"]).ravel()
        xfun = ca.Function("vals", [self.opti.x], list(self.vars))
        q, dq, u = (np.array(v) for v in xfun(xs))
        g = np.array(res["g"]).ravel()
        viol = float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0))) if len(g) else 0.0
        fe = sum(v for k, v in st.items() if k.startswith("t_wall_nlp_"))
        self.result = {
            "method": self.method, "intervals": self.N, "status": st["return_status"], "success": ok,
            "iterations": st["iter_count"], "solve_seconds": round(t_solve, 3), "build_seconds": round(t_build, 3),
            "function_evaluation_share": round(fe / t_solve, 3) if t_solve > 0 else None,
            "published_seconds": PUBLISHED_SECONDS,
            "cost": float(res["f"]), "max_constraint_violation": viol,
            "max_torque_n_m": float(np.abs(u).max()),
        }
        self.q, self.dq, self.u = q, dq, u
        return self.result

    def check_grad(self) -> float:
        """the model against physics: with zero torques the energy is conserved along a short
        simulation (RK4), and the residual form matches the forward dynamics"""
        q = np.array([-0.2, 0.3, 0.05, -0.3, -0.4])
        dq = np.array([0.5, -0.3, 0.1, 0.4, 1.0])
        e0 = float(self.energy(q, dq))
        h = 1e-4
        for _ in range(1000):
            def f(x):
                return np.concatenate([x[5:], np.array(self.forward(x[:5], x[5:], np.zeros(5))).ravel()])
            x = np.concatenate([q, dq])
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            q, dq = x[:5], x[5:]
        drift = abs(float(self.energy(q, dq)) - e0)
        acc = self.forward(q, dq, np.ones(5))
        res = float(np.abs(np.array(self.dynamics_residual(q, dq, acc, np.ones(5)))).max())
        return max(drift, res)

    def render(self, path: str = "biped5.png") -> str:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axs = plt.subplots(1, 3, figsize=(14, 4))
        t = np.linspace(0, self.step_time, self.npts)
        for i in range(5):
            axs[0].plot(t, self.q[i], label=f"q{i + 1}")
            axs[1].plot(t, self.u[i], label=f"u{i + 1}")
        axs[0].set_title("absolute link angles [rad]")
        axs[1].set_title("joint torques [N m]")
        for ax in axs[:2]:
            ax.set_xlabel("t [s]")
            ax.legend(fontsize=7)
        for k in range(0, self.npts, max(self.npts // 8, 1)):
            P = np.array(self.points(self.q[:, k])[0])
            xs = [0, P[0, 0], P[0, 1], P[0, 2]]
            ys = [0, P[1, 0], P[1, 1], P[1, 2]]
            axs[2].plot(xs, ys, "-", color="C0", alpha=0.3 + 0.7 * k / self.npts)
            axs[2].plot([P[0, 1], P[0, 3], P[0, 4]], [P[1, 1], P[1, 3], P[1, 4]], "-", color="C1",
                        alpha=0.3 + 0.7 * k / self.npts)
        axs[2].axhline(0, color="k", lw=0.5)
        axs[2].set_aspect("equal")
        axs[2].set_title("one step (stance leg blue, swing leg orange)")
        fig.suptitle(f"five-link biped, {self.method}, {self.N} intervals: {self.result['solve_seconds']:.2f} s "
                     f"(published ~{PUBLISHED_SECONDS:g} s)")
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path

    def test_final(self) -> None:
        r = self.result
        assert r["success"], f"IPOPT did not succeed: {r['status']}"
        assert r["max_constraint_violation"] <= 1e-6, r
        assert r["max_torque_n_m"] <= self.u_max + 1e-6
        # the gait is periodic: the heel strike maps the last state onto the first
        qn, dqn = self.heel_strike(self.q[:, -1], self.dq[:, -1])
        assert np.allclose(np.array(qn).ravel(), self.q[:, 0], atol=1e-6)
        assert np.allclose(np.array(dqn).ravel(), self.dq[:, 0], atol=1e-6)
        assert self.check_grad() < 1e-6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--test", action="store_true", help="headless: solve, check, print JSON, no plot")
    ap.add_argument("--method", default="trapezoidal", choices=("trapezoidal", "hermite_simpson"))
    ap.add_argument("--intervals", type=int, default=25)
    ap.add_argument("--out", default="biped5.png", help="plot file (not with --test)")
    args = ap.parse_args(argv)
    ex = Biped5(args.method, args.intervals)
    r = ex.step()
    print(f"five-link biped ({r['method']}, {r['intervals']} intervals): IPOPT {r['status']} in {r['iterations']} "
          f"iterations, {r['solve_seconds']:.2f} s (published ~{PUBLISHED_SECONDS:g} s; build {r['build_seconds']:.2f} s); "
          f"cost {r['cost']:.2f} N^2 m^2 s, largest constraint violation {r['max_constraint_violation']:.1e}")
    if args.test:
        ex.test_final()
        print(json.dumps(r))
    else:
        print(f"wrote {ex.render(args.out)}")
    return 0 if r["success"] else 1


if __name__ == "__main__":
    sys.exit(main())
