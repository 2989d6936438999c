"""One tracker for many clips: the multi-clip playback answers as each clip's own playback does,
starts and episode ends follow each clip, the tracker observes no phase, and ``diffwalk
imitate --multi`` trains one policy, tests it per clip and tracks a clip it was not trained on."""

import json

import numpy as np
import pytest
import torch

from diffwalk.character import load_character
from diffwalk.envs.imitation import ImitationEnv
from diffwalk.learn.config import EnvConfig
from diffwalk.learn.multiclip import STRIDE, MultiPlayback
from diffwalk.learn.playback import make_playback
from diffwalk.learn.reference import load_reference


@pytest.fixture(scope="module")
def setup():
    art = load_character("walker")
    cfg = EnvConfig().for_character(art)
    walk, _ = load_reference("mocap/walk.bvh", art)
    kick, _ = load_reference("mocap/deepmimic/humanoid3d_kick.txt", art)
    a = make_playback(walk, art, hz=cfg.physics_hz)
    b = make_playback(kick, art, hz=cfg.physics_hz)
    assert not a.once and b.once
    return art, cfg, a, b, MultiPlayback([a, b], ["walk", "kick"])


def test_each_clip_answers_as_its_own_playback(setup):
    art, cfg, a, b, mp = setup
    ka = torch.tensor([0, 5, a.frames + 3, 4 * a.frames + 1])
    kb = torch.tensor([0, b.frames - 1, b.frames, b.frames + 77])
    k = torch.cat([MultiPlayback.join(0, ka), MultiPlayback.join(1, kb)])
    r = mp.at(k)
    ra, rb = a.at(ka), b.at(kb)
    for key in ("q", "qd", "body_pos", "body_quat", "body_vel", "com_vel"):
        torch.testing.assert_close(r[key][:4], ra[key], rtol=0, atol=0)
        torch.testing.assert_close(r[key][4:], rb[key], rtol=0, atol=0)
    torch.testing.assert_close(mp.phase(k), torch.cat([a.phase(ka), b.phase(kb)]))
    assert float(mp.phase_angle(k).abs().max()) == 0.0  # no phase observed
    # adding steps stays in the clip
    c, s = MultiPlayback.split(k + 5)
    assert c.tolist() == [0] * 4 + [1] * 4 and torch.equal(s, torch.cat([ka, kb]) + 5)
    # the loop never ends; the kick 0.2 s after its last frame
    hold = int(0.2 * cfg.physics_hz)
    ended = mp.ended(k, hold)
    assert not bool(ended[:4].any())
    assert ended[4:].tolist() == [False, False, False, True]


def test_starts_spread_over_every_clip(setup):
    art, cfg, a, b, mp = setup
    s = mp.spread(16)
    c, f = MultiPlayback.split(torch.as_tensor(s))
    assert c.tolist() == [0, 1] * 8
    assert f[c == 0].tolist() == a.spread(8).tolist() and f[c == 1].tolist() == b.spread(8).tolist()
    g = torch.Generator().manual_seed(0)
    r = mp.random_start(4000, g)
    c, f = MultiPlayback.split(r)
    share = float((c == 1).double().mean())
    assert 0.45 < share < 0.55
    assert int(f[c == 0].max()) < a.frames and int(f[c == 1].max()) < b.frames and int(f.min()) >= 0
    assert int(r.max()) < 2 * STRIDE
    one = MultiPlayback([b])  # one clip: the clip itself (but no phase)
    assert one.frames == b.frames and one.spread(4).tolist() == b.spread(4).tolist()


