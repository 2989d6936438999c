"""The character's dynamics in the coordinates of the gait problems.

The optimal control problems (``diffwalk.trajopt.gait``) do not use the simulator's root
quaternion: they parametrise the root orientation by Z-Y-X Euler angles (yaw, pitch, roll;
``R = Rz(yaw) Ry(pitch) Rx(roll)``), which a walk keeps far from the pitch singularity at
+-90 degrees. So a point of the trajectory is

``p`` (nv,)
    ``[root position (3) [m], yaw, pitch, roll [rad], hinge angles [rad]]``
``v`` (nv,)
    the simulator's ``qd``: root linear velocity (world) [m/s], root angular velocity (body
    axes) [rad/s], hinge rates [rad/s]
``a`` (nv,)
    ``dv/dt``
``u`` (nh,)
    hinge torques [N m] (the root is not actuated)

and everything else is :class:`~diffwalk.trajopt.dynamics.CasadiDynamics`' continuous-time
model of the Warp simulator, unchanged: the residual of the dynamics is

    ``inverse_dynamics(q, v, a, f_c(q, v)) - ([0; u] - damping v + limit_torques(q, v))``

with ``f_c`` the simulator's smooth contact force (``contact_forces(q, v, h=0)``) on the
contact points that the problem lets touch the ground (the soles' corners by default; every
other contact point is kept above the contact cut-off by a path constraint, where the
simulator's force on it is exactly zero).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.spatial.transform import Rotation

from ..character.articulation import Articulation
from ..sim.model import SimOptions
from .dynamics import BETA, CONTACT_CUTOFF, CasadiDynamics, qmul, qrot, softplus


def euler_quat_sx(yaw, pitch, roll):
    """(x, y, z, w) of Rz(yaw) Ry(pitch) Rx(roll), CasADi"""
    def ax(i, ang):
        s, c = ca.sin(ang * 0.5), ca.cos(ang * 0.5)
        e = [0.0, 0.0, 0.0]
        e[i] = 1.0
        return ca.vertcat(e[0] * s, e[1] * s, e[2] * s, c)

    return qmul(qmul(ax(2, yaw), ax(1, pitch)), ax(0, roll))


def p_to_q(p: np.ndarray) -> np.ndarray:
    """OCP coordinates (..., nv) -> simulator coordinates (..., nq), numpy"""
    p = np.asarray(p, dtype=float)
    flat = p.reshape(-1, p.shape[-1])
    quat = Rotation.from_euler("ZYX", flat[:, 3:6]).as_quat()  # scipy: (x, y, z, w)
    q = np.concatenate([flat[:, :3], quat, flat[:, 6:]], axis=1)
    return q.reshape(p.shape[:-1] + (q.shape[-1],))


def q_to_p(q: np.ndarray) -> np.ndarray:
    """simulator coordinates (..., nq) -> OCP coordinates (..., nv), numpy (continuous yaw
    along the first axis when q is a trajectory)"""
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, q.shape[-1])
    eul = Rotation.from_quat(flat[:, 3:7]).as_euler("ZYX")
    if len(eul) > 1:
        eul[:, 0] = np.unwrap(eul[:, 0])
    p = np.concatenate([flat[:, :3], eul, flat[:, 7:]], axis=1)
    return p.reshape(q.shape[:-1] + (p.shape[-1],))


class GaitModel:
    """CasADi Functions of one character in OCP coordinates (see the module docstring).

    ``contact_bodies``: the bodies whose contact points may touch the ground; of those, only
    the points within ``sole_tolerance`` of the body's lowest point at rest (the soles of box
    feet) are modelled; all other contact points are *clearance points*.

    Functions (SX, one trajectory point each):

    - ``dynamics(p, v, a, u) -> r (nv)``: residual of the equations of motion [N, N m]
    - ``kinematics(p, v) -> dp (nv)``: dp/dt (Euler angle rates from the body angular velocity)
    - ``contact(p, v) -> f (nc, 3)``: world force on each modelled contact point [N]
    - ``contact_points(p, v) -> (pos (nc, 3), vel (nc, 3))``
    - ``clearance(p) -> z (ncl)``: height of each clearance point's lowest point [m]
    - ``body_positions(p) -> (nb, 3)`` world body origins [m]
    - ``com(p, v) -> (pos (3), vel (3))`` centre of mass
    """

    def __init__(self, art: Articulation, options: SimOptions | None = None,
                 contact_bodies: tuple[str, ...] = ("foot_l", "foot_r"), sole_tolerance: float = 1e-3):
        self.articulation = art
        self.options = options or SimOptions()
        self.dyn = cd = CasadiDynamics(art, self.options)
        self.nv, self.nq, self.nh = cd.nv, cd.nq, cd.nv - 6
        nv, nh = self.nv, self.nh
        ids = [art.body_index(n) for n in contact_bodies]
        rest_pos = np.array(cd.contact_kinematics(art.rest_q(), np.zeros(nv))[0])
        low = rest_pos[:, 2] - cd.cp_radius
        modelled = []
        for b in ids:
            pts = np.nonzero(cd.cp_body == b)[0]
            if len(pts) == 0:
                raise ValueError(f"{art.name}: body {art.body_names[b]!r} has no contact shape")
            lowest = low[pts].min()
            modelled += [int(i) for i in pts if low[i] <= lowest + sole_tolerance]
        self.contact_index = np.array(sorted(modelled), dtype=int)
        """indices (into the simulator's contact points) of the modelled points"""
        self.contact_body = cd.cp_body[self.contact_index]
        self.contact_feet = tuple(contact_bodies)
        self.contact_foot = np.array([ids.index(int(b)) for b in self.contact_body])
        """which of ``contact_bodies`` each modelled point belongs to"""
        y = rest_pos[self.contact_index, 1]
        self.left_foot = int(np.argmax([y[self.contact_foot == j].mean() for j in range(len(ids))]))
        """which of ``contact_bodies`` is on the left at rest (+y: Z up, X forward, Y left)"""
        self.clearance_index = np.array([i for i in range(cd.ncp) if i not in set(modelled)], dtype=int)
        self.nc, self.ncl = len(self.contact_index), len(self.clearance_index)
        self.cutoff = CONTACT_CUTOFF * self.options.contact_width
        """above this height a contact point carries exactly zero force in the simulator [m]"""

        SX = ca.SX
        p, v, a, u = SX.sym("p", nv), SX.sym("v", nv), SX.sym("a", nv), SX.sym("u", nh)
        q = self.q_sx(p)
        f_all = cd.contact_forces(q, v, 0)
        f = SX.zeros(cd.ncp, 3)
        for i in self.contact_index:
            f[int(i), :] = f_all[int(i), :]
        tau_id = cd.inverse_dynamics(q, v, a, f)
        pp, pv = cd.contact_kinematics(q, v)
        tau_a = ca.vertcat(SX.zeros(6), u) - ca.DM(art.dof_damping) * v + cd.limit_torques(q, v, 0)
        F = ca.Function
        self.dynamics = F("gait_dynamics", [p, v, a, u], [tau_id - tau_a], ["p", "v", "a", "u"], ["r"])
        # the contact law as residuals of given forces: normal f_z = f_n(depth, u_z) (the
        # simulator's spring times Hunt-Crossley factor) and friction in the implicit form
        # f_t sqrt(|u_t|^2 + eps^2) + mu f_z u_t = 0, the simulator's regularised Coulomb law
        # multiplied by sqrt(|u_t|^2 + eps^2) > 0 (the same solutions, far less curvature)
        o = self.options
        fl_ = SX.sym("f", 3 * self.nc)
        res = []
        for k, i in enumerate(self.contact_index):
            i = int(i)
            z = pp[i, 2]
            uc = pv[i, :]
            depth = float(cd.cp_radius[i]) - z
            far = depth < -CONTACT_CUTOFF * o.contact_width
            fs = ca.if_else(far, 0.0, o.contact_stiffness * o.contact_width * softplus(depth / o.contact_width))
            damp = softplus(BETA * (1.0 - uc[2] / o.contact_damping_velocity)) / BETA
            fx, fy, fz = fl_[3 * k], fl_[3 * k + 1], fl_[3 * k + 2]
            root = ca.sqrt(uc[0] ** 2 + uc[1] ** 2 + o.friction_velocity ** 2)
            res += [(fx * root + o.friction * fz * uc[0]) / o.friction_velocity,
                    (fy * root + o.friction * fz * uc[1]) / o.friction_velocity,
                    fz - fs * damp]
        self.contact_residual = F("gait_contact_residual", [p, v, fl_], [ca.vertcat(*res)], ["p", "v", "f"], ["r"])
        """(3 nc,) residual of the contact law for given forces f (zero where f = contact(p, v)) [N]"""
        fl = SX.sym("f", 3 * self.nc)
        fp = SX.zeros(cd.ncp, 3)
        for k, i in enumerate(self.contact_index):
            fp[int(i), :] = fl[3 * k: 3 * k + 3].T
        self.dynamics_forces = F("gait_dynamics_forces", [p, v, a, u, fl],
                                 [cd.inverse_dynamics(q, v, a, fp) - tau_a], ["p", "v", "a", "u", "f"], ["r"])
        """the residual with given contact forces ``f`` (3 nc,): (x, y, z) of each modelled point"""
        self.kinematics = F("gait_kinematics", [p, v], [self._pdot(p, v)], ["p", "v"], ["dp"])
        fc = f_all[[int(i) for i in self.contact_index], :]
        self.contact = F("gait_contact", [p, v], [fc], ["p", "v"], ["f"])
        sel = [int(i) for i in self.contact_index]
        self.contact_points = F("gait_contact_points", [p, v], [pp[sel, :], pv[sel, :]], ["p", "v"], ["pos", "vel"])
        clr = [int(i) for i in self.clearance_index]
        self.clearance = F("gait_clearance", [p], [pp[clr, 2] - ca.DM(cd.cp_radius[clr])], ["p"], ["z"])
        bp, _ = cd.fk(q)
        self.body_positions = F("gait_body_positions", [p], [bp], ["p"], ["pos"])
        m = art.body_mass
        com = SX.zeros(3)
        bq = cd.fk(q)[1]
        for b in range(art.body_count):
            c = bp[b, :].T + qrot(bq[b, :].T, ca.DM(art.body_com[b]))
            com += m[b] * c
        com /= m.sum()
        comv = ca.jtimes(com, p, self._pdot(p, v))
        self.com = F("gait_com", [p, v], [com, comv], ["p", "v"], ["pos", "vel"])
        self.total_mass = float(m.sum())

    @staticmethod
    def q_sx(p):
        return ca.vertcat(p[0:3], euler_quat_sx(p[3], p[4], p[5]), p[6:])

    @staticmethod
    def _pdot(p, v):
        roll, pitch = p[5], p[4]
        w = v[3:6]
        sr, cr = ca.sin(roll), ca.cos(roll)
        cp, tp = ca.cos(pitch), ca.tan(pitch)
        t = w[1] * sr + w[2] * cr
        dyaw = t / cp
        dpitch = w[1] * cr - w[2] * sr
        droll = w[0] + t * tp
        return ca.vertcat(v[0:3], dyaw, dpitch, droll, v[6:])

    # ------------------------------------------------------------------------------------
    def euler_rates_to_body(self, p: np.ndarray, dp: np.ndarray) -> np.ndarray:
        """body angular velocity (..., 3) from Euler angle rates (numpy)"""
        yaw_d, pitch_d, roll_d = dp[..., 3], dp[..., 4], dp[..., 5]
        pitch, roll = p[..., 4], p[..., 5]
        sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
        return np.stack([roll_d - yaw_d * sp, pitch_d * cr + yaw_d * sr * cp, -pitch_d * sr + yaw_d * cr * cp], -1)
