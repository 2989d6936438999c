"""The CasADi dynamics (diffwalk.trajopt) against the Warp simulator, in float64.

One CasADi step equals one Warp step at random states (with contacts active and not, drives
clamped and not, joints near their limits), CasADi's Jacobian of the step equals the Warp
tape's, and a CasADi model with a 1% stiffer ground does not: the comparison has teeth.
The continuous-time pieces are checked against the step (its derivative in h at h = 0),
each other and the numpy kinematics.
"""

import dataclasses
import functools
import time

import casadi as ca
import numpy as np
import pytest
import warp as wp

from diffwalk.character import forward_kinematics, load_character
from diffwalk.character.articulation import quat_from_axis_angle, quat_mul, quat_to_matrix
from diffwalk.sim import Model, Scratch, Simulator
from diffwalk.sim.terms import dynamics_terms
from diffwalk.trajopt import CasadiDynamics

H = 1.0 / 600.0
"""the simulator's substep: 75 Hz physics, 8 substeps"""
N_STATES = 12
STEP_TOL = 1e-8
JAC_TOL = 1e-6


def random_states(cd: CasadiDynamics, n: int, seed: int):
    """n random (q, qd, target, strength, tau): root near standing height with its lowest
    contact point 2 to 15 mm below the ground (state n-2: within the softplus width of the
    surface, state n-1: airborne), hinges
    within their limits (some within a few limit widths of a limit), random velocities."""
    art, o = cd.articulation, cd.options
    rng = np.random.default_rng(seed)
    nv = art.dof_count
    lo, hi = art.dof_lower[6:], art.dof_upper[6:]
    driven = art.dof_joint >= 0
    out = []
    for k in range(n):
        q = np.zeros(art.coord_count)
        q[0:2] = rng.uniform(-2.0, 2.0, size=2)
        yaw = quat_from_axis_angle([0.0, 0.0, 1.0], rng.uniform(-np.pi, np.pi))
        ax = rng.normal(size=3)
        tilt = quat_from_axis_angle(ax / np.linalg.norm(ax), rng.uniform(0.0, 0.3))
        q[3:7] = quat_mul(yaw, tilt) * rng.uniform(0.9, 1.1)  # not normalised: the step normalises
        u = rng.uniform(size=art.hinge_count)
        q[7:] = lo + u * (hi - lo)
        near = rng.uniform(size=art.hinge_count) < 0.2
        side = rng.uniform(size=art.hinge_count) < 0.5
        off = np.abs(rng.normal(scale=2.0 * o.limit_width, size=art.hinge_count))
        q[7:] = np.where(near, np.where(side, lo + off, hi - off), q[7:])
        pz = np.array(cd.contact_kinematics(q, np.zeros(nv))[0])[:, 2]
        depth = rng.uniform(0.002, 0.015)
        if k == n - 2:
            depth = rng.uniform(-2.0, 2.0) * o.contact_width
        if k == n - 1:
            depth = -0.05
        q[2] = -np.min(pz - cd.cp_radius) - depth
        v = 0.02 if k % 2 == 0 else 1.0  # slow states keep their contacts pressed
        qd = np.concatenate([rng.normal(scale=0.5 * v, size=3), rng.normal(scale=v, size=3),
                             rng.normal(scale=2.0 * v, size=art.hinge_count)])
        target = np.zeros(nv)
        target[6:] = rng.uniform(lo, hi)
        target *= driven
        strength = rng.uniform(0.0, 1.0, size=cd.nj)
        tau = rng.normal(scale=5.0, size=nv)
        out.append((q, qd, target, strength, tau))
    return [np.array(x) for x in zip(*out)]