def test_an_environment_on_many_clips(setup):
    art, cfg, a, b, mp = setup
    env = ImitationEnv(art, mp, cfg, worlds=6, seed=1)
    env.reset(torch.ones(6, dtype=torch.bool), phase_steps=torch.as_tensor(mp.spread(6)))
    c, _ = MultiPlayback.split(env.k)
    assert c.tolist() == [0, 1, 0, 1, 0, 1]
    # each world starts on its own clip's reference
    for w in range(6):
        want = (a if c[w] == 0 else b).at(MultiPlayback.split(env.k[w:w + 1])[1])["q"][0].clone()
        want[7:] = torch.clamp(want[7:], torch.as_tensor(art.dof_lower[6:]), torch.as_tensor(art.dof_upper[6:]))
        got = env.q[w].clone()
        assert 0.0 <= float(got[2] - want[2]) < 0.01  # lifted where a foot dips into the floor
        got[2] = want[2]
        torch.testing.assert_close(got, want.to(env.q.dtype))  # (inside the joint limits)
    from diffwalk.learn.observations import observation_groups

    obs = env.observe()
    groups = observation_groups(art)
    i = [n for n, _ in groups].index("phase")
    off = sum(size for _, size in groups[:i])
    np.testing.assert_allclose(obs[:, off:off + 2].numpy(), np.tile([0.0, 1.0], (6, 1)), atol=1e-6)
    r = env.step(torch.zeros(6, env.action_size))
    assert r.loss.shape == (6,) and bool(torch.isfinite(r.loss).all())
    env.close()


def test_multi_command_trains_one_policy_and_tracks_another_clip(tmp_path, capsys):
    from diffwalk.cli import main

    out = tmp_path / "multi"
    rc = main(["imitate", "--multi", "mocap/walk.bvh", "mocap/deepmimic/humanoid3d_kick.txt",
               "--track", "mocap/deepmimic/humanoid3d_walk.txt", "--quick", "--no-progress", "--out", str(out),
               "--set", "gradient.max_env_steps=192", "--set", "gradient.worlds=8", "--set", "eval.starts=4",
               "--set", "eval.seconds=2", "--set", "gradient.eval_seconds=1"])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    rows = {r["name"]: r for r in m["clips"]}
    assert set(rows) == {"walk", "humanoid3d_kick", "humanoid3d_walk"}
    assert rows["walk"]["split"] == "train" and rows["humanoid3d_walk"]["split"] == "track"
    assert rows["humanoid3d_kick"]["episode"] == "whole" and rows["walk"]["episode"] == "loop"
    assert rows["walk"]["seconds"] == 2 and rows["walk"]["starts"] == 4
    for r in rows.values():
        assert 0 <= r["pose_error_m"] < 1.0 and 0 <= r["starts_without_fall"] <= r["starts"]
    assert m["time/env_steps"] >= 192
    for f in ("policy.pt", "summary.md", "summary.png", "learning_curve.png", "history.csv", "multi.json",
              "references/walk.npz", "references/humanoid3d_walk.npz", "config.json"):
        assert (out / f).is_file(), f
    # a finished run tracks another clip on --resume, without training
    before = (out / "policy.pt").read_bytes()
    rc = main(["imitate", "--multi", "--resume", "--out", str(out), "--no-progress",
               "--track", "mocap/cmu_maxfriendly_bvh11/scaled_131_02.bvh"])
    assert rc == 0 and (out / "policy.pt").read_bytes() == before
    m2 = json.loads((out / "metrics.json").read_text())
    assert {r["name"] for r in m2["clips"]} == set(rows) | {"scaled_131_02"}
    assert m2["time/env_steps"] == m["time/env_steps"]
    for r in m["clips"]:  # the same policy gives the same numbers
        r2 = next(x for x in m2["clips"] if x["name"] == r["name"])
        assert r2["pose_error_m"] == pytest.approx(r["pose_error_m"], rel=1e-9)
    # bad input: one line, exit 2, nothing written
    capsys.readouterr()
    assert main(["imitate", "--multi", "--out", str(tmp_path / "none"), "nope/*.bvh"]) == 2
    assert "no clip matches" in capsys.readouterr().err and not (tmp_path / "none").exists()
    assert main(["imitate", "mocap/walk.bvh", "--track", "mocap/walk.bvh", "--out", str(tmp_path / "t")]) == 2
