"""A world whose state becomes non-finite during training (an exploding contact) is reset like a
terminated one, kept out of the loss and the gradient, and counted; no NaN reaches a saved
policy. Tiny runs: a few seconds."""

import math

import numpy as np
import pytest
import torch

from diffwalk.character import load_character
from diffwalk.envs.imitation import ImitationEnv
from diffwalk.learn.config import EnvConfig, LossConfig, PolicyConfig
from diffwalk.learn.playback import make_playback
from diffwalk.learn.policy import MLPPolicy
from diffwalk.learn.train import train

CLIP = "mocap/walk.bvh"
BAD = 1
"""the world that blows up"""


@pytest.fixture(scope="module")
def walker():
    return load_character("walker")


@pytest.fixture(scope="module")
def playback(walker):
    from diffwalk.learn.reference import load_reference

    ref, _ = load_reference(CLIP, walker)
    return make_playback(ref, walker)


def _blow_up(env, monkeypatch, at_call: int):
    """world BAD's state becomes NaN after the ``at_call``-th decision, through the autograd
    graph (q * NaN): unmasked, the NaN reaches the loss and the gradient of every parameter"""
    real = env.sim.step
    calls = {"n": 0}

    def step(q, qd, *args, **kw):
        q, qd = real(q, qd, *args, **kw)
        calls["n"] += 1
        if calls["n"] == at_call:
            blow = torch.ones_like(q)
            blow[BAD] = float("nan")
            q = q * blow
        return q, qd

    monkeypatch.setattr(env.sim, "step", step)
    return calls


def _finite(module_or_sd) -> bool:
    sd = module_or_sd.state_dict() if hasattr(module_or_sd, "state_dict") else module_or_sd
    return all(bool(torch.isfinite(v).all()) for v in sd.values() if v.is_floating_point())


def _env_policy(walker, playback, worlds=4):
    torch.manual_seed(0)
    env = ImitationEnv(walker, playback, EnvConfig(), LossConfig(), worlds=worlds, seed=0)
    pol = MLPPolicy(env.observation_size, env.action_size, PolicyConfig(hidden=(32,)))
    return env, pol


def test_a_nan_world_is_reset_counted_and_kept_out_of_loss_and_gradient(walker, playback, monkeypatch):
    env, pol = _env_policy(walker, playback)
    _blow_up(env, monkeypatch, at_call=2)  # the second decision of the first window of 2
    masks = []
    real_replay = env.replay

    def replay(mask):
        masks.append(mask.clone())
        real_replay(mask)

    monkeypatch.setattr(env, "replay", replay)
    state = train(env, policy=pol, horizon=2, max_env_steps=16, lr=1e-3, lr_final=1e-3, log=lambda s: None)
    h = state["history"]
    assert state["nan_world_resets"] == 1 and h[-1]["train/nan_world_resets"] == 1
    assert state["skipped_batches"] == 0  # the window with the NaN world still updated the policy
    assert all(math.isfinite(m["train/loss"]) and math.isfinite(m["train/grad_norm"]) for m in h)
    assert all(math.isfinite(m["train/pose_error_m"]) for m in h)
    # only the NaN world was put back on the reference at that decision; the others went on
    assert masks[1][BAD] and not masks[1][[w for w in range(4) if w != BAD]].any()
    assert torch.isfinite(env.q).all() and torch.isfinite(env.qd).all()
    assert _finite(pol) and _finite(state["policy"])
    env.close()


def test_an_update_that_makes_parameters_non_finite_is_undone(walker, playback):
    env, pol = _env_policy(walker, playback)
    before = [p.detach().clone() for p in pol.parameters()]
    said = []
    # an infinite learning rate: finite gradients, non-finite parameters after every Adam step
    state = train(env, policy=pol, horizon=2, max_env_steps=16, lr=math.inf, lr_final=1e-3, lr_decay_steps=10**6,
                  log=said.append)
    assert state["skipped_batches"] == 2
    assert any("restored the last finite" in s for s in said)
    assert _finite(pol) and _finite(state["policy"])
    assert all(torch.equal(a, b.detach()) for a, b in zip(before, pol.parameters()))
    env.close()


def test_a_non_finite_policy_is_never_written(tmp_path, capsys):
    from diffwalk.learn.runfiles import finite_weights, save_finite_policy

    good = {"w": torch.ones(3), "steps": torch.tensor(4)}
    bad = {"w": torch.tensor([1.0, float("nan"), 2.0]), "steps": torch.tensor(4)}
    path = tmp_path / "policy.pt"
    assert not save_finite_policy(bad, path) and not path.exists()
    assert save_finite_policy(good, path)
    assert not save_finite_policy(bad, path)
    assert "non-finite" in capsys.readouterr().err
    kept = torch.load(path, weights_only=True)
    assert torch.equal(kept["w"], good["w"])
    assert finite_weights(good) and not finite_weights(bad) and not finite_weights(None)


def test_the_vector_env_resets_a_nan_world_without_nan_observations(walker, playback, monkeypatch):
    from diffwalk.envs.vec_env import ImitationVectorEnv

    env, _ = _env_policy(walker, playback)
    venv = ImitationVectorEnv(env)
    venv.reset(seed=0)
    _blow_up(env, monkeypatch, at_call=1)
    obs, rew, term, trunc, infos = venv.step(np.zeros((4, env.action_size), dtype=np.float32))
    assert infos["nonfinite"][BAD] and infos["nonfinite"].sum() == 1
    assert term[BAD] and rew[BAD] == -1.0 and infos["_final_obs"][BAD]
    assert np.isfinite(obs).all() and np.isfinite(infos["final_obs"]).all() and np.isfinite(rew).all()
    assert not term[[w for w in range(4) if w != BAD]].any()
    venv.close()