def warp_step_and_jacobian(model: Model, Q, QD, T, S, TAU, h):
    """one batched Warp step (world = state) and the tape Jacobian d(q', qd') / d(q, qd, target,
    strength), one backward pass per output row for all worlds at once"""
    sim = Simulator(model)
    W = Q.shape[0]
    nq, nv = model.coord_count, model.dof_count
    s_in, s_out = model.state(W, requires_grad=True), model.state(W, requires_grad=True)
    c = model.control(W, requires_grad=True)
    s_in.q.assign(Q)
    s_in.qd.assign(QD)
    c.target.assign(T)
    c.strength.assign(S)
    c.tau.assign(TAU)
    scratch = Scratch(model, W, True)
    tape = wp.Tape()
    with tape:
        sim.step(s_in, s_out, c, h, scratch=scratch)
    qn, qdn, cp = s_out.q.numpy().copy(), s_out.qd.numpy().copy(), scratch.cp_force.numpy().copy()
    rows = []
    for k in range(nq + nv):
        gq, gqd = np.zeros((W, nq)), np.zeros((W, nv))
        (gq if k < nq else gqd)[:, k if k < nq else k - nq] = 1.0
        tape.backward(grads={s_out.q: wp.array(gq, dtype=wp.float64), s_out.qd: wp.array(gqd, dtype=wp.float64)})
        rows.append(np.concatenate([s_in.q.grad.numpy(), s_in.qd.grad.numpy(), c.target.grad.numpy(),
                                    c.strength.grad.numpy()], axis=1))
        tape.zero()
    J = np.stack(rows, axis=1)  # (W, nq + nv, nq + 2 nv + nj)
    return qn, qdn, cp, J


def step_errors(qn_c, qdn_c, qn_w, qdn_w):
    """(max absolute error of q', max error of qd' relative to its largest entry)"""
    eq = np.max(np.abs(qn_c - qn_w))
    eqd = np.max(np.abs(qdn_c - qdn_w)) / np.max(np.abs(qdn_w))
    return eq, eqd


def jacobian_error(Jc, Jw, groups):
    """largest error per (output row, input group) block relative to that block's largest
    entry (blocks that are zero in Warp: relative to the row's largest entry)"""
    worst = 0.0
    for r in range(Jw.shape[0]):
        row_scale = np.max(np.abs(Jw[r]))
        for g0, g1 in groups:
            scale = max(np.max(np.abs(Jw[r, g0:g1])), 1e-9 * row_scale, 1e-300)
            worst = max(worst, np.max(np.abs(Jc[r, g0:g1] - Jw[r, g0:g1])) / scale)
    return worst


class Case:
    def __init__(self, name):
        self.name = name
        self.art = load_character(name)
        t0 = time.perf_counter()
        self.cd = CasadiDynamics(self.art)
        self.t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.jac = self.cd.step_jacobian
        self.t_build_jac = time.perf_counter() - t0
        self.model = Model(self.art, dtype="float64")
        self.states = random_states(self.cd, N_STATES, seed=1 if name == "walker" else 2)
        t0 = time.perf_counter()
        self.warp = warp_step_and_jacobian(self.model, *self.states, H)
        self.t_warp = time.perf_counter() - t0
        nq, nv, nj = self.cd.nq, self.cd.nv, self.cd.nj
        self.groups = [(0, nq), (nq, nq + nv), (nq + nv, nq + 2 * nv), (nq + 2 * nv, nq + 2 * nv + nj)]

    def casadi_step(self, cd, i):
        q, qd, t, s, tau = (x[i] for x in self.states)
        qn, qdn = cd.step(q, qd, t, s, tau, H)
        return np.array(qn).ravel(), np.array(qdn).ravel()


@functools.cache
def get_case(name):
    """one Case per character for the whole module (building the CasADi Functions takes seconds)"""
    return Case(name)


@pytest.fixture(scope="module", params=["walker", "ybot"])
def case(request):
    return get_case(request.param)


def test_states_cover_contact_drive_clamp_and_limits(case):
    cd = case.cd
    _, _, cp, _ = case.warp
    fz = cp[:, :, 2]
    assert np.all(np.max(fz[:-2:2], axis=1) > 10.0)  # every slow state but the last two presses a point
    assert np.all(np.min(fz, axis=1) < 1e-3)  # ... and has points off the ground
    assert 1e-3 < np.max(fz[-2]) < 100.0  # a point within the softplus width of the ground
    assert np.all(fz[-1] < 1e-6)  # the airborne state
    clamped = nominal = near_limit = 0
    for i in range(N_STATES):
        q, qd, t, s, tau = (x[i] for x in case.states)
        tau_d = np.array(cd.drive_torques(q, qd, t, s, H)).ravel()
        a = case.art
        tnom = a.dof_stiffness * (t - q[1:] - H * qd) - a.dof_drive_damping * qd
        alpha = np.divide(tau_d, tnom, out=np.ones_like(tnom), where=np.abs(tnom) > 0)[a.dof_joint >= 0]
        clamped += np.count_nonzero(alpha < 0.5)
        nominal += np.count_nonzero(alpha > 0.99)
        near_limit += np.count_nonzero(np.abs(np.array(cd.limit_torques(q, qd, H)).ravel()) > 1.0)
    assert clamped > 0 and nominal > 0 and near_limit > 0


