"""Initial guesses for the gait problems: a retargeted clip, or the standing pose.

``clip_motion(path, art)`` reads and retargets a clip with ``diffwalk.motion.retarget``
(or loads a saved reference ``.npz``) and returns a :class:`~diffwalk.trajopt.cyclic.CyclicMotion`.

``clip_motion(path, art, reverse=True)`` plays the clip backwards in time (a backward walk
facing forward, from a forward walk).

``guess_from_clip``: the OCP points are the clip's poses at the same phase of its half cycle
(starting at the chosen touchdown), the forward position stretched to the problem's stride
(negative for a backward walk from a reversed clip), a sideways velocity added as a drift;
velocities and accelerations by central differences of that motion in the OCP's time; the
torques by inverse dynamics, with the ground force that best explains the root's motion spread
over the sole points of the feet the clip labels in contact (least squares), so the guess is
close to dynamically consistent.

``guess_standing``: the standing pose at the height where the soles carry the weight, moving
at the average velocity (forward, backward or sideways); zero velocities otherwise, torques and
ground forces from inverse dynamics with the weight on the leading foot (both feet during a
first double support): see :meth:`Guesser.walking_stance`.

``guess_steps`` (:meth:`Guesser.stepping`): the standing pose moving at the average velocity
with the feet stepping: each foot stays flat on its footprint for its stance and swings along
an arc (lifted ``STEP_LIFT``) to the next one, a full cycle's displacement on, in the swing
window of the contact-timing template (``limits.swing_window``: the swing foot swings in the
first half cycle, the leading foot in the second); the footprints lie under the hips at mid
stance (sideways half a half cycle's displacement further out, so that the closing foot lands
beside the other one rather than across it); the leg hinges come from inverse kinematics of the
legs (damped Gauss-Newton, the feet's positions and orientations), the root lowered so that the
legs reach the ends of the stance.
Velocities, accelerations, torques and ground forces as for the clip. A guess that carries the
gait's contact pattern and plants the stance foot, where the standing guess slides it along;
for sidesteps and slow walks: the feet stay flat, so the ankle's range limits the reach (on the
walker, from about 0.5 m/s forward the ends of the stance tilt the foot).

All take the half period ``T``; a full-cycle problem (``symmetry: none``) gets a guess over
``2 T``, the second half's stance with the feet swapped.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..character.articulation import Articulation
from ..learn.reference import load_reference
from .cyclic import CyclicMotion, reversed_reference
from .dynamics import qmul
from .gaitmodel import GaitModel, p_to_q

STEP_LIFT = 0.06
"""[m] how high the stepping guess lifts a swinging foot (at least twice limits.swing_clearance)"""
STEP_WINDOW = (0.1, 0.6)
"""the swing window of the stepping guess without a contact-timing template"""
STEP_MARGIN = 0.04
"""the stepping guess' foot leaves this much (of the half cycle) before the swing window and
lands this much after it"""


def clip_motion(path, art: Articulation, reverse: bool = False) -> tuple[CyclicMotion, str]:
    """the clip at ``path`` as a cyclic motion on ``art`` (``reverse``: played backwards in
    time, facing +x while moving along -x) and how it was made"""
    ref, how = load_reference(path, art)
    if reverse:
        return CyclicMotion(reversed_reference(ref), backwards=True), f"{how}, played backwards"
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
        """the clip's half cycle from ``start`` [s] over the half period ``T`` [s] (its full
        cycle for a full-cycle problem)"""
        ocp = self.ocp
        S = ocp.scheme
        th = ocp.clip_half_period()
        seg = ocp.segments
        vx, vy = ocp.velocity
        if seg > 1:  # the span is the full cycle
            th, T = seg * th, seg * T
        clip_v = motion.speed * th
        if vx != 0 and abs(clip_v) > 1e-9 and np.sign(clip_v) == np.sign(vx):
            stretch = (vx * T) / clip_v
        else:  # the clip travels the other way (or not at all): its steps in place
            stretch = 0.0
        ymean = float(np.mean(motion.p(np.linspace(0, motion.period, 60, endpoint=False))[:, 1]))

        def traj(tau):
            t = start + np.asarray(tau) * th
            p = motion.p(t)
            p0 = motion.p(np.array([start]))[0]
            if stretch == 0.0:
                p[:, 0] = vx * T * np.asarray(tau)
            else:
                p[:, 0] = (p[:, 0] - p0[0]) * stretch
            p[:, 1] -= ymean
            if vy:
                p[:, 1] += vy * T * np.asarray(tau)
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
        """the standing pose moving at the problem's velocity over the half period ``T`` [s]
        (the full cycle, ``2 T``, for a full-cycle problem)"""
        ocp = self.ocp
        S, md = ocp.scheme, self.md
        art = md.articulation
        nv = md.nv
        vx, vy = ocp.velocity
        T = ocp.segments * T
        P = np.zeros((nv, S.points))
        P[2] = art.rest_q()[2] - self._sole_height() - self.static_depth(2)
        P[0] = vx * T * S.tau
        V = np.zeros((nv, S.points))
        V[0] = vx
        if vy:
            P[1] = vy * T * S.tau
            V[1] = vy
        A = np.zeros((nv, S.ndyn))
        U, Fc = self._torques(P[:, S.dyn], V[:, S.dyn], A, self.walking_stance(S.tau[S.dyn]))
        return self._clip_bounds(ocp.pack(T, P, V, A, U, Fc[:ocp.blocks["F"].rows]))

    # ------------------------------------------------------------------ stepping
    def stepping(self, T: float) -> np.ndarray:
        """the stepping guess over the half period ``T`` [s] (the module docstring)"""
        ocp = self.ocp
        S = ocp.scheme
        span = ocp.segments * T
        plan = self.step_plan(T)
        eps = 1e-3 * span
        t = S.tau * span
        traj = {k: self._step_poses(t + k * eps, plan) for k in (-2, -1, 0, 1, 2)}
        P = traj[0]
        dP = (traj[1] - traj[-1]) / (2 * eps)
        V = self._kinematics_to_v(P, dP)
        Vp = self._kinematics_to_v(traj[1], (traj[2] - traj[0]) / (2 * eps))
        Vm = self._kinematics_to_v(traj[-1], (traj[0] - traj[-2]) / (2 * eps))
        A = (Vp - Vm) / (2 * eps)
        stance = self._step_stance(t, plan)
        P[2] -= self.static_depth(2 if stance.all(0).mean() > 0.5 else 1)
        dyn = S.dyn
        U, Fc = self._torques(P[:, dyn], V[:, dyn], A[:, dyn], stance[:, dyn])
        return self._clip_bounds(ocp.pack(span, P, V, A[:, dyn], U, Fc[:ocp.blocks["F"].rows]))

    def step_plan(self, T: float) -> dict:
        """the stepping guess' timing and geometry: per foot the lift-off and touchdown of its
        first swing [s], its stance duration, its footprints' origin; the root height"""
        ocp, md = self.ocp, self.md
        art = md.articulation
        lim = ocp.problem.limits
        t0, t1 = lim.swing_window if lim.swing_clearance > 0 else STEP_WINDOW
        # the foot swings a little longer than the window (where the template wants it up)
        t0, t1 = max(0.0, t0 - STEP_MARGIN), min(1.0, t1 + STEP_MARGIN)
        v = np.array(ocp.velocity, dtype=float)
        feet = [art.body_index(f) for f in md.contact_feet]
        legs = self._leg_dofs(feet)
        # the rest pose with the root at the standing height
        z_stand = art.rest_q()[2] - self._sole_height()
        q = art.rest_q().copy()
        q[2] = z_stand
        pos, quat = (np.array(x) for x in md.dyn.fk(q))
        lead = ocp.leading_foot()
        plan = {"T": T, "v": v, "legs": legs, "feet": feet, "lift": max(STEP_LIFT, 2 * lim.swing_clearance),
                "foot": []}
        reach = 0.0
        # sideways, each footprint lies |vy| T / 2 further out than the hip at mid stance: the feet
        # then stand at their rest width when the closing foot lands (under the hips at mid stance
        # they would cross once a half cycle's displacement exceeds the hip width)
        out = abs(float(v[1])) * T / 2
        for j, b in enumerate(feet):
            h = 1 if j == lead else 0  # the swing foot swings in the first half cycle, the leading one in the second
            a, td = (h + t0) * T, (h + t1) * T
            D = a + 2 * T - td  # stance duration
            fp = pos[b].copy()
            fp[1] += np.sign(fp[1] - q[1]) * out
            plan["foot"].append({"liftoff": a, "touchdown": td, "stance": D, "mid": td + D / 2,
                                 "pos": fp, "quat": quat[b].copy()})
            reach = max(reach, float(np.hypot(v[0] * D / 2, abs(v[1]) * D / 2 + out)))
        # lower the root so that the legs reach their footprints at the ends of the stance
        hip = [int(art.body_parent[b]) for b in feet]
        while hip[0] >= 0 and int(art.body_parent[hip[0]]) > 0:
            hip = [int(art.body_parent[x]) for x in hip]
        L = float(np.mean([np.linalg.norm(pos[b] - pos[hb]) for b, hb in zip(feet, hip)]))
        reach = min(reach, 0.7 * L)
        plan["z"] = z_stand - (L - np.sqrt(L * L - reach * reach))
        return plan

    def _leg_dofs(self, feet) -> np.ndarray:
        """hinge dofs on the chains from the root to the feet"""
        art = self.md.articulation
        dofs = []
        for b in feet:
            while b > 0:
                d0 = int(art.body_dof_start[b])
                dofs += list(range(d0, d0 + int(art.body_dof_count[b])))
                b = int(art.body_parent[b])
        return np.array(sorted(set(d for d in dofs if d >= 6)), dtype=int)

    def _foot_targets(self, t: float, plan: dict):
        """(position, quaternion, in stance) of each foot at time ``t`` [s]"""
        T, v = plan["T"], plan["v"]
        out = []
        for f in plan["foot"]:
            s = t - f["touchdown"]
            k = np.floor(s / (2 * T))
            r = s - k * 2 * T
            base = f["pos"].copy()
            base[:2] += v * (f["mid"] + 2 * k * T)
            if r < f["stance"]:
                out.append((base, f["quat"], True))
                continue
            u = (r - f["stance"]) / (2 * T - f["stance"])
            w = 0.5 * (1 - np.cos(np.pi * u))
            p = base.copy()
            p[:2] += w * v * 2 * T
            p[2] += plan["lift"] * np.sin(np.pi * u)
            out.append((p, f["quat"], False))
        return out

    def _step_stance(self, t, plan) -> np.ndarray:
        return np.array([[ft[2] for ft in self._foot_targets(x, plan)] for x in t]).T

    def _ik_function(self, plan):
        if getattr(self, "_ik", None) is not None:
            return self._ik
        md = self.md
        legs, feet = plan["legs"], plan["feet"]
        qs = ca.SX.sym("q", md.nq)
        h = ca.SX.sym("h", len(legs))
        tgt = ca.SX.sym("tgt", 7 * len(feet))
        q = ca.SX(qs)
        for k, d in enumerate(legs):
            q[int(d) + 1] = h[k]  # hinge d's coordinate (the root has 7 coordinates, 6 dofs)
        pos, quat = md.dyn.fk(q)
        res = []
        for j, b in enumerate(feet):
            pt, qt = tgt[7 * j: 7 * j + 3], tgt[7 * j + 3: 7 * j + 7]
            res.append(pos[b, :].T - pt)
            conj = ca.vertcat(-qt[0], -qt[1], -qt[2], qt[3])
            e = qmul(conj, quat[b, :].T)
            res.append(0.3 * 2 * e[:3] * ca.sign(e[3] + 1e-12))  # orientation, 0.3 m per radian
        r = ca.vertcat(*res)
        self._ik = ca.Function("ik", [h, qs, tgt], [r, ca.jacobian(r, h)])
        return self._ik

    def _step_poses(self, t, plan) -> np.ndarray:
        """OCP coordinates (nv, len(t)) of the stepping guess at times ``t`` [s]"""
        md = self.md
        art = md.articulation
        legs = plan["legs"]
        ik = self._ik_function(plan)
        lo = art.dof_lower[legs] + 0.02
        hi = art.dof_upper[legs] - 0.02
        P = np.zeros((md.nv, len(t)))
        h = np.zeros(len(legs))
        for i, x in enumerate(t):
            p = np.zeros(md.nv)
            p[:2] = plan["v"] * x
            p[2] = plan["z"]
            q = p_to_q(p)
            tgt = np.concatenate([np.concatenate([pt, qt]) for pt, qt, _ in self._foot_targets(x, plan)])
            for _ in range(40):  # damped Gauss-Newton, pulled a little towards the rest pose
                r, J = ik(h, q, tgt)
                r, J = np.array(r).ravel(), np.array(J)
                if np.abs(r).max() < 1e-7:
                    break
                lam = 1e-4
                step = np.linalg.solve(J.T @ J + lam * np.eye(len(h)), -(J.T @ r + 1e-6 * h))
                h = np.clip(h + step, lo, hi)
            p[legs] = h
            P[:, i] = p
        return P

    def walking_stance(self, tau: np.ndarray, double_support: float = 0.2) -> np.ndarray:
        """(nfeet, len(tau)) which feet the standing guess puts the weight on over the half
        cycle: the leading foot (``GaitOCP.leading_foot``) all along; the swing foot during
        the first ``double_support`` of it, or, with ``limits.swing_clearance``, outside the
        swing window. The pose stays the symmetric standing pose; this asymmetric load breaks
        the symmetry between the feet (with both feet loaded IPOPT converged to a two-footed
        hop on problems/gait_walk.yaml; with this load and no contact-timing limits, to steps
        with extra short taps). ``tau`` runs over the problem's span: for a full-cycle problem
        the second half of it has the feet swapped."""
        md, pr = self.md, self.ocp.problem
        stance = np.ones((len(md.contact_feet), len(tau)), dtype=bool)
        if len(md.contact_feet) != 2:
            return stance
        swing = self.ocp.swing_foot()
        tau = np.asarray(tau, dtype=float)
        seg = getattr(self.ocp, "segments", 1)
        half = np.zeros(len(tau), dtype=int)
        if seg > 1:
            x = tau * seg
            half = np.clip(np.floor(x), 0, seg - 1).astype(int)
            tau = x - half
        if pr.limits.swing_clearance > 0:
            t0, t1 = pr.limits.swing_window
            up = (tau < t0) | (tau > t1)
        else:
            up = tau < double_support
        for h in range(seg):
            sel = half == h
            foot = swing if h % 2 == 0 else 1 - swing
            stance[foot, sel] = up[sel]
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
