"""Episodes of clips that do not loop (a kick, a punch, a long performance) and the contacts a
clip itself makes: the whole clip played once and its last pose held, the choice between that
and a cycle, truncation after the hold, the configuration fitted to the clip's length, and
parts that the clip puts on the ground allowed there."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from diffwalk.character import load_character
from diffwalk.envs.imitation import ImitationEnv
from diffwalk.learn.config import ConfigError, EnvConfig, ImitateConfig
from diffwalk.learn.playback import choose_episode, make_playback
from diffwalk.learn.reference import load_reference

KICK = "mocap/deepmimic/humanoid3d_kick.txt"
CARTWHEEL = "mocap/deepmimic/humanoid3d_cartwheel.txt"


@pytest.fixture(scope="module")
def h3d():
    return load_character("humanoid3d")


@pytest.fixture(scope="module")
def walker():
    return load_character("walker")


@pytest.fixture(scope="module")
def kick(h3d):
    ref, _ = load_reference(KICK, h3d)
    return ref


def test_choice_follows_the_clip(h3d, walker, kick):
    assert choose_episode(kick)[0] == "whole"  # DeepMimic's "Loop": "none"
    assert choose_episode(kick, "loop")[0] == "loop"
    walk, _ = load_reference("mocap/deepmimic/humanoid3d_walk.txt", h3d)
    assert choose_episode(walk)[:2] == ("loop", (0, walk.frame_count - 1))
    assert choose_episode(walk, "whole")[0] == "whole"
    # a start-walk-stop BVH clip: its best stride closes, so it is cut to that cycle
    sws, _ = load_reference("mocap/cmu_maxfriendly_bvh11/scaled_131_02.bvh", walker)
    mode, cycle, why = choose_episode(sws)
    assert not sws.loop and mode == "loop" and cycle[1] - cycle[0] < sws.frame_count - 1, why
    # ... unless the tolerance is tighter than its seam: then the whole clip
    assert choose_episode(sws, cycle_tolerance_m=1e-4)[0] == "whole"
    with pytest.raises(ValueError, match="episode"):
        choose_episode(kick, "twice")


def test_whole_playback_plays_the_clip_then_holds(h3d, kick):
    pb = make_playback(kick, h3d, hz=75.0, dtype=torch.float64)
    assert pb.once and pb.episode == "whole"
    duration = (kick.frame_count - 1) / kick.fps
    assert pb.frames == int(round(duration * 75.0)) + 1
    N = pb.frames
    k = torch.tensor([0, N - 1, N, N + 500])
    r = pb.at(k)
    np.testing.assert_allclose(r["q"][0, :3].numpy(), kick.q[0, :3], atol=1e-9)
    np.testing.assert_allclose(r["q"][1, 7:].numpy(), kick.q[-1, 7:], atol=1e-9)
    for i in (2, 3):  # held: the last pose, standing still, not moved by any cycle
        np.testing.assert_allclose(r["q"][i].numpy(), r["q"][1].numpy(), atol=1e-12)
        assert float(r["qd"][i].abs().max()) == 0.0 and float(r["body_vel"][i].abs().max()) == 0.0
    assert pb.phase(k).tolist() == pytest.approx([0.0, (N - 1) / N, 1.0, 1.0])
    # the observed phase angle tells the start from the held end (half a turn apart)
    ang = 2 * np.pi * pb.phase_angle(torch.tensor([0, N])).numpy()
    assert abs(np.cos(ang[0]) - np.cos(ang[1])) > 1.9
    # velocities agree with the positions' differences inside the clip
    mid = N // 2
    dq = (pb.q[mid + 1, 7:] - pb.q[mid - 1, 7:]) * 75.0 / 2
    np.testing.assert_allclose(pb.qd[mid, 6:].numpy(), dq.numpy(), atol=1e-9)


def test_looped_playback_is_unchanged_by_the_mode(h3d):
    walk, _ = load_reference("mocap/deepmimic/humanoid3d_walk.txt", h3d)
    a, b = make_playback(walk, h3d), make_playback(walk, h3d, episode="loop")
    assert not a.once and a.frames == b.frames
    k = torch.arange(3 * a.frames)
    torch.testing.assert_close(a.at(k)["body_pos"], b.at(k)["body_pos"])
    assert float(a.displacement[:2].norm()) > 0.5  # the loop moves on by whole cycles
    assert float((a.at(k[a.frames:a.frames + 1])["q"][0, 0] - a.at(k[:1])["q"][0, 0]).abs()) > 0.5


def test_whole_episode_truncates_after_the_hold(h3d, kick):
    cfg = EnvConfig(hold_seconds=0.4).for_character(h3d)
    pb = make_playback(kick, h3d, hz=cfg.physics_hz)
    env = ImitationEnv(h3d, pb, cfg, worlds=2, seed=3)
    env.reset(torch.ones(2, dtype=torch.bool), phase_steps=torch.tensor(pb.frames - 10))
    hold = env.hold_steps
    assert hold == round(0.4 * cfg.physics_hz) > 0
    skip = env.cfg.frame_skip
    a = torch.zeros(2, env.action_size)
    ended = None
    for i in range(1, 40):
        r = env.step(a)
        if bool(r.truncated.any() | r.terminated.any()):
            ended = (i, bool(r.truncated.all()))
            break
    assert ended is not None and ended[1], ended
    assert ended[0] == -(-(10 + hold) // skip)  # the first decision at or beyond the hold's end
    env.close()
    # random starts lie in the clip, never in the hold
    env = ImitationEnv(h3d, pb, cfg, worlds=64, seed=0)
    env.reset(torch.ones(64, dtype=torch.bool))
    assert int(env.k.max()) < pb.frames and int(env.k.min()) >= 0
    env.close()


def test_the_clip_allows_its_own_contacts(walker, h3d):
    cart, _ = load_reference(CARTWHEEL, walker)
    pb = make_playback(cart, walker)
    env = ImitationEnv(walker, pb, EnvConfig(), worlds=1)
    assert set(env.clip_contacts) == {"hand_l", "hand_r"}
    names = walker.body_names
    assert bool(env.observer.allowed[names.index("hand_l")]) and not bool(env.observer.allowed[names.index("head")])
    env.close()
    off = ImitationEnv(walker, pb, EnvConfig(contacts_from_clip=False), worlds=1)
    assert off.clip_contacts == [] and not bool(off.observer.allowed[names.index("hand_l")])
    off.close()
    walk, _ = load_reference("mocap/walk.bvh", walker)
    env = ImitationEnv(walker, make_playback(walk, walker), EnvConfig(), worlds=1)
    assert env.clip_contacts == []  # a walk: feet only, which the character allows anyway
    # a world whose hand is on the ground is not a fall on the cartwheel, it is on the walk
    q = torch.tensor(np.array(cart.q), dtype=env.dtype)
    kin = env.observer.kinematics(q, None)
    low = env.observer.lowest_point(kin)[:, names.index("hand_l")]
    t = int(torch.argmin(low))
    assert bool(env.observer.bad_contact(env.observer.kinematics(q[t:t + 1], None))[0])
    env.close()
    env = ImitationEnv(walker, pb, EnvConfig(), worlds=1)
    hand_only = env.observer.contacts(env.observer.kinematics(q[t:t + 1], None))[0] > 0
    bad = hand_only & ~env.observer.allowed
    assert not bool(bad.any()), [n for n, b in zip(names, bad.tolist()) if b]
    env.close()


def test_config_fits_a_whole_clip(h3d, kick):
    from diffwalk.learn.imitate import playback_for

    cfg = ImitateConfig(clip=KICK, character="humanoid3d")
    cfg = dataclasses.replace(cfg, env=cfg.env.for_character(h3d))
    pb, fitted = playback_for(kick, h3d, cfg, say=False)
    span = pb.period + cfg.env.hold_seconds
    assert fitted.eval.seconds == pytest.approx(span) and fitted.robustness.seconds == pytest.approx(span)
    assert fitted.robustness.mujoco_seconds == pytest.approx(span)
    assert fitted.gradient.eval_seconds == pytest.approx(min(cfg.gradient.eval_seconds, span))
    walk, _ = load_reference("mocap/deepmimic/humanoid3d_walk.txt", h3d)
    _, same = playback_for(walk, h3d, cfg, say=False)
    assert same.eval.seconds == cfg.eval.seconds  # a loop keeps its 20 s
    for bad in ({"episode": "sometimes"}, {"hold_seconds": 0}, {"cycle_tolerance_m": -1}):
        with pytest.raises(ConfigError):
            EnvConfig(**bad)


def test_source_pass_maps_time_to_the_whole_clip():
    from diffwalk.motion.source_pass import _time_to_clip_frame

    t = np.array([0.0, 0.5, 1.0, 3.0])  # s; a clip of 76 physics steps at 75 Hz (1 s), 31 frames at 30 fps
    f = _time_to_clip_frame(t, 75.0, 76, (0, 30), 30.0, 30.0, once=True)
    np.testing.assert_allclose(f, [0.0, 15.0, 30.0, 30.0])
    looped = _time_to_clip_frame(t, 75.0, 75, (0, 30), 30.0, 30.0)
    assert looped[2] == pytest.approx(0.0)  # a loop starts over


@pytest.mark.parametrize("path", [KICK])
def test_imitate_quick_on_a_one_off_clip(tmp_path, path):
    """the default command on a kick: the whole clip, its own length in the test"""
    from diffwalk.cli import main

    out = tmp_path / "kick"
    rc = main(["imitate", path, "--character", "humanoid3d", "--quick", "--out", str(out), "--no-progress",
               "--no-robustness", "--set", "gradient.max_env_steps=600"])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["reference"]["episode"] == "whole"
    assert m["test/seconds"] == pytest.approx(m["reference"]["period_s"] + 1.0, abs=0.05)
    assert m["reference"]["clip_contacts"] == []
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["eval"]["seconds"] == pytest.approx(m["test/seconds"], abs=0.05)


def test_a_clip_beyond_a_joint_limit_starts_inside_it(h3d):
    """DeepMimic's backflip holds a shoulder 1.8 rad beyond its limit during the flip: worlds put
    on it start within the limits, and none is thrown apart by the limit's spring"""
    cfg = EnvConfig().for_character(h3d)
    ref, _ = load_reference("mocap/deepmimic/humanoid3d_backflip.txt", h3d)
    pb = make_playback(ref, h3d, hz=cfg.physics_hz)
    lo, hi = np.asarray(h3d.dof_lower[6:]), np.asarray(h3d.dof_upper[6:])
    q = pb.q[:pb.frames, 7:].double().numpy()
    assert ((q < lo - 1e-6) | (q > hi + 1e-6)).any()  # the clip itself is beyond
    W = pb.frames
    env = ImitationEnv(h3d, pb, cfg, worlds=W, seed=0)
    env.reset(torch.ones(W, dtype=torch.bool), phase_steps=torch.arange(W))
    qs = env.q[:, 7:].double().numpy()
    assert np.all(qs >= lo - 1e-6) and np.all(qs <= hi + 1e-6)
    for _ in range(3):
        r = env.step(torch.zeros(W, env.action_size))
        assert bool(torch.isfinite(env.qd).all()) and float(env.qd.abs().max()) < 1e3
        assert bool(torch.isfinite(r.loss).all())
    env.close()


