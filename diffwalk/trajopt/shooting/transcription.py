"""The shooting transcription: optimisation variables -> simulated motion, objective and
constraints, with gradients from the Warp tape.

Variables (one float64 vector ``x``, the optimisers' view):

- the control knots (K, nc): K = ceil(N / hold) for N physics steps, each held ``hold``
  steps; per knot the drive targets of the driven hinges [rad] (and a strength per driven
  joint, or hinge torques / max force);
- multiple shooting: the start state (nq + nv) of every segment but the first, and of the
  first when ``start.free``.

The segments, each a whole number of knots, are simulated side by side as the worlds of one
batched rollout (:class:`diffwalk.sim.torch_bridge.TorchSim`, float64), so a multiple
shooting evaluation costs one segment's length of steps. The defects are the segments' end
states minus the next segments' starts (quaternions normalised, sign-aligned); with
``periodic`` the last segment's end minus the first start moved by the reference's
displacement.

``evaluate(x, seed)`` runs the forward pass and returns the objective, the equality rows
(defects) and the inequality rows (g <= 0), and, given a function of those, its gradient
with respect to ``x`` by one backward pass. ``jacobian(x)`` gives the constraint Jacobian
the constrained nlopt algorithms need: one backward pass per component of the state (the
segments are independent worlds, so one pass gives that row of every segment) and one per
inequality row.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from .terms import QUANTITIES, TERMS, Motion, parse_objective


def _quat_normalized(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([q[..., :3], q[..., 3:7] / q[..., 3:7].norm(dim=-1, keepdim=True), q[..., 7:]], -1)


class Transcription:
    """see the module docstring; ``setup`` is a :class:`diffwalk.trajopt.shooting.setup.Setup`"""

    def __init__(self, prob, setup):
        from ...rewards import Skeleton
        from ...sim.kinematics_op import WarpKinematics
        from ...sim.torch_bridge import TorchSim

        self.prob = prob
        self.setup = setup
        art = self.art = setup.art
        self.model = setup.model
        self.dt = 1.0 / prob.physics_hz
        self.tsim = TorchSim(self.model, substeps=prob.substeps, dt=self.dt)
        self.kin = WarpKinematics(art, dtype=torch.float64)
        self.skeleton = Skeleton.from_articulation(art)
        def bad(key, msg):  # the problem was checked on loading: only a hand-made one gets here
            raise ValueError(f"objective.{key} {msg}")

        self.terms = parse_objective(prob.objective, bad)
        self.N = N = setup.steps
        hold = self.hold = prob.controls.hold
        self.K = K = int(math.ceil(N / hold))
        ks = int(math.ceil(K / prob.segments))
        self.S = S = int(math.ceil(K / ks))
        self.L = L = ks * hold
        self.ks = ks
        self.last_len = N - (S - 1) * L
        self.nq, self.nv = art.coord_count, art.dof_count
        self.nx = self.nq + self.nv
        driven = np.nonzero(np.asarray(art.dof_joint) >= 0)[0]
        self.driven = torch.as_tensor(driven)
        self.nd = len(driven)
        self.nj = int(art.joint_count)
        kind = prob.controls.kind
        self.nc = self.nd + (self.nj if kind == "targets_strength" else 0)
        self.free_start = bool(prob.start.free)
        self.n_starts = (S - 1) + (1 if self.free_start else 0)
        self.n_ctrl = K * self.nc
        self.n = self.n_ctrl + self.n_starts * self.nx
        # bounds and the initial guess
        lo = np.full((K, self.nc), -np.inf)
        hi = np.full((K, self.nc), np.inf)
        jmax = np.asarray(art.joint_max_force, dtype=float)
        self.dof_max = torch.as_tensor(np.maximum(jmax[np.asarray(art.dof_joint)[driven]], 1e-9))
        if kind == "torque":
            lo[:, :self.nd], hi[:, :self.nd] = -1.0, 1.0
        else:
            m = math.radians(prob.controls.target_margin_deg)
            lo[:, :self.nd] = np.asarray(art.dof_lower, dtype=float)[driven] - m
            hi[:, :self.nd] = np.asarray(art.dof_upper, dtype=float)[driven] + m
        if kind == "targets_strength":
            lo[:, self.nd:], hi[:, self.nd:] = 0.0, 1.0
        lb = np.full(self.n, -np.inf)
        ub = np.full(self.n, np.inf)
        lb[:self.n_ctrl], ub[:self.n_ctrl] = lo.ravel(), hi.ravel()
        # the optimiser's variables are x / scale
        self.scale = np.ones(self.n)
        st_scale = self.scale[self.n_ctrl:].reshape(self.n_starts, self.nx)
        st_scale[:, :self.nq] = prob.controls.start_scale  # positions and angles; velocities 1
        self.scale_t = torch.as_tensor(self.scale)
        self.lower, self.upper = lb / self.scale, ub / self.scale
        self.lead = bool(prob.controls.lead) and kind != "torque"
        self.kp = torch.as_tensor(np.asarray(art.dof_stiffness, dtype=float)[driven])
        self.kd = torch.as_tensor(np.asarray(art.dof_drive_damping, dtype=float)[driven])
        self.lag = torch.where(self.kp > 0, self.kd / torch.clamp(self.kp, min=1e-12), torch.zeros_like(self.kp))
        self.joint_of = torch.as_tensor(np.asarray(art.dof_joint)[driven])
        # reference at the physics steps
        self.ref = setup.reference_at(np.arange(N + 1)) if setup.playback is not None else None
        self.rest = setup.rest
        self.start_q = torch.as_tensor(setup.start_q)
        self.start_qd = torch.as_tensor(setup.start_qd)
        kin0 = self.kin(self.start_q[None], self.start_qd[None])
        self.start_com = self._com(kin0)[0][0].detach()
        self.constraints = [dict(c) for c in prob.constraints]
        self.periodic = bool(prob.periodic)
        self.displacement = torch.as_tensor(setup.displacement) if self.periodic else None
        self.evaluations = 0
        self.backward_passes = 0
        self.seconds = 0.0
        self.n_eq = self.nx * ((S - 1) + (1 if self.periodic else 0))
        from ..problem import ProblemError

        m0 = self._zero_motion()
        try:  # names the terms and constraints use (bodies, rewards' inputs) exist
            self.n_in = len(self.inequalities_of(m0))
            for name, o in self.terms.items():
                if name != "track" or self.ref is not None:
                    TERMS[name].fn(m0, o)
        except (ValueError, KeyError) as e:
            raise ProblemError(f"{prob.source}: {e}") from None

    # ------------------------------------------------------------------------------ layout

    def initial_guess(self) -> np.ndarray:
        """targets: the reference's (or the start's) hinge angles at each knot's end; strengths
        1; torques 0; segment starts: the reference's states (or the start state)"""
        x = np.zeros(self.n)
        K, nc, nd = self.K, self.nc, self.nd
        u = np.zeros((K, nc))
        steps = np.minimum((np.arange(K) + 1) * self.hold, self.N)
        if self.prob.controls.kind != "torque":
            if self.ref is not None and self.prob.start.source == "reference":
                qq = self.ref["q"].numpy()[steps]
                u[:, :nd] = qq[:, 1 + self.driven.numpy()]  # hinge dof d is coordinate d + 1
            else:
                u[:, :nd] = self.setup.start_q[1 + self.driven.numpy()]
            u[:, :nd] = np.clip(u[:, :nd], self.lower[:self.n_ctrl].reshape(K, nc)[:, :nd],
                                self.upper[:self.n_ctrl].reshape(K, nc)[:, :nd])
        if self.prob.controls.kind == "targets_strength":
            u[:, nd:] = 1.0
        x[:self.n_ctrl] = u.ravel()
        starts = []
        for k in range(self.S):
            if k == 0 and not self.free_start:
                continue
            g = k * self.L
            if self.ref is not None and self.prob.start.source == "reference":
                starts.append(np.concatenate([self.ref["q"][g].numpy(), self.ref["qd"][g].numpy()]))
            else:
                starts.append(np.concatenate([self.setup.start_q, self.setup.start_qd]))
        if starts:
            x[self.n_ctrl:] = np.concatenate(starts)
        z = x / self.scale
        if self.S > 1 and self.prob.solver.segment_starts == "simulated":
            z = self.propagate(z)
        return z

    def propagate(self, z: np.ndarray, upto: int | None = None) -> np.ndarray:
        """``z`` with every segment start (up to segment ``upto``) moved to where the previous
        segment ends (batched forward passes): the defects become zero, the motion a single
        shooting one"""
        z = np.array(z, dtype=float)
        off = self.n_ctrl
        first = 0 if self.free_start else -1
        for k in range(self.S - 1 if upto is None else upto):
            with torch.no_grad():
                out = self.forward(torch.as_tensor(z))
            end = torch.cat([_quat_normalized(out["ends"][0][k:k + 1]), out["ends"][1][k:k + 1]], -1)[0].numpy()
            j = k + 1 + first  # index of segment k + 1's start among the variables
            z[off + j * self.nx: off + (j + 1) * self.nx] = end / self.scale[off + j * self.nx: off + (j + 1) * self.nx]
        return z

    def unpack(self, x: torch.Tensor):
        knots = x[:self.n_ctrl].view(self.K, self.nc)
        starts = x[self.n_ctrl:].view(self.n_starts, self.nx)
        if self.free_start:
            s0 = starts[0]
            rest = starts[1:]
        else:
            s0 = torch.cat([self.start_q, self.start_qd])
            rest = starts
        return knots, torch.cat([s0[None], rest], 0)

    # ------------------------------------------------------------------------------ forward

    def _com(self, kin):
        mass = torch.tensor(np.array(self.art.body_mass, dtype=float))
        w = mass / mass.sum()
        com = (kin["com_pos"] * w[None, :, None]).sum(1)
        vel = (kin["com_vel"] * w[None, :, None]).sum(1) if "com_vel" in kin else None
        return com, vel

    def _controls(self, u: torch.Tensor, q: torch.Tensor, qd: torch.Tensor):
        """one step's (target, strength, tau) (W, nv), (W, nj), (W, nv) and the hinge torque /
        its limit (W, nd) (the drives' at the step's start, smoothly limited)"""
        W = u.shape[0]
        kind = self.prob.controls.kind
        target = u.new_zeros(W, self.nv)
        tau = u.new_zeros(W, self.nv)
        if kind == "torque":
            t = u[:, :self.nd] * self.dof_max
            tau = tau.index_copy(1, self.driven, t)
            strength = u.new_zeros(W, self.nj)
            cmd = u[:, :self.nd]
        else:
            target = target.index_copy(1, self.driven, u[:, :self.nd])
            strength = u[:, self.nd:] if kind == "targets_strength" else u.new_ones(W, self.nj)
            hinge_q = q[:, 1 + self.driven]
            hinge_qd = qd[:, self.driven]
            s = strength[:, self.joint_of]
            cmd = (self.kp * (u[:, :self.nd] - hinge_q) - self.kd * hinge_qd) / self.dof_max
            cmd = cmd / torch.sqrt(1.0 + cmd ** 2) * s  # the force limit, smoothly
        return target, strength, tau, cmd

    def _lead_knots(self, knots: torch.Tensor, starts: torch.Tensor) -> torch.Tensor:
        """knots of hinge angles -> knots of drive targets, ``p + (kd / kp) dp/dt``; the first
        knot of each segment differences against the segment's start angle"""
        p = knots[:, :self.nd]
        prev = torch.cat([p[:1], p[:-1]], 0)
        first = torch.arange(self.S) * self.ks
        s_ang = starts[:, :self.nq][:, 1 + self.driven]
        prev = prev.index_copy(0, first, s_ang)
        tg = p + self.lag * (p - prev) / (self.hold * self.dt)
        return torch.cat([tg, knots[:, self.nd:]], 1)

    def forward(self, z: torch.Tensor) -> dict:
        """the motion, objective, equality and inequality rows of the optimiser's variables
        ``z`` (a float64 tensor; x = z * scale)"""
        x = z * self.scale_t
        knots, starts = self.unpack(x)
        angles = knots
        if self.lead:
            knots = self._lead_knots(knots, starts)
        S, L, N = self.S, self.L, self.N
        q = _quat_normalized(starts[:, :self.nq])
        v = starts[:, self.nq:]
        qs, vs, us, cmds = [q], [v], [], []
        seg = torch.arange(S)
        for t in range(L):
            k = torch.clamp((seg * L + t) // self.hold, max=self.K - 1)
            u = knots[k]
            target, strength, tau, cmd = self._controls(u, q, v)
            q, v = self.tsim.step(q, v, target, strength, tau)
            qs.append(q)
            vs.append(v)
            us.append(u)
            cmds.append(cmd)
        Q = torch.stack(qs, 1)  # (S, L + 1, nq)
        V = torch.stack(vs, 1)
        U = torch.stack(us, 1)
        C = torch.stack(cmds, 1)
        last = self.last_len
        q_all = torch.cat([Q[:, :L].reshape(S * L, self.nq)[:N], Q[S - 1, last][None]], 0)
        v_all = torch.cat([V[:, :L].reshape(S * L, self.nv)[:N], V[S - 1, last][None]], 0)
        u_all = U.reshape(S * L, self.nc)[:N]
        c_all = C.reshape(S * L, self.nd)[:N]
        ends_q, ends_v = Q[:, L], V[:, L]
        ends_q = torch.cat([ends_q[:S - 1], Q[S - 1, last][None]], 0)
        ends_v = torch.cat([ends_v[:S - 1], V[S - 1, last][None]], 0)
        kin = self.kin(_quat_normalized(q_all), v_all)
        com, com_vel = self._com(kin)
        m = Motion(q=q_all, qd=v_all, kin=kin, com=com, com_vel=com_vel, control=u_all, knots=angles, torque=c_all,
                   dt=self.dt, ref=self.ref, rest=self.rest, start_com=self.start_com, art=self.art,
                   skeleton=self.skeleton)
        parts = {}
        f = x.new_zeros(())
        for name, o in self.terms.items():
            if o["weight"] == 0:
                continue
            val = TERMS[name].fn(m, o)
            parts[name] = val
            f = f + o["weight"] * val
        if self.free_start and self.prob.start.start_weight:
            s0 = starts[0]
            src = torch.cat([self.start_q, self.start_qd])
            dev = ((s0[:self.nq] - src[:self.nq]) ** 2).mean() / 0.01 ** 2 + \
                ((s0[self.nq:] - src[self.nq:]) ** 2).mean() / 0.1 ** 2
            parts["start"] = dev
            f = f + self.prob.start.start_weight * dev
        return {"f": f, "terms": parts, "motion": m, "ends": (ends_q, ends_v), "starts": starts, "targets": knots,
                "eq_end": self._end_rows(ends_q, ends_v), "eq_start": self._start_rows(starts, ends_q),
                "ineq": self.inequalities_of(m)}

    def _end_rows(self, ends_q, ends_v):
        """(S', nx) the segment ends as they enter the defects (quaternion normalised)"""
        n_rows = self.S - 1 + (1 if self.periodic else 0)
        e = torch.cat([_quat_normalized(ends_q), ends_v], -1)
        return e[:n_rows]

    def _start_rows(self, starts, ends_q):
        """(S', nx) what the ends must equal: the next segment's start (its quaternion
        normalised and on the ends' side), for periodic the first start moved"""
        nxt = starts[1:]
        if self.periodic:
            s0 = starts[0].clone()
            s0 = torch.cat([s0[:2] + self.displacement[:2], s0[2:]])
            nxt = torch.cat([nxt, s0[None]], 0)
        q = _quat_normalized(nxt[:, :self.nq])
        e_quat = _quat_normalized(ends_q[:len(nxt)])[:, 3:7].detach()
        sign = torch.sign((q[:, 3:7] * e_quat).sum(-1, keepdim=True))
        sign = torch.where(sign == 0, torch.ones_like(sign), sign)
        q = torch.cat([q[:, :3], q[:, 3:7] * sign, q[:, 7:]], -1)
        return torch.cat([q, nxt[:, self.nq:]], -1)

    def inequalities_of(self, m: Motion) -> torch.Tensor:
        rows = [QUANTITIES.rows(m, c) for c in self.constraints]
        return torch.cat(rows) if rows else torch.zeros(0, dtype=torch.float64)

    def _zero_motion(self) -> Motion:
        T = self.N + 1
        q = self.start_q[None].expand(T, -1).clone()
        qd = self.start_qd[None].expand(T, -1).clone()
        kin = self.kin(q, qd)
        com, vel = self._com(kin)
        return Motion(q=q, qd=qd, kin=kin, com=com, com_vel=vel, control=torch.zeros(self.N, self.nc),
                      knots=torch.zeros(self.K, self.nc), torque=torch.zeros(self.N, self.nd), dt=self.dt,
                      ref=self.ref, rest=self.rest, start_com=self.start_com, art=self.art, skeleton=self.skeleton)

    # ------------------------------------------------------------------------------ numpy API

    def evaluate(self, x: np.ndarray, combine=None):
        """forward at ``x``; ``combine(out) -> scalar tensor``: also its gradient (numpy).
        Returns (out with numpy f, eq, ineq, and grad when combine is given)."""
        t0 = time.perf_counter()
        xt = torch.tensor(np.asarray(x, dtype=float), requires_grad=combine is not None)
        if combine is None:
            with torch.no_grad():
                out = self.forward(xt)
        else:
            out = self.forward(xt)
        eq = (out["eq_end"] - out["eq_start"]).reshape(-1)
        res = {"f": float(out["f"].detach()), "eq": eq.detach().numpy().copy(),
               "ineq": out["ineq"].detach().numpy().copy(), "terms": {k: float(v.detach()) for k, v in out["terms"].items()},
               "out": out}
        if combine is not None:
            s = combine(out, eq)
            s.backward()
            res["grad"] = xt.grad.numpy().copy()
            res["value"] = float(s.detach())
            self.backward_passes += 1
        self.evaluations += 1
        self.seconds += time.perf_counter() - t0
        return res

    def jacobian(self, x: np.ndarray):
        """(eq (n_eq,), J_eq (n_eq, n), ineq (n_in,), J_in (n_in, n)): one forward and backward
        pass per state component and per inequality row"""
        n = self.n
        rows_seg = self.S - 1 + (1 if self.periodic else 0)
        J_eq = np.zeros((rows_seg, self.nx, n))
        eq = None
        for i in range(self.nx):
            r = self.evaluate(x, lambda out, e, i=i: out["eq_end"][:, i].sum())
            g = r["grad"]
            eq = r["eq"]
            # the end of segment k depends on its own knots and start only: split the gradient
            for k in range(rows_seg):
                J_eq[k, i] = self._segment_part(g, k)
        # minus the starts' side (no simulation: its own small autograd)
        xt = torch.tensor(np.asarray(x, dtype=float))
        ends_q = self.evaluate(x)["out"]["ends"][0] if rows_seg else None
        if rows_seg:
            def starts_side(zv):
                _, starts = self.unpack(zv * self.scale_t)
                return self._start_rows(starts, ends_q).reshape(-1)

            Js = torch.autograd.functional.jacobian(starts_side, xt).numpy()
            J_eq = J_eq.reshape(rows_seg * self.nx, n) - Js
        else:
            J_eq = J_eq.reshape(0, n)
            eq = np.zeros(0)
        r0 = self.evaluate(x)
        ineq = r0["ineq"]
        J_in = np.zeros((len(ineq), n))
        for j in range(len(ineq)):
            J_in[j] = self.evaluate(x, lambda out, e, j=j: out["ineq"][j])["grad"]
        return eq, J_eq, ineq, J_in

    def _segment_part(self, g: np.ndarray, k: int) -> np.ndarray:
        """the part of a gradient that belongs to segment k's own variables"""
        out = np.zeros_like(g)
        a, b = k * self.ks * self.nc, min(self.K, (k + 1) * self.ks) * self.nc
        out[a:b] = g[a:b]
        j = k if self.free_start else k - 1
        if j >= 0:
            s = self.n_ctrl + j * self.nx
            out[s:s + self.nx] = g[s:s + self.nx]
        return out