def test_one_casadi_step_equals_one_warp_step(case):
    qn_w, qdn_w, cp_w, _ = case.warp
    worst_q = worst_qd = worst_f = 0.0
    for i in range(N_STATES):
        qn, qdn = case.casadi_step(case.cd, i)
        eq, eqd = step_errors(qn, qdn, qn_w[i], qdn_w[i])
        q, qd = case.states[0][i], case.states[1][i]
        f = np.array(case.cd.contact_forces(q, qd, H))
        ef = np.max(np.abs(f - cp_w[i])) / max(np.max(np.abs(cp_w[i])), 1.0)
        worst_q, worst_qd, worst_f = max(worst_q, eq), max(worst_qd, eqd), max(worst_f, ef)
    print(f"{case.name}: step |dq| {worst_q:.1e}, |dqd|/|qd| {worst_qd:.1e}, contact force {worst_f:.1e}")
    assert worst_q <= STEP_TOL
    assert worst_qd <= STEP_TOL
    assert worst_f <= STEP_TOL


def test_casadi_step_equals_warp_step_at_another_step_length(case):
    """h is an input of the CasADi step: a 75 Hz physics step without substeps"""
    h = 1.0 / 75.0
    sim = Simulator(case.model)
    Q, QD, T, S, TAU = case.states
    a, b, c = case.model.state(N_STATES), case.model.state(N_STATES), case.model.control(N_STATES)
    a.q.assign(Q)
    a.qd.assign(QD)
    c.target.assign(T)
    c.strength.assign(S)
    c.tau.assign(TAU)
    sim.step(a, b, c, h)
    qn_w, qdn_w = b.q.numpy(), b.qd.numpy()
    for i in range(N_STATES):
        qn, qdn = case.cd.step(Q[i], QD[i], T[i], S[i], TAU[i], h)
        eq, eqd = step_errors(np.array(qn).ravel(), np.array(qdn).ravel(), qn_w[i], qdn_w[i])
        assert eq <= STEP_TOL and eqd <= STEP_TOL, (i, eq, eqd)


def test_casadi_step_jacobian_equals_warp_tape(case):
    *_, Jw = case.warp
    worst = 0.0
    for i in range(N_STATES):
        q, qd, t, s, tau = (x[i] for x in case.states)
        Jc = np.array(case.jac(q, qd, t, s, tau, H))
        assert np.all(np.isfinite(Jw[i]))
        worst = max(worst, jacobian_error(Jc, Jw[i], case.groups))
    print(f"{case.name}: Jacobian rel err {worst:.1e} (build {case.t_build:.2f} s + Jacobian "
          f"{case.t_build_jac:.2f} s, Warp step + {Jw.shape[1]} backward passes {case.t_warp:.2f} s)")
    assert worst <= JAC_TOL


def test_a_one_percent_stiffer_ground_does_not_match():
    case = get_case("walker")
    o = case.cd.options
    wrong = CasadiDynamics(case.art, dataclasses.replace(o, contact_stiffness=1.01 * o.contact_stiffness))
    qn_w, qdn_w, _, Jw = case.warp
    jw = wrong.step_jacobian
    pressed = [i for i in range(N_STATES) if np.max(case.warp[2][i, :, 2]) > 10.0]
    assert len(pressed) >= N_STATES // 2 - 1
    for i in pressed:
        qn, qdn = case.casadi_step(wrong, i)
        eq, eqd = step_errors(qn, qdn, qn_w[i], qdn_w[i])
        assert eqd > 100 * STEP_TOL, (i, eq, eqd)
        q, qd, t, s, tau = (x[i] for x in case.states)
        assert jacobian_error(np.array(jw(q, qd, t, s, tau, H)), Jw[i], case.groups) > 100 * JAC_TOL
    # in the air the ground's stiffness does not matter
    qn, qdn = case.casadi_step(wrong, N_STATES - 1)
    assert max(step_errors(qn, qdn, qn_w[-1], qdn_w[-1])) <= STEP_TOL


