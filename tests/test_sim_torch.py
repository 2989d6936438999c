"""The torch bridge: gradients through control steps equal finite differences; torch
kinematics equal the numpy reference and the velocities are the time derivative."""

import numpy as np
import pytest
import torch

from diffwalk.character import forward_kinematics, load_character
from diffwalk.sim import Model
from diffwalk.sim.torch_bridge import TorchKinematics, TorchSim


@pytest.fixture(scope="module")
def walker():
    return load_character("walker")


def _loss(tsim, q0, qd0, targets, strength, w):
    q, qd = q0, qd0
    total = 0.0
    for t in range(targets.shape[0]):
        q, qd = tsim.step(q, qd, targets[t], strength)
        total = total + (q * w).sum()
    return total


def test_bridge_gradient_matches_finite_differences(walker):
    tsim = TorchSim(Model(walker, dtype="float64"), substeps=8)
    rng = np.random.default_rng(0)
    q0 = torch.tensor(walker.rest_q()[None] - np.r_[0, 0, 0.001, np.zeros(walker.coord_count - 3)])
    qd0 = torch.tensor(rng.normal(scale=0.1, size=(1, walker.dof_count)), requires_grad=True)
    targets = torch.tensor(rng.uniform(-0.2, 0.2, size=(3, 1, walker.dof_count)), requires_grad=True)
    strength = torch.full((1, walker.joint_count), 0.8, dtype=torch.float64, requires_grad=True)
    w = torch.tensor(rng.normal(size=(1, walker.coord_count)))
    loss = _loss(tsim, q0, qd0, targets, strength, w)
    loss.backward()
    driven = torch.as_tensor(walker.dof_joint >= 0)
    for x, mask in ((targets, driven), (qd0, torch.ones(walker.dof_count, dtype=bool)), (strength, None)):
        v = torch.tensor(rng.normal(size=x.shape))
        if mask is not None:
            v = v * mask
        eps = 1e-6
        with torch.no_grad():
            x += eps * v
            lp = _loss(tsim, q0, qd0, targets, strength, w)
            x -= 2 * eps * v
            lm = _loss(tsim, q0, qd0, targets, strength, w)
            x += eps * v
        fd = (lp - lm) / (2 * eps)
        an = (x.grad * v).sum()
        assert abs(an - fd) <= 1e-6 * max(1.0, abs(fd)), (an, fd)


def test_no_grad_path_equals_taped_path(walker):
    tsim = TorchSim(Model(walker, dtype="float64"))
    q0 = torch.tensor(walker.rest_q()[None])
    qd0 = torch.zeros(1, walker.dof_count, dtype=torch.float64)
    tg = torch.zeros(1, walker.dof_count, dtype=torch.float64)
    st = torch.ones(1, walker.joint_count, dtype=torch.float64)
    with torch.no_grad():
        a = tsim.step(q0, qd0, tg, st)
    b = tsim.step(q0, qd0.requires_grad_(), tg, st)
    torch.testing.assert_close(a[0], b[0].detach(), rtol=0, atol=1e-12)


def test_actions_map_to_limits_and_strength(walker):
    tsim = TorchSim(Model(walker))
    a = torch.ones(2, walker.action_size)
    a[1] = -1
    tg, st = tsim.actions_to_control(a)
    driven = walker.dof_joint >= 0
    np.testing.assert_allclose(tg[0, driven].numpy(), walker.dof_upper[driven], rtol=1e-6)
    np.testing.assert_allclose(tg[1, driven].numpy(), walker.dof_lower[driven], rtol=1e-6)
    assert torch.all(st[0] == 1) and torch.all(st[1] == 0) and st.shape == (2, walker.joint_count)


@pytest.mark.parametrize("name", ["walker", "ybot"])
def test_torch_kinematics(name):
    art = load_character(name)
    rng = np.random.default_rng(1)
    q = np.tile(art.rest_q(), (4, 1))
    r = rng.normal(size=(4, 4))
    q[:, 3:7] = r / np.linalg.norm(r, axis=1, keepdims=True)
    q[:, 7:] = rng.uniform(art.dof_lower[6:], art.dof_upper[6:], size=(4, art.hinge_count))
    qd = rng.normal(size=(4, art.dof_count))
    kin = TorchKinematics(art, torch.float64)
    out = kin(torch.tensor(q), torch.tensor(qd))
    pos, _ = forward_kinematics(art, q)
    np.testing.assert_allclose(out["body_pos"].numpy(), pos, atol=1e-12)
    # velocities are the time derivative of the positions (root angular velocity in the body frame)
    h = 1e-6

    def advance(q, s):
        qn = q.copy()
        qn[:, :3] += s * h * qd[:, :3]
        from diffwalk.character.articulation import quat_from_axis_angle, quat_mul

        for i in range(len(q)):
            w = qd[i, 3:6]
            n = np.linalg.norm(w)
            qn[i, 3:7] = quat_mul(q[i, 3:7], quat_from_axis_angle(w / n, s * h * n))
        qn[:, 7:] += s * h * qd[:, 6:]
        return qn

    cp = kin(torch.tensor(advance(q, 1)))["com_pos"].numpy()
    cm = kin(torch.tensor(advance(q, -1)))["com_pos"].numpy()
    np.testing.assert_allclose(out["com_vel"].numpy(), (cp - cm) / (2 * h), atol=1e-6)


def test_decision_sim_equals_the_torch_bridge(walker):
    """the threaded decision step (recorded launches, two chunks) against TorchSim (one Warp tape):
    the same states and the same gradients, twice (the second call replays the recordings)"""
    from diffwalk.learn.simstep import DecisionSim

    model = Model(walker, dtype="float64")
    dsim = DecisionSim(model, substeps=4, frame_skip=2, physics_hz=75.0, threads=2)
    tsim = TorchSim(model, substeps=8, dt=2.0 / 75.0)
    rng = np.random.default_rng(1)
    W = 3
    q0 = torch.tensor(np.tile(walker.rest_q(), (W, 1)) - np.r_[0, 0, 0.001, np.zeros(walker.coord_count - 3)])
    for _ in range(2):
        qd0 = torch.tensor(rng.normal(scale=0.1, size=(W, walker.dof_count)))
        tg = torch.tensor(rng.uniform(-0.2, 0.2, size=(W, walker.dof_count)))
        st = torch.full((W, walker.joint_count), 0.7, dtype=torch.float64)
        w = torch.tensor(rng.normal(size=(W, walker.coord_count)))
        outs, grads = [], []
        for step in (dsim.step, tsim.step):
            a = [x.clone().requires_grad_(True) for x in (qd0, tg, st)]
            q, qd = step(q0, a[0], a[1], a[2])
            ((q * w).sum() + qd.sum()).backward()
            outs.append((q.detach(), qd.detach()))
            grads.append([x.grad for x in a])
        for x, y in zip(outs[0], outs[1]):
            torch.testing.assert_close(x, y, rtol=1e-12, atol=1e-12)
        for x, y in zip(grads[0], grads[1]):
            torch.testing.assert_close(x, y, rtol=1e-9, atol=1e-9)
    dsim.close()
