"""The simulator's dynamics in CasADi: the same Model, an independent AD system.

:class:`CasadiDynamics` builds, from an :class:`~diffwalk.character.Articulation` and
:class:`~diffwalk.sim.SimOptions`, CasADi ``SX`` expressions of exactly what one Warp substep
(``diffwalk/sim/kernels.py``, ``substep``) computes, operation for operation where it matters
for rounding: forward kinematics of the hinge chains, spatial velocities, composite inertias,
RNEA bias forces with gravity, the smooth ground contact with its implicit "contact inertia",
the implicit drives with the smooth force clamp ``(1 + x^8)^(-1/8)`` (x: the norm of a joint's
drive torques over its limit), soft joint limits, joint
damping, the tree-sparse ``L^T D L`` solve and the semi-implicit integration (quaternion
exponential of the root). In float64 one CasADi step equals one Warp step to rounding, and
CasADi's Jacobian of the step checks the Warp tape's (``tests/test_trajopt_dynamics.py``).

Conventions are the simulator's (``diffwalk/character/articulation.py``):
``q = [root position (3) [m], root quaternion (x, y, z, w), hinge angles [rad]]`` (nq = nv + 1),
``qd = [root linear velocity, world axes [m/s], root angular velocity, body axes [rad/s],
hinge rates [rad/s]]`` (nv); ``target`` (nv,) drive targets [rad] (root entries unused),
``strength`` (nj,) in [0, 1], ``tau`` (nv,) external generalized force [N, N m]. Spatial
vectors are (angular, linear) pairs in world axes at the root origin ``p0``.

CasADi Functions (attributes of :class:`CasadiDynamics`; all inputs and outputs are dense
column vectors or matrices, named as listed):

``step(q, qd, target, strength, tau, h) -> (q_next, qd_next)``
    One substep of ``h`` seconds, Simulator.step's linearly implicit Euler:
    ``H dqd = h f`` with ``H = M + armature + h D + h^2 K`` (joint damping, drives, limits,
    contact) and ``f`` the explicit generalized force (with the ``- h kn u_z`` prediction of
    the normal contact force); ``qd_next = qd + dqd``; root position ``+= h v``, root
    quaternion ``normalize(q_root * exp(h w_body / 2))``, hinges ``+= h qd_next``.
``step_jacobian(q, qd, target, strength, tau, h) -> J``
    (built on first use) ``d [q_next; qd_next] / d [q; qd; target; strength]``, shape
    ``(nq + nv, nq + 2 nv + nj)``.

Continuous-time pieces (the ODE ``h -> 0`` of the step), for collocation:

``fk(q) -> (body_pos (nb, 3), body_quat (nb, 4))``
    world frames of the bodies (origins [m], quaternions (x, y, z, w)).
``contact_kinematics(q, qd) -> (point_pos (ncp, 3), point_vel (ncp, 3))``
    contact sphere centres in the world and their velocities [m, m/s].
``mass_matrix(q) -> M (nv, nv)``
    joint-space inertia including the armature (the step's ``H`` at ``h = 0``).
``bias(q, qd) -> c (nv,)``
    gravity and velocity-product forces (MuJoCo's ``qfrc_bias``): ``M qdd + c = tau``.
``contact_forces(q, qd, h) -> f (ncp, 3)``
    world force on each contact point [N]; ``h = 0``: the continuous-time smooth force
    (softplus spring of width ``contact_width``, exactly zero beyond 25 widths above the
    ground, Hunt-Crossley factor ``softplus(beta (1 -
    u_z / v_d)) / beta`` with ``beta = 10``, regularised Coulomb friction); ``h > 0``: the
    force the step applies (normal part predicted at the end of the step, ``- h kn u_z``).
``contact_generalized(q, f) -> tau_c (nv,)``
    ``J_c^T f``: generalized force of world point forces ``f (ncp, 3)`` at the contact points.
``drive_torques(q, qd, target, strength, h) -> tau_d (nv,)``
    ``alpha (ke (target - q - h qd) - kd qd)``, ``alpha = (1 + (|t| / (s F_max))^8)^(-1/8)``.
``limit_torques(q, qd, h) -> tau_l (nv,)``
    soft limits ``ke w (softplus((lo - q)/w) - softplus((q - hi)/w)) - (kd + h ke) sigma qd``.
``applied_torques(q, qd, target, strength, tau, h) -> tau_a (nv,)``
    ``tau - damping qd + drive + limits`` (everything but contact and bias).
``forward_dynamics(q, qd, target, strength, tau) -> qdd (nv,)``
    ``M^-1 (tau_a + J_c^T f_c - c)`` at ``h = 0``.
``inverse_dynamics(q, qd, qdd, f_ext) -> tau (nv,)``
    RNEA: ``M qdd + c - J_c^T f_ext`` (armature included), ``f_ext (ncp, 3)`` world point
    forces at the contact points. ``inverse_dynamics(q, qd, forward_dynamics(...),
    contact_forces(q, qd, 0)) == applied_torques(..., h=0)``.
``qdot(q, qd) -> dq (nq,)``
    time derivative of the coordinates: ``v``, ``r * (w_body, 0) / 2`` with ``r`` the root
    quaternion normalised (as the step normalises it), hinge rates; ``d step / d h`` at ``h = 0``.

Cost, measured for the walker and the Y Bot (32 dofs, 41 and 74 contact points) on 2 CPU
cores: building all Functions 1.3-3 s (SX, no code generation), the step's Jacobian 0.6-1.1 s
more; the step has 24k (walker) to 31k (Y Bot) SX nodes and evaluates in 0.16 ms, its Jacobian 0.8-1.0M nodes
and 3 ms, ``forward_dynamics`` 0.16 ms, ``mass_matrix`` 0.04 ms.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..character.articulation import Articulation
from ..sim.model import SimOptions, contact_points

BETA = 10.0
"""sharpness of the Hunt-Crossley factor (kernels.py's ``beta``)"""
CONTACT_CUTOFF = 25.0
"""contact points higher than this many ``contact_width`` above the ground are skipped"""


# ------------------------------------------------------------------------------------------
# scalar and vector helpers, written as kernels.py (and Warp's quat.h) writes them


def softplus(x):
    """log(1 + exp(x)), the two branches of kernels.py in one branch-free expression"""
    return ca.fmax(x, 0.0) + ca.log(1.0 + ca.exp(-ca.fabs(x)))


def sigmoid(x):
    """1 / (1 + exp(-x)) for x > 0, e^x / (1 + e^x) otherwise"""
    return ca.exp(ca.fmin(x, 0.0)) / (1.0 + ca.exp(-ca.fabs(x)))


def clamp_scale_sq(n2, fmax):
    """smooth factor in (0, 1], (1 + x^8)^(-1/8) with x = |tau| / fmax for a torque vector of squared
    norm n2 (kernels.py's clamp_scale_sq, its two branches)"""
    fm = fmax + 1.0e-9
    x2 = n2 / (fm * fm)
    xa = ca.fmin(x2, 1.0)
    x4 = xa * xa
    below = (1.0 + x4 * x4) ** (-0.125)
    y2 = 1.0 / ca.fmax(x2, 1.0)
    y4 = y2 * y2
    above = (y4 * y4 + 1.0) ** (-0.125) * ca.sqrt(y2)
    return ca.if_else(x2 < 1.0, below, above)


def vec(*c):
    return ca.vertcat(*c)


def cross(a, b):
    return vec(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def skew(v):
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def qmul(a, b):
    """Hamilton product of (x, y, z, w) quaternions"""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return vec(aw * bx + bw * ax + ay * bz - by * az, aw * by + bw * ay + az * bx - bz * ax,
               aw * bz + bw * az + ax * by - bx * ay, aw * bw - ax * bx - ay * by - az * bz)


def qrot(q, v):
    """Warp's quat_rotate (for unit q)"""
    c = 2.0 * q[3] * q[3] - 1.0
    d = 2.0 * (q[0] * v[0] + q[1] * v[1] + q[2] * v[2])
    return vec(v[0] * c + q[0] * d + (q[1] * v[2] - q[2] * v[1]) * q[3] * 2.0,
               v[1] * c + q[1] * d + (q[2] * v[0] - q[0] * v[2]) * q[3] * 2.0,
               v[2] * c + q[2] * d + (q[0] * v[1] - q[1] * v[0]) * q[3] * 2.0)


def qmat(q):
    """Warp's quat_to_matrix: columns are the rotated basis vectors"""
    return ca.horzcat(qrot(q, [1.0, 0.0, 0.0]), qrot(q, [0.0, 1.0, 0.0]), qrot(q, [0.0, 0.0, 1.0]))


def qnormalize(q):
    return q / ca.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def quat_from_axis_angle(axis, angle):
    s = ca.sin(angle * 0.5)
    return vec(axis[0] * s, axis[1] * s, axis[2] * s, ca.cos(angle * 0.5))


def quat_exp_local(q, w, h):
    """normalize(q * exp(h w / 2)), w in the body frame (kernels.py's quat_exp_local)"""
    half = w * (0.5 * h)
    n2 = dot(half, half)
    n = ca.sqrt(n2 + 1.0e-30)
    s = ca.if_else(n > 1.0e-4, ca.sin(n) / n, 1.0 - n2 / 6.0)
    c = ca.if_else(n > 1.0e-4, ca.cos(n), 1.0 - n2 / 2.0)
    return qnormalize(qmul(q, vec(half[0] * s, half[1] * s, half[2] * s, c)))


def _c(x):
    """a numpy constant as a CasADi DM"""
    return ca.DM(np.asarray(x, dtype=float))


# ------------------------------------------------------------------------------------------


class CasadiDynamics:
    """CasADi Functions of one character's dynamics, identical to the Warp simulator's.

    ``options`` are the simulator's options (``SimOptions()`` if None). Sizes: ``nq``, ``nv``,
    ``nj`` (driven joints, strength size, at least 1 as in the Model), ``nb``, ``ncp``
    (contact points, 0 with ``options.contact=False``). ``build_seconds`` records how long
    building the Functions took.
    """

    def __init__(self, art: Articulation, options: SimOptions | None = None):
        t0 = time.perf_counter()
        self.articulation = art
        self.options = o = options or SimOptions()
        self.nb, self.nv, self.nq = art.body_count, art.dof_count, art.coord_count
        self.nj = max(art.joint_count, 1)
        cb, cl, cr = contact_points(art)
        if not o.contact:
            cb, cl, cr = cb[:0], cl[:0], cr[:0]
        self.cp_body, self.cp_local, self.cp_radius = cb, cl, cr
        self.ncp = len(cb)
        # the Model's numeric conventions: infinite limits become +-1e6, inertia per unit mass
        self.dof_lower = np.where(np.isfinite(art.dof_lower), art.dof_lower, -1e6)
        self.dof_upper = np.where(np.isfinite(art.dof_upper), art.dof_upper, 1e6)
        self.inertia_unit = art.body_inertia / art.body_mass[:, None, None]
        self.dof_anc = [art.dof_ancestors(d) for d in range(self.nv)]

        SX = ca.SX
        q, qd = SX.sym("q", self.nq), SX.sym("qd", self.nv)
        qdd = SX.sym("qdd", self.nv)
        target, strength, tau = SX.sym("target", self.nv), SX.sym("strength", self.nj), SX.sym("tau", self.nv)
        h = SX.sym("h")
        fext = SX.sym("f_ext", self.ncp, 3)
        self._sym = dict(q=q, qd=qd, target=target, strength=strength, tau=tau, h=h)

        kin = self._kinematics(q, qd)
        F = ca.Function
        self.fk = F("fk", [q], [ca.horzcat(*kin["x_pos"]).T, ca.horzcat(*kin["x_rot"]).T],
                    ["q"], ["body_pos", "body_quat"])
        pp, pv = self._contact_points(kin)
        self.contact_kinematics = F("contact_kinematics", [q, qd], [_rows(pp, 3), _rows(pv, 3)],
                                    ["q", "qd"], ["point_pos", "point_vel"])

        # the step and its pieces
        qn, qdn, parts = self._step(q, qd, target, strength, tau, h, kin)
        self.step = F("step", [q, qd, target, strength, tau, h], [qn, qdn],
                      ["q", "qd", "target", "strength", "tau", "h"], ["q_next", "qd_next"])
        self._step_out = (qn, qdn)
        self.contact_forces = F("contact_forces", [q, qd, h], [_rows(parts["cp_force"], 3)],
                                ["q", "qd", "h"], ["f"])
        self.drive_torques = F("drive_torques", [q, qd, target, strength, h], [parts["drive"]],
                               ["q", "qd", "target", "strength", "h"], ["tau_d"])
        self.limit_torques = F("limit_torques", [q, qd, h], [parts["limit"]], ["q", "qd", "h"], ["tau_l"])
        tau_a = tau - _c(art.dof_damping) * qd + parts["drive"] + parts["limit"]
        self.applied_torques = F("applied_torques", [q, qd, target, strength, tau, h], [tau_a],
                                 ["q", "qd", "target", "strength", "tau", "h"], ["tau_a"])

        # continuous time
        self.mass_matrix = F("mass_matrix", [q], [self._mass_matrix(kin)], ["q"], ["M"])
        zero_f = SX.zeros(self.ncp, 3)
        self.bias = F("bias", [q, qd], [self._rnea(kin, zero_f)], ["q", "qd"], ["c"])
        self.inverse_dynamics = F("inverse_dynamics", [q, qd, qdd, fext],
                                  [self._rnea(self._kinematics(q, qd, qdd), fext) + _c(art.dof_armature) * qdd],
                                  ["q", "qd", "qdd", "f_ext"], ["tau"])
        self.contact_generalized = F("contact_generalized", [q, fext],
                                     [-self._rnea(self._kinematics(q, SX.zeros(self.nv), gravity=False), fext)],
                                     ["q", "f_ext"], ["tau_c"])
        _, _, p0 = self._step(q, qd, target, strength, tau, 0.0, kin)
        self.forward_dynamics = F("forward_dynamics", [q, qd, target, strength, tau],
                                  [self._ltdl_solve(p0["hdiag"], p0["hoff"], p0["force"])],
                                  ["q", "qd", "target", "strength", "tau"], ["qdd"])
        rq = qnormalize(q[3:7])
        w = qd[3:6]
        dq_root = 0.5 * qmul(rq, vec(w[0], w[1], w[2], 0.0))
        self.qdot = F("qdot", [q, qd], [ca.vertcat(qd[0:3], dq_root, qd[6:])], ["q", "qd"], ["dq"])
        self._step_jacobian = None
        self.build_seconds = time.perf_counter() - t0

    # --------------------------------------------------------------------------------------
    @property
    def step_jacobian(self) -> ca.Function:
        """d [q_next; qd_next] / d [q; qd; target; strength], built on first use"""
        if self._step_jacobian is None:
            s = self._sym
            x = ca.vertcat(s["q"], s["qd"], s["target"], s["strength"])
            J = ca.jacobian(ca.vertcat(*self._step_out), x)
            self._step_jacobian = ca.Function(
                "step_jacobian", [s["q"], s["qd"], s["target"], s["strength"], s["tau"], s["h"]], [J],
                ["q", "qd", "target", "strength", "tau", "h"], ["J"])
        return self._step_jacobian

    # --------------------------------------------------------------------------------------
    def _kinematics(self, q, qd, qdd=None, gravity=True):
        """kernels.py steps 1-2: frames, motion subspaces, velocities, velocity-product
        accelerations (spatial, minus gravity), plus ``S qdd`` where ``qdd`` is given"""
        art = self.articulation
        p0 = q[0:3]
        r0 = qnormalize(q[3:7])
        v0 = qd[0:3]
        w0 = qrot(r0, qd[3:6])
        g = _c(self.options.gravity) if gravity else ca.DM.zeros(3)
        x_pos, x_rot = [p0], [r0]
        v_ang, v_lin = [w0], [v0]
        a_ang, a_lin = [ca.SX.zeros(3)], [-g - cross(w0, v0)]
        s_ang = [ca.SX.zeros(3)] * 3 + [qrot(r0, e) for e in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0])]
        s_lin = [ca.SX(_c(e)) for e in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0])] + [ca.SX.zeros(3)] * 3
        s_ang, s_lin = s_ang + [None] * (self.nv - 6), s_lin + [None] * (self.nv - 6)
        if qdd is not None:
            a_ang[0] = s_ang[3] * qdd[3] + s_ang[4] * qdd[4] + s_ang[5] * qdd[5]
            a_lin[0] = a_lin[0] + qdd[0:3]
        for b in range(1, self.nb):
            p = int(art.body_parent[b])
            rot = qmul(x_rot[p], _c(art.body_quat[b]))
            pos = x_pos[p] + qrot(x_rot[p], _c(art.body_pos[b]))
            va, vl, aa, al = v_ang[p], v_lin[p], a_ang[p], a_lin[p]
            d0 = int(art.body_dof_start[b])
            for d in range(d0, d0 + int(art.body_dof_count[b])):
                axis, anchor = _c(art.dof_axis[d]), _c(art.dof_anchor[d])
                ax = qrot(rot, axis)
                anc = pos + qrot(rot, anchor)
                sl = cross(anc - p0, ax)
                s_ang[d], s_lin[d] = ax, sl
                qdj = qd[d]
                va = va + ax * qdj
                vl = vl + sl * qdj
                aa = aa + cross(va, ax) * qdj
                al = al + (cross(va, sl) + cross(vl, ax)) * qdj
                if qdd is not None:
                    aa = aa + ax * qdd[d]
                    al = al + sl * qdd[d]
                rot = qmul(rot, quat_from_axis_angle(axis, q[d + 1]))
                pos = anc - qrot(rot, anchor)
            x_pos.append(pos)
            x_rot.append(rot)
            v_ang.append(va)
            v_lin.append(vl)
            a_ang.append(aa)
            a_lin.append(al)
        R = [qmat(r) for r in x_rot]
        return dict(p0=p0, r0=r0, x_pos=x_pos, x_rot=x_rot, R=R, s_ang=s_ang, s_lin=s_lin,
                    v_ang=v_ang, v_lin=v_lin, a_ang=a_ang, a_lin=a_lin)

    def _contact_points(self, kin):
        pos, vel = [], []
        for i in range(self.ncp):
            b = int(self.cp_body[i])
            xw = kin["x_pos"][b] + ca.mtimes(kin["R"][b], _c(self.cp_local[i]))
            pos.append(xw)
            vel.append(kin["v_lin"][b] + cross(kin["v_ang"][b], xw - kin["p0"]))
        return pos, vel

    def _body_inertias(self, kin):
        """spatial inertia of every body about p0 in world axes: (Ib, hm, m)"""
        art = self.articulation
        out = []
        for b in range(self.nb):
            m = float(art.body_mass[b])
            R = kin["R"][b]
            c = kin["x_pos"][b] + ca.mtimes(R, _c(art.body_com[b])) - kin["p0"]
            hm = c * m
            Ic = ca.mtimes([R, _c(self.inertia_unit[b] * m), R.T])
            Ib = Ic + (ca.DM.eye(3) * dot(c, c) - ca.mtimes(c, c.T)) * m
            out.append((Ib, hm, m))
        return out

    @staticmethod
    def _rnea_force(I, va, vl, aa, al):
        """I a + v x* (I v) for one body"""
        Ib, hm, m = I
        L = ca.mtimes(Ib, va) + cross(hm, vl)
        P = vl * m - cross(hm, va)
        fa = ca.mtimes(Ib, aa) + cross(hm, al) + cross(va, L) + cross(vl, P)
        fl = al * m - cross(hm, aa) + cross(va, P)
        return fa, fl

    def _accumulate(self, items):
        """sum each body's list entries into its parent, leaves to root (in place)"""
        par = self.articulation.body_parent
        for b in range(self.nb - 1, 0, -1):
            p = int(par[b])
            items[p] = tuple(x + y for x, y in zip(items[p], items[b]))
        return items

    def _step(self, q, qd, target, strength, tau, h, kin):
        """kernels.py steps 3-8 at step length h (h = 0: the continuous-time terms)"""
        art, o = self.articulation, self.options
        nv, p0 = self.nv, kin["p0"]
        inert = self._body_inertias(kin)
        comp, frc = [], []
        for b in range(self.nb):
            Ib, hm, m = inert[b]
            fa, fl = self._rnea_force(inert[b], kin["v_ang"][b], kin["v_lin"][b], kin["a_ang"][b], kin["a_lin"][b])
            comp.append((Ib, skew(hm), ca.DM.eye(3) * m))
            frc.append((fa, fl))

        # 3. smooth ground contact
        ke, width, vd = o.contact_stiffness, o.contact_width, o.contact_damping_velocity
        mu, eps = o.friction, o.friction_velocity
        pos, vel = self._contact_points(kin)
        cp_force = []
        for i in range(self.ncp):
            b = int(self.cp_body[i])
            xw, uc = pos[i], vel[i]
            r = xw - p0
            depth = float(self.cp_radius[i]) - xw[2]
            # farther than CONTACT_CUTOFF widths above the ground the kernel skips the point: zero
            # force and zero contact inertia (the force there is below 1e-10 of k * width)
            far = depth < -CONTACT_CUTOFF * width
            x = depth / width
            fs = ca.if_else(far, 0.0, ke * width * softplus(x))
            dfs = ca.if_else(far, 0.0, ke * sigmoid(x))
            gz = 1.0 - uc[2] / vd
            damp = softplus(BETA * gz) / BETA
            fn = fs * damp
            kn = dfs * damp
            cn = fs * sigmoid(BETA * gz) / vd + h * kn
            ut = vec(uc[0], uc[1], 0.0)
            ct = mu * fn / ca.sqrt(dot(ut, ut) + eps * eps)
            f = vec(0.0, 0.0, fn - h * kn * uc[2]) - ut * ct
            cp_force.append(f)
            fa, fl = frc[b]
            frc[b] = (fa - cross(r, f), fl - f)
            C = ca.diag(vec(ct * h, ct * h, cn * h))
            Sr = skew(r)
            cww, cwv, cvv = comp[b]
            comp[b] = (cww - ca.mtimes([Sr, C, Sr]), cwv + ca.mtimes(Sr, C), cvv + C)

        # 4-5. composite inertias and subtree forces
        comp = self._accumulate(comp)
        frc = self._accumulate(frc)

        # 6. mass matrix, right-hand side, drives, limits, damping
        hdiag, rhs, force_all, drive_all, limit_all = [], [], [], [], []
        hoff = []
        lke, lkd, lw = o.limit_stiffness, o.limit_damping, o.limit_width
        for d in range(nv):
            b = int(art.dof_body[d])
            sa, sl = kin["s_ang"][d], kin["s_lin"][d]
            cww, cwv, cvv = comp[b]
            Fa = ca.mtimes(cww, sa) + ca.mtimes(cwv, sl)
            Fl = ca.mtimes(cwv.T, sa) + ca.mtimes(cvv, sl)
            damping = float(art.dof_damping[d])
            diag = dot(sa, Fa) + dot(sl, Fl) + float(art.dof_armature[d]) + h * damping
            bias = dot(sa, frc[b][0]) + dot(sl, frc[b][1])
            force = tau[d] - bias - damping * qd[d]
            drive = ca.SX(0.0)
            limit = ca.SX(0.0)
            if d >= 6:
                qj, vj = q[d + 1], qd[d]
                j = int(art.dof_joint[d])
                if j >= 0:
                    kp, kd = float(art.dof_stiffness[d]), float(art.dof_drive_damping[d])
                    tnom = kp * (target[d] - qj - h * vj) - kd * vj
                    # the joint's limit bounds the norm of its drive torques (all its axes)
                    e0 = int(art.body_dof_start[b])
                    n2 = 0.0
                    for e in range(e0, e0 + int(art.body_dof_count[b])):
                        te = float(art.dof_stiffness[e]) * (target[e] - q[e + 1] - h * qd[e]) \
                            - float(art.dof_drive_damping[e]) * qd[e]
                        n2 = n2 + te * te
                    alpha = clamp_scale_sq(n2, strength[j] * float(art.joint_max_force[j]))
                    drive = alpha * tnom
                    force = force + drive
                    diag = diag + alpha * (h * kd + h * h * kp)
                elo = (float(self.dof_lower[d]) - qj) / lw
                ehi = (qj - float(self.dof_upper[d])) / lw
                sl2 = sigmoid(elo) + sigmoid(ehi)
                spring = lke * lw * (softplus(elo) - softplus(ehi))
                damper = (lkd + h * lke) * sl2 * vj
                limit = spring - damper
                force = force + spring
                force = force - damper
                diag = diag + sl2 * (h * h * lke + h * lkd)
            hdiag.append(diag)
            force_all.append(force)
            rhs.append(h * force)
            drive_all.append(drive)
            limit_all.append(limit)
            for i in self.dof_anc[d]:
                hoff.append(dot(kin["s_ang"][i], Fa) + dot(kin["s_lin"][i], Fl))

        # 7. L^T D L solve
        dqd = self._ltdl_solve(hdiag, hoff, rhs)

        # 8. integrate
        qd_next = qd + dqd
        q_next = ca.vertcat(p0 + qd_next[0:3] * h, quat_exp_local(kin["r0"], qd_next[3:6], h),
                            q[7:] + h * qd_next[6:])
        parts = dict(cp_force=cp_force, drive=ca.vertcat(*drive_all), limit=ca.vertcat(*limit_all),
                     hdiag=hdiag, hoff=hoff, force=force_all)
        return q_next, qd_next, parts

    def _ltdl_solve(self, hdiag, hoff, rhs):
        """kernels.py step 7: H = L^T D L (Featherstone), tree sparse; returns H^-1 rhs"""
        nv = self.nv
        hdiag, hoff = list(hdiag), list(hoff)
        start = np.cumsum([0] + [len(a) for a in self.dof_anc])
        lmat = [None] * len(hoff)
        dvec = [None] * nv
        for k in range(nv - 1, -1, -1):
            dk = hdiag[k]
            dvec[k] = dk
            a0 = start[k]
            a1 = a0 + len(self.dof_anc[k])
            for t in range(a0, a1):
                i = self.dof_anc[k][t - a0]
                a = hoff[t] / dk
                lmat[t] = a
                hdiag[i] = hdiag[i] - a * hoff[t]
                base = start[i] - (t + 1)
                for t2 in range(t + 1, a1):
                    hoff[base + t2] = hoff[base + t2] - a * hoff[t2]
        y = [rhs[d] for d in range(nv)]
        for k in range(nv - 1, -1, -1):
            for t, i in enumerate(self.dof_anc[k], start=start[k]):
                y[i] = y[i] - lmat[t] * y[k]
        z = [y[d] / dvec[d] for d in range(nv)]
        x = [None] * nv
        for d in range(nv):
            x[d] = z[d]
            for t, i in enumerate(self.dof_anc[d], start=start[d]):
                x[d] = x[d] - lmat[t] * x[i]
        return ca.vertcat(*x)

    def _mass_matrix(self, kin):
        """CRBA without contact: M + armature, dense (nv, nv)"""
        art = self.articulation
        inert = self._body_inertias(kin)
        comp = self._accumulate([(Ib, skew(hm), ca.DM.eye(3) * m) for Ib, hm, m in inert])
        M = ca.SX.zeros(self.nv, self.nv)
        for d in range(self.nv):
            b = int(art.dof_body[d])
            sa, sl = kin["s_ang"][d], kin["s_lin"][d]
            cww, cwv, cvv = comp[b]
            Fa = ca.mtimes(cww, sa) + ca.mtimes(cwv, sl)
            Fl = ca.mtimes(cwv.T, sa) + ca.mtimes(cvv, sl)
            M[d, d] = dot(sa, Fa) + dot(sl, Fl) + float(art.dof_armature[d])
            for i in self.dof_anc[d]:
                M[d, i] = M[i, d] = dot(kin["s_ang"][i], Fa) + dot(kin["s_lin"][i], Fl)
        return M

    def _rnea(self, kin, fext):
        """RNEA: M qdd + c - J_c^T f_ext (without armature) for kinematics ``kin`` computed with
        ``qdd``; f_ext (ncp, 3) world forces at the contact points"""
        art = self.articulation
        a_ang, a_lin = kin["a_ang"], kin["a_lin"]
        inert = self._body_inertias(kin)
        frc = [self._rnea_force(inert[b], kin["v_ang"][b], kin["v_lin"][b], a_ang[b], a_lin[b])
               for b in range(self.nb)]
        pos, _ = self._contact_points(kin)
        for i in range(self.ncp):
            b = int(self.cp_body[i])
            f = fext[i, :].T
            r = pos[i] - kin["p0"]
            frc[b] = (frc[b][0] - cross(r, f), frc[b][1] - f)
        frc = self._accumulate(frc)
        out = []
        for d in range(self.nv):
            b = int(art.dof_body[d])
            out.append(dot(kin["s_ang"][d], frc[b][0]) + dot(kin["s_lin"][d], frc[b][1]))
        return ca.vertcat(*out)


def _rows(vs, n):
    """a list of n-vectors as a (len, n) matrix"""
    if not vs:
        return ca.SX.zeros(0, n)
    return ca.horzcat(*vs).T
