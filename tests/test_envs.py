"""diffwalk.envs: the Gymnasium environments pass gymnasium's checks, and their observations and
rewards equal the gradient path's for the same states."""

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from diffwalk.character import load_character
from diffwalk.envs.imitation import ImitationEnv
from diffwalk.envs.vec_env import ImitationGymEnv, ImitationVectorEnv
from diffwalk.learn.playback import make_playback


@pytest.fixture(scope="module")
def setup():
    from diffwalk.learn.reference import load_reference

    art = load_character("walker")
    ref, _ = load_reference("mocap/walk.bvh", art)
    return art, make_playback(ref, art)


def test_gym_env_passes_check_env(setup):
    art, pb = setup
    env = ImitationGymEnv(ImitationEnv(art, pb, worlds=1, seed=0))
    check_env(env, skip_render_check=True)
    env.close()


def test_vector_env_api(setup):
    art, pb = setup
    venv = ImitationVectorEnv(ImitationEnv(art, pb, worlds=3, seed=0))
    obs, info = venv.reset(seed=5)
    assert obs.shape == (3, venv.single_observation_space.shape[0]) and obs.dtype == np.float32
    assert venv.observation_space.contains(obs)
    obs2, _ = venv.reset(seed=5)
    np.testing.assert_array_equal(obs, obs2)  # seeded resets repeat
    a = venv.action_space.sample()
    assert a.shape == (3, art.action_size)
    for _ in range(3):
        obs, rew, term, trunc, info = venv.step(a)
        assert obs.shape == (3, venv.single_observation_space.shape[0]) and obs.dtype == np.float32
        assert rew.shape == (3,) and term.shape == (3,) and trunc.shape == (3,)
        assert term.dtype == bool and np.all(np.isfinite(rew)) and np.all((rew >= -1) & (rew <= 1))
        assert info["pose_error_m"].shape == (3,)
    # an early termination resets the world within the step (SAME_STEP autoreset)
    big = np.ones((3, art.action_size), np.float32)
    for _ in range(30):
        obs, rew, term, trunc, info = venv.step(big)
        if term.any():
            break
    assert term.any(), "full-strength extreme targets should make the walker fall"
    assert np.all(rew[term] == -1.0) and info["_final_obs"][term].all()
    assert not np.array_equal(info["final_obs"][term], obs[term])
    venv.close()


def test_vector_env_equals_gradient_path(setup):
    art, pb = setup
    W = 4
    grad_env = ImitationEnv(art, pb, worlds=W, seed=1)
    venv = ImitationVectorEnv(ImitationEnv(art, pb, worlds=W, seed=2))
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    # the same states in both (off the reference, so that the terms are not trivial)
    k = torch.tensor([0, 17, 40, 71])
    r = pb.at(k)
    q = r["q"].clone()
    q[:, 7:] += torch.tensor(rng.normal(scale=0.05, size=(W, art.hinge_count)), dtype=q.dtype)
    qd = r["qd"] + torch.tensor(rng.normal(scale=0.1, size=(W, art.dof_count)), dtype=q.dtype)
    for e in (grad_env, venv.env):
        e.set_state(q, qd, k)
    obs_g = grad_env.observe()
    obs_v, _ = venv.env.observe().numpy(), None
    np.testing.assert_array_equal(obs_g.detach().numpy(), obs_v)
    action = torch.tensor(rng.uniform(-0.3, 0.3, size=(W, art.action_size)), dtype=torch.float32)
    a = action.clone().requires_grad_(True)  # the differentiable (taped) path
    res = grad_env.step(a)
    assert res.loss.requires_grad
    obs_vec, rew_vec, term_vec, _, info = venv.step(action.numpy())
    assert not term_vec.any()
    np.testing.assert_allclose(grad_env.observe().detach().numpy(), obs_vec, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res.reward.numpy(), rew_vec, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res.pose_error.numpy(), info["pose_error_m"], rtol=0, atol=1e-7)
    # and the gradient path really has gradients w.r.t. the actions
    res.loss.sum().backward()
    assert a.grad is not None and torch.isfinite(a.grad).all() and a.grad.abs().sum() > 0
    grad_env.close()
    venv.close()


def test_effort_loss_is_the_drive_law_over_the_limits(setup):
    from diffwalk.learn.config import LossConfig

    art, pb = setup
    art = art.with_strength("human")
    env = ImitationEnv(art, pb, loss_cfg=LossConfig(effort=1.0), worlds=2, seed=0, sim_threads=1)
    a = torch.full((2, art.action_size), 0.3, requires_grad=True)
    target, _ = env.actions_to_control(a.detach())  # the targets of this decision
    r = env.step(a)
    assert "effort" in r.terms
    d = np.nonzero(art.dof_joint >= 0)[0]
    q, qd = env.q.detach().double().numpy(), env.qd.detach().double().numpy()
    t = art.dof_stiffness[d] * (target.double().numpy()[:, d] - q[:, d + 1]) - art.dof_drive_damping[d] * qd[:, d]
    n2 = np.stack([np.bincount(art.dof_joint[d], weights=t[w] ** 2, minlength=art.joint_count) for w in range(2)])
    np.testing.assert_allclose(r.terms["effort"].double().numpy(), (n2 / art.joint_max_force ** 2).mean(1), rtol=1e-4)
    r.loss.sum().backward()
    assert a.grad is not None and float(a.grad.abs().sum()) > 0
    env.close()
