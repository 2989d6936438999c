"""Drive torques as applied (the effort accumulator), the joint torque limit as a bound on the
norm of a joint's drive torques, and the per-world scale factors of Control.scale."""

import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.sim import Effort, Model, SimOptions, Simulator
from diffwalk.sim.terms import dynamics_terms

H = 1.0 / 600.0


def _random_state(art, rng):
    q = art.rest_q()
    q[7:] = rng.uniform(0.7 * art.dof_lower[6:], 0.7 * art.dof_upper[6:])
    qd = rng.normal(size=art.dof_count)
    return q, qd


@pytest.mark.parametrize("name", ["walker", "humanoid3d"])
def test_applied_drive_torque_is_what_moves_the_body(name):
    # contact, limits and passive damping off: M (qd' - qd) / h + c(q, qd) is the drive torque
    art = load_character(name).with_strength("auto")
    art = art.replace(dof_damping=np.zeros(art.dof_count))
    opts = SimOptions(contact=False, limit_stiffness=0.0, limit_damping=0.0)
    model = Model(art, options=opts, dtype="float64")
    sim = Simulator(model)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, qd = _random_state(art, rng)
        a, b, c = model.state(1), model.state(1), model.control(1)
        a.q.assign(q[None])
        a.qd.assign(qd[None])
        tg = np.zeros(art.dof_count)
        tg[6:] = rng.uniform(art.dof_lower[6:], art.dof_upper[6:])
        c.target.assign(tg[None])
        eff = model.effort(1)
        sim.simulate(a, b, c, H, 1, effort=eff)
        e = Effort.from_array(model, eff)
        tau = e.impulse[0] / H
        M, bias = dynamics_terms(art, q, qd)
        dv = (b.qd.numpy()[0] - qd) / H
        expected = M @ dv + bias
        np.testing.assert_allclose(tau, expected, atol=1e-6 * np.abs(expected).max())
        assert np.allclose(e.peak[0], np.abs(tau))
        assert e.seconds[0] == pytest.approx(H)


def test_joint_torque_norm_stays_below_the_limit():
    # targets far away saturate every drive: each joint's torque norm stays at its limit, not
    # at sqrt(axes) times it as a per-axis clamp would allow
    art = load_character("humanoid3d")
    model = Model(art, dtype="float64")
    sim = Simulator(model)
    a, b, c = model.state(1), model.state(1), model.control(1)
    tg = np.zeros(art.dof_count)
    tg[6:] = np.where(np.arange(art.dof_count - 6) % 2 == 0, art.dof_upper[6:], art.dof_lower[6:])
    c.target.assign(tg[None])
    eff = model.effort(1)
    for _ in range(30):
        sim.simulate(a, b, c, H, 10, effort=eff)
        a, b = b, a
    e = Effort.from_array(model, eff)
    lim = np.asarray(art.joint_max_force)
    assert np.all(e.joint_peak_commanded[0] <= lim * (1 + 1e-9))  # the law's own torque: never above
    # within 10 % of the limit in this extreme case: the limit holds for the drive law at the
    # substep's start, the torque as applied is at its new velocity
    assert np.all(e.joint_peak[0] <= lim * 1.10), (e.joint_peak[0], lim)
    saturated = e.joint_peak[0] >= 0.95 * lim  # most do (a hinge may reach its joint limit first)
    assert saturated.sum() >= 5, e.joint_peak[0]
    assert np.all(e.at_limit[0, saturated] > 0)
    three = [j for j in range(art.joint_count) if art.body_dof_count[art.joint_body[j]] == 3]
    assert three and np.all(e.joint_peak[0, three] <= lim[three] * 1.10)  # a per-axis clamp: 1.73


def _rollout(model, scale=None, steps=150):
    sim = Simulator(model)
    a, b, c = model.state(1), model.state(1), model.control(1)
    q = model.articulation.rest_q()
    q[2] += 0.05
    a.q.assign(q[None])
    qd = np.zeros(model.dof_count)
    qd[0] = 0.5
    a.qd.assign(qd[None])
    if scale is not None:
        c.scale.assign(np.asarray(scale, dtype=float)[None])
    for _ in range(steps):
        sim.simulate(a, b, c, H, 4)
        a, b = b, a
    return a.q.numpy()[0], a.qd.numpy()[0]


def test_world_scales_equal_a_changed_model():
    art = load_character("walker").with_strength("human")
    base = SimOptions()
    cases = [
        ((2.0, 1, 1, 1), art.replace(body_mass=art.body_mass * 2, body_inertia=art.body_inertia * 2), base),
        ((1, 3.0, 1, 1), art, SimOptions(contact_stiffness=3 * base.contact_stiffness)),
        ((1, 1, 0.3, 1), art, SimOptions(contact_damping_velocity=base.contact_damping_velocity / 0.3)),
        ((1, 1, 1, 0.5), art, SimOptions(friction=0.5 * base.friction)),
    ]
    ref = _rollout(Model(art, dtype="float64"))
    for scale, art2, opts in cases:
        q1, qd1 = _rollout(Model(art, dtype="float64"), scale)
        q2, qd2 = _rollout(Model(art2, options=opts, dtype="float64"))
        np.testing.assert_allclose(q1, q2, atol=1e-9, err_msg=str(scale))
        np.testing.assert_allclose(qd1, qd2, atol=1e-7, err_msg=str(scale))
        assert np.abs(q1 - ref[0]).max() > 1e-4, scale  # the factor changes the motion