def test_continuous_time_pieces(case):
    """d(step)/dh at h = 0 is (qdot, forward_dynamics); inverse dynamics inverts forward
    dynamics; J_c^T f from the contact point velocities; fk against the numpy kinematics;
    M and c against the Warp step's own (diffwalk.sim.terms)"""
    cd, art = case.cd, case.art
    fwd = cd.step.forward(1)
    qs = ca.SX.sym("q", cd.nq)
    qds = ca.SX.sym("qd", cd.nv)
    pv = cd.contact_kinematics(qs, qds)[1]
    jac_c = ca.Function("jac_c", [qs, qds], [ca.jacobian(ca.vec(pv.T), qds)])
    for i in range(4):
        q, qd, t, s, tau = (x[i] for x in case.states)
        qn, qdn = cd.step(q, qd, t, s, tau, 0.0)
        zeros = [np.zeros(cd.nq), np.zeros(cd.nv), np.zeros(cd.nv), np.zeros(cd.nj), np.zeros(cd.nv), 1.0]
        dq_dh, dqd_dh = (np.array(x).ravel() for x in fwd(q, qd, t, s, tau, 0.0, qn, qdn, *zeros))
        qdd = np.array(cd.forward_dynamics(q, qd, t, s, tau)).ravel()
        np.testing.assert_allclose(dqd_dh, qdd, rtol=0, atol=1e-9 * np.max(np.abs(qdd)))
        np.testing.assert_allclose(dq_dh, np.array(cd.qdot(q, qd)).ravel(), rtol=0, atol=1e-12 * np.max(np.abs(qd)))
        f0 = np.array(cd.contact_forces(q, qd, 0.0))
        tau_a = np.array(cd.applied_torques(q, qd, t, s, tau, 0.0)).ravel()
        tau_id = np.array(cd.inverse_dynamics(q, qd, qdd, f0)).ravel()
        np.testing.assert_allclose(tau_id, tau_a, rtol=0, atol=1e-9 * np.max(np.abs(tau_a)))
        # generalized contact force: J_c^T f with J_c = d(point velocities)/d(qd)
        fr = np.random.default_rng(i).normal(size=(cd.ncp, 3))
        tc = np.array(cd.contact_generalized(q, fr)).ravel()
        np.testing.assert_allclose(tc, np.array(jac_c(q, qd)).T @ fr.ravel(), rtol=0, atol=1e-10 * np.max(np.abs(tc)))
        lin = (np.array(cd.inverse_dynamics(q, qd, np.zeros(cd.nv), fr)) - np.array(cd.bias(q, qd))).ravel()
        np.testing.assert_allclose(lin, -tc, rtol=0, atol=1e-9 * np.max(np.abs(tc)))
        # kinematics against the numpy reference
        pos, quat = (np.array(x) for x in cd.fk(q))
        pos_np, rot_np = forward_kinematics(art, q)
        np.testing.assert_allclose(pos, pos_np, atol=1e-12)
        np.testing.assert_allclose(np.stack([quat_to_matrix(x) for x in quat]), rot_np, atol=1e-12)
    # mass matrix and bias against those read off the Warp step (contact, drives, limits off)
    q, qd = case.states[0][0], case.states[1][0]
    q = q.copy()
    q[3:7] /= np.linalg.norm(q[3:7])
    M_w, c_w = dynamics_terms(art, q, qd)
    M = np.array(cd.mass_matrix(q))
    np.testing.assert_allclose(M, M.T, atol=0)
    np.testing.assert_allclose(M, M_w, atol=1e-9 * np.max(np.abs(M_w)))
    np.testing.assert_allclose(np.array(cd.bias(q, qd)).ravel(), c_w, atol=1e-8 * np.max(np.abs(c_w)))
    assert np.all(np.linalg.eigvalsh(M) > 0)