def test_a_cycle_that_does_not_repeat_is_played_whole(walker):
    """CMU 131_01 (a moonwalk and a side lunge): its best cycle closes at 0.018 m but holds
    only about one period, so auto plays the whole clip; a start-walk-stop walk holds several
    periods of its stride and is cut to it; the key is checked and changes the choice"""
    from diffwalk.learn.playback import cycle_repeats, cycle_seam_m, find_cycle

    mj, _ = load_reference("mocap/cmu_maxfriendly_bvh11/131_01.bvh", walker)
    cyc = find_cycle(mj)
    assert cycle_seam_m(mj, cyc) <= 0.05  # it closes ...
    assert cycle_repeats(mj, cyc, 0.05) < 1.25  # ... once
    mode, _, why = choose_episode(mj)
    assert mode == "whole" and "does not repeat" in why, why
    assert choose_episode(mj, cycle_min_repeats=1.0)[0] == "loop"  # the key changes the choice
    sws, _ = load_reference("mocap/cmu_maxfriendly_bvh11/scaled_131_02.bvh", walker)
    cyc = find_cycle(sws)
    assert cycle_repeats(sws, cyc, 0.05) >= 1.5
    assert choose_episode(sws)[0] == "loop"
    # a synthetic stride repeated four times holds about four periods
    walk, _ = load_reference("mocap/walk.bvh", walker)
    n = walk.frame_count - 1
    q = np.concatenate([walk.q[:n]] * 4 + [walk.q[n:]])
    bp = np.concatenate([walk.body_pos[:n]] * 4 + [walk.body_pos[n:]])
    four = dataclasses.replace(walk, q=q, body_pos=bp, qd=np.zeros((len(q), walk.qd.shape[1])),
                               contacts=np.zeros((len(q), walk.contacts.shape[1]), bool), phase=None, loop=False)
    assert 3.99 <= cycle_repeats(four, (0, n), 0.05) <= 4.05  # (3n + 1 frames) / n + 1
    for bad in (0.5, 0, float("nan")):
        with pytest.raises(ConfigError, match="cycle_min_repeats"):
            EnvConfig(cycle_min_repeats=bad)
