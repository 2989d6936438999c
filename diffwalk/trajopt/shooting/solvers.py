"""Optimisers of a :class:`~diffwalk.trajopt.shooting.transcription.Transcription`.

``alm`` (default)
    The method of multipliers: each subproblem minimises the augmented Lagrangian
    ``f + lam.d + rho/2 |d|^2 + (|max(0, mu + rho g)|^2 - |mu|^2) / (2 rho)`` with nlopt's
    L-BFGS within the control bounds; one forward and one backward pass through the simulator
    per evaluation, however many defects there are. Multipliers are updated after each
    subproblem, the penalty grows when the violation did not fall by a quarter.
``lbfgs``
    nlopt L-BFGS on ``f + penalty/2 (|d|^2 + |max(0, g)|^2)`` (a fixed penalty).
``adam``
    torch Adam on the same penalty form, projected onto the bounds.
``mma``, ``slsqp``, ``auglag``
    nlopt's constrained algorithms (MMA: the defects as |d| <= defect_tol; SLSQP and AUGLAG
    with equality constraints, AUGLAG's subproblems by L-BFGS). They need the constraint
    Jacobian: one backward pass per state component and inequality row
    (:meth:`Transcription.jacobian`).

Every solver stops at ``max_iter`` evaluations or ``max_seconds``; the best point found
(least violation, then least objective) is returned with a history of (evaluation, seconds,
objective, largest violation).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch


class _Budget(Exception):
    pass


class _Tracker:
    """evaluation counting, history, the best point and the wall-clock budget"""

    def __init__(self, tr, solver, log, tick=None):
        self.tr = tr
        self.s = solver
        self.log = log or (lambda m: None)
        self.t0 = time.perf_counter()
        self.history = []
        self.best = None  # (key, f, violation, x): least violation (down to defect_tol), then f
        self.best_exact = None  # (f, x): the least f without defects (a motion its controls make open loop)
        self.n = 0
        self.tick = tick

    def elapsed(self):
        return time.perf_counter() - self.t0

    def left(self):
        return self.s.max_seconds - self.elapsed()

    def record(self, x, res):
        self.n += 1
        viol = violation(res)
        self.history.append((self.n, round(self.elapsed(), 3), res["f"], viol))
        key = (max(viol, self.s.defect_tol), res["f"])
        if self.best is None or key < self.best[0]:
            self.best = (key, res["f"], viol, np.array(x, copy=True))
        if viol <= 1e-9 and (self.best_exact is None or res["f"] < self.best_exact[0]):
            self.best_exact = (res["f"], np.array(x, copy=True))
        if self.tick:
            self.tick(self.n, res["f"], viol)

    def over(self):
        return self.n >= self.s.max_iter or self.left() <= 0


def violation(res) -> float:
    v = 0.0
    if len(res["eq"]):
        v = max(v, float(np.abs(res["eq"]).max()))
    if len(res["ineq"]):
        v = max(v, float(np.maximum(res["ineq"], 0).max()))
    return v


def _clip(tr, x):
    return np.clip(x, tr.lower, tr.upper)


def _nlopt_bounds(opt, tr):
    opt.set_lower_bounds(np.where(np.isfinite(tr.lower), tr.lower, -1e30))
    opt.set_upper_bounds(np.where(np.isfinite(tr.upper), tr.upper, 1e30))


def _lbfgs(tr, trk, x0, combine, maxeval, tol):
    """nlopt L-BFGS of ``combine`` within the bounds from x0; returns (x, nlopt result)"""
    import nlopt

    opt = nlopt.opt(nlopt.LD_LBFGS, tr.n)
    _nlopt_bounds(opt, tr)
    opt.set_vector_storage(trk.s.lbfgs_memory)

    def f(x, grad):
        if trk.over():
            raise _Budget
        res = tr.evaluate(x, combine)
        trk.record(x, res)
        if grad.size:
            grad[:] = res["grad"]
        return res["value"]

    opt.set_min_objective(f)
    opt.set_maxeval(int(maxeval))
    opt.set_ftol_rel(tol)
    if trk.left() > 0:
        opt.set_maxtime(trk.left())
    x = _clip(tr, x0)
    try:
        x = opt.optimize(x)
        status = opt.last_optimize_result()
    except _Budget:
        status = "budget"
    except nlopt.RoundoffLimited:
        status = "roundoff"
    except Exception as e:  # nlopt's generic failure (a line search that found nothing): keep the best point
        status = f"failure: {type(e).__name__} {e}".strip()
        x = trk.best[3] if trk.best is not None else x
    return x, status


def _penalty_combine(rho):
    def combine(out, eq):
        g = out["ineq"]
        return out["f"] + 0.5 * rho * ((eq ** 2).sum() + (torch.relu(g) ** 2).sum())

    return combine


def solve(tr, solver, log=None, tick=None) -> dict:
    """optimise ``tr`` with ``solver`` (a problem's Solver section) from its initial guess"""
    torch.set_num_threads(solver.threads)
    trk = _Tracker(tr, solver, log, tick)
    x0 = _clip(tr, tr.initial_guess())
    algo = solver.algorithm
    info = {}
    if tr.S > 1 and solver.window:
        x0, info["window"] = window_guess(tr, trk, x0)
    if algo == "alm":
        info.update(_alm(tr, trk, x0, solver.window_penalty if "window" in info else solver.penalty))
    elif algo == "lbfgs":
        _, info["status"] = _lbfgs(tr, trk, x0, _penalty_combine(solver.penalty), solver.max_iter, solver.tol)
    elif algo == "adam":
        info.update(_adam(tr, trk, x0))
    else:
        info.update(_nlopt_constrained(tr, trk, x0, algo))
    if tr.S > 1 and trk.best is not None and trk.best[2] > 1e-9:
        # what is returned is a motion the controls make open loop: the best point with its
        # segments put end to end (no defects), or the best point found without defects
        zp = tr.propagate(trk.best[3])
        rp = tr.evaluate(zp)
        info["best_with_defects"] = {"objective": trk.best[1], "max_defect": trk.best[2],
                                     "objective_propagated": rp["f"]}
        cands = [(rp["f"], zp, "propagated")]
        if trk.best_exact is not None:
            cands.append((trk.best_exact[0], trk.best_exact[1], "best without defects"))
        f_, z_, how = min(cands, key=lambda c: c[0])
        trk.best = ((solver.defect_tol, f_), f_, 0.0, z_)
        info["returned"] = how
    _, f, viol, x = trk.best
    final = tr.evaluate(x)
    return {"x": x, "objective": final["f"], "terms": final["terms"], "max_violation": violation(final),
            "max_defect": float(np.abs(final["eq"]).max()) if len(final["eq"]) else 0.0,
            "evaluations": trk.n, "seconds": round(trk.elapsed(), 3), "history": trk.history,
            "algorithm": algo, **info}


def window_guess(tr, trk, z0):
    """the sliding-window initial guess (Solver.window): returns (z, report)"""
    import dataclasses

    from .transcription import Transcription

    s = trk.s
    z = np.array(z0, dtype=float)
    kn = z[:tr.n_ctrl].reshape(tr.K, tr.nc).copy()
    q, qd = tr.start_q.numpy().copy(), tr.start_qd.numpy().copy()
    if tr.free_start:
        x_s0 = z[tr.n_ctrl:tr.n_ctrl + tr.nx] * tr.scale[tr.n_ctrl:tr.n_ctrl + tr.nx]
        q, qd = x_s0[:tr.nq], x_s0[tr.nq:]
    prob = tr.prob.replace(method="shooting", segments=1, periodic=False, **{"start.free": False})
    t0 = time.perf_counter()
    evals = 0
    for k in range(tr.S):
        g0 = k * tr.L
        steps = min(tr.N - g0, s.window * tr.L)
        kk0 = k * tr.ks
        sub_setup = dataclasses.replace(tr.setup, offset=tr.setup.offset + g0, steps=steps,
                                        start_q=np.asarray(q), start_qd=np.asarray(qd))
        sub = Transcription(prob, sub_setup)
        zk = sub.initial_guess()
        zk[:sub.n_ctrl] = kn[kk0:kk0 + sub.K].ravel()
        # each window its share of what is left of the first 80 % of the budget
        share = max(0.5, (0.8 * s.max_seconds - trk.elapsed()) / (tr.S - k))
        base = trk.n + evals
        tick = (lambda n, f, v, base=base: trk.tick(base + n, f, v)) if trk.tick else None
        sub_trk = _Tracker(sub, dataclasses.replace(s, max_seconds=share), None, tick)
        zk, _ = _lbfgs(sub, sub_trk, zk, lambda out, eq: out["f"], s.window_evals, s.tol)
        zk = sub_trk.best[3] if sub_trk.best is not None else zk
        evals += sub_trk.n
        kn[kk0:kk0 + sub.K] = zk[:sub.n_ctrl].reshape(sub.K, sub.nc)
        # keep the first segment's controls; the next window starts where they lead
        z[:tr.n_ctrl] = kn.ravel()
        if k < tr.S - 1:
            z = tr.propagate(z, upto=k + 1)
            j = (k + 1) + (0 if tr.free_start else -1)
            off = tr.n_ctrl + j * tr.nx
            xs = z[off:off + tr.nx] * tr.scale[off:off + tr.nx]
            q, qd = xs[:tr.nq], xs[tr.nq:]
        if trk.left() <= 0:
            break
    r = tr.evaluate(z)
    trk.n += evals  # the windows' evaluations count in the budget and the report
    rep = {"evaluations": evals, "seconds": round(time.perf_counter() - t0, 3), "objective": r["f"],
           "max_violation": violation(r)}
    trk.log(f"  sliding-window guess: objective {r['f']:.5g}, largest defect {violation(r):.2e}, {evals} evaluations, "
            f"{rep['seconds']:.1f} s")
    trk.record(z, r)
    return z, rep


def _alm(tr, trk, x0, rho):
    s = trk.s
    lam = np.zeros(tr.n_eq)
    mu = np.zeros(tr.n_in)
    x = x0
    prev = math.inf
    outer = []
    status = "max outer iterations"
    for k in range(s.outer_iter):
        lam_t, mu_t = torch.as_tensor(lam), torch.as_tensor(mu)

        def combine(out, eq, lam_t=lam_t, mu_t=mu_t, rho=rho):
            g = out["ineq"]
            val = out["f"] + (lam_t * eq).sum() + 0.5 * rho * (eq ** 2).sum()
            if len(g):
                val = val + ((torch.relu(mu_t + rho * g) ** 2).sum() - (mu_t ** 2).sum()) / (2 * rho)
            return val

        x, st = _lbfgs(tr, trk, x, combine, s.inner_iter, s.tol)
        res = tr.evaluate(x)
        viol = violation(res)
        outer.append({"iteration": k + 1, "rho": rho, "objective": res["f"], "max_violation": viol,
                      "evaluations": trk.n, "subproblem": str(st)})
        trk.log(f"  alm {k + 1}: objective {res['f']:.5g}, largest violation {viol:.2e}, rho {rho:.3g}, "
                f"{trk.n} evaluations, {trk.elapsed():.1f} s")
        if st == "budget" or trk.over():
            status = "budget"
            break
        lam = lam + rho * res["eq"]
        if tr.n_in:
            mu = np.maximum(0.0, mu + rho * res["ineq"])
        if viol <= s.defect_tol and k > 0 and abs(outer[-2]["objective"] - res["f"]) <= 1e-4 * max(1.0, abs(res["f"])):
            status = "converged"
            break
        if viol > 0.25 * prev:
            rho *= s.penalty_growth
        prev = viol
    return {"status": status, "outer": outer}


def _adam(tr, trk, x0):
    s = trk.s
    combine = _penalty_combine(s.penalty)
    x = torch.tensor(x0, requires_grad=False)
    m = torch.zeros_like(x)
    v = torch.zeros_like(x)
    b1, b2, eps = 0.9, 0.999, 1e-8
    lo, hi = torch.as_tensor(tr.lower), torch.as_tensor(tr.upper)
    t = 0
    while not trk.over():
        res = tr.evaluate(x.numpy(), combine)
        trk.record(x.numpy(), res)
        g = torch.as_tensor(res["grad"])
        t += 1
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        x = x - s.adam_lr * (m / (1 - b1 ** t)) / (torch.sqrt(v / (1 - b2 ** t)) + eps)
        x = torch.maximum(torch.minimum(x, hi), lo)
    return {"status": "budget"}


def _nlopt_constrained(tr, trk, x0, algo):
    import nlopt

    s = trk.s
    code = {"mma": nlopt.LD_MMA, "slsqp": nlopt.LD_SLSQP, "auglag": nlopt.AUGLAG}[algo]
    opt = nlopt.opt(code, tr.n)
    if algo == "auglag":
        local = nlopt.opt(nlopt.LD_LBFGS, tr.n)
        local.set_ftol_rel(s.tol)
        local.set_vector_storage(s.lbfgs_memory)
        opt.set_local_optimizer(local)
    _nlopt_bounds(opt, tr)
    cache = {}

    def jac(x):
        key = x.tobytes()
        if key not in cache:
            if trk.over():
                raise _Budget
            cache.clear()
            cache[key] = tr.jacobian(x)
        return cache[key]

    def f(x, grad):
        if trk.over():
            raise _Budget
        res = tr.evaluate(x, lambda out, eq: out["f"])
        trk.record(x, res)
        if grad.size:
            grad[:] = res["grad"]
        return res["f"]

    opt.set_min_objective(f)
    tol = s.defect_tol
    def rows(part):
        """an nlopt mconstraint of the Jacobian's rows: eq, -eq (|d| <= tol as MMA needs) or ineq"""
        def c(result, x, grad):
            eq, J, g, Jg = jac(x)
            v, D = {"eq": (eq, J), "-eq": (-eq, -J), "ineq": (g, Jg)}[part]
            result[:] = v - (tol if algo == "mma" and part != "ineq" else 0.0)
            if grad.size:
                grad[:] = D
        return c

    if tr.n_eq and algo == "mma":  # MMA takes inequalities only
        opt.add_inequality_mconstraint(rows("eq"), np.zeros(tr.n_eq))
        opt.add_inequality_mconstraint(rows("-eq"), np.zeros(tr.n_eq))
    elif tr.n_eq:
        opt.add_equality_mconstraint(rows("eq"), np.full(tr.n_eq, tol))
    if tr.n_in:
        opt.add_inequality_mconstraint(rows("ineq"), np.full(tr.n_in, tol))
    opt.set_maxeval(s.max_iter)
    opt.set_ftol_rel(s.tol)
    if trk.left() > 0:
        opt.set_maxtime(trk.left())
    try:
        opt.optimize(x0)
        status = str(opt.last_optimize_result())
    except _Budget:
        status = "budget"
    except nlopt.RoundoffLimited:
        status = "roundoff"
    except Exception as e:  # nlopt's generic failure: the best point is kept
        status = f"failure: {type(e).__name__} {e}".strip()
    return {"status": status, "jacobian_backward_passes": tr.backward_passes}
