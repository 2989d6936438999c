"""diffwalk.learn: configuration, observations, gradient training (outputs, resume, seeds, NaN
guard), the run directory and the policy file. Kept small: the whole file runs in a few minutes."""

import json

import numpy as np
import pytest
import torch

from diffwalk.character import load_character
from diffwalk.cli import main
from diffwalk.envs.imitation import ImitationEnv
from diffwalk.learn.config import ConfigError, EnvConfig, ImitateConfig, LossConfig, PolicyConfig
from diffwalk.learn.observations import observation_size
from diffwalk.learn.playback import make_playback
from diffwalk.learn.policy import MLPPolicy, load_policy
from diffwalk.learn.train import train
from diffwalk.motion.reference import Reference

CLIP = "mocap/walk.bvh"
TINY = ["--set", "gradient.worlds=4", "--set", "gradient.horizon=2", "--set", "gradient.eval_every=5",
        "--set", "gradient.eval_seconds=0.5", "--set", "gradient.checkpoint_every=2", "--set", "eval.seconds=1",
        "--set", "policy.hidden=[32]", "--set", "eval.starts=2", "--no-progress", "--no-robustness"]
OUTPUTS = ("config.yaml", "config.json", "reference.npz", "policy.pt", "policy_last.pt", "checkpoint.pt",
           "metrics.json", "motion.bvh", "learning_curve.png", "per_joint_error.png", "preview.png", "history.csv",
           "motion.glb", "preview.mp4", "motion_source.bvh")


@pytest.fixture(scope="module")
def walker():
    return load_character("walker")


@pytest.fixture(scope="module")
def playback(walker):
    from diffwalk.learn.reference import load_reference

    ref, _ = load_reference(CLIP, walker)
    return make_playback(ref, walker)


def _tiny_train(walker, playback, seed, steps=16, **kw):
    torch.manual_seed(seed)
    env = ImitationEnv(walker, playback, EnvConfig(), LossConfig(), worlds=4, seed=seed)
    pol = MLPPolicy(env.observation_size, env.action_size, PolicyConfig(hidden=(32,)))
    state = train(env, policy=pol, horizon=2, max_env_steps=steps, lr=1e-3, lr_final=1e-3, **kw)
    env.close()
    return pol, state


def test_config_rejects_unknown_keys():
    with pytest.raises(ConfigError, match="unknown key.*'lrr'.*known keys are"):
        ImitateConfig.from_dict({"gradient": {"lrr": 1e-3}})
    with pytest.raises(ConfigError, match="unknown key"):
        ImitateConfig.from_dict({"metod": "ppo"})
    with pytest.raises(ConfigError):
        ImitateConfig().override({"env.frame_skipp": 3})
    with pytest.raises(ConfigError, match="method"):
        ImitateConfig.from_dict({"method": "sgd"})
    with pytest.raises(ConfigError, match="integer"):
        ImitateConfig.from_dict({"gradient": {"worlds": 2.5}})
    cfg = ImitateConfig.from_dict({"gradient": {"lr": 3e-4}, "policy": {"hidden": [64, 64]}})
    assert cfg.gradient.lr == 3e-4 and cfg.policy.hidden == (64, 64)
    assert ImitateConfig.from_dict(cfg.to_dict()) == cfg  # the saved config reads back


@pytest.mark.parametrize("name", ["walker", "ybot"])
def test_observation_size_matches(name):
    from diffwalk.learn.reference import load_reference

    art = load_character(name)
    ref, _ = load_reference(CLIP, art)
    env = ImitationEnv(art, make_playback(ref, art), worlds=3, seed=0)
    obs = env.observe()
    assert obs.shape == (3, observation_size(art)) == (3, env.observation_size)
    assert torch.isfinite(obs).all()
    if name == "walker":
        assert observation_size(art) == 323
    env.close()


def test_tiny_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["imitate", CLIP, "--out", str(out), "--steps", "24"] + TINY) == 0
    for f in OUTPUTS:
        assert (out / f).is_file(), f
    assert any((out / "tensorboard" / "gradient").iterdir())
    m = json.loads((out / "metrics.json").read_text())
    assert np.isfinite(m["test/pose_error_m"]) and 0 <= m["test/pose_error_m"] < 1.0
    assert m["test/starts"] == 2 and 0 <= m["test/starts_without_fall"] <= 2
    assert m["time/env_steps"] == 24 and m["test/seconds"] == pytest.approx(1.0, abs=0.1)
    assert m["strength"] == "human" and m["control"]["physics_hz"] == 75 and m["control"]["frame_skip"] == 5
    test = m["gradient"]["test"]
    for key in ("pose_error_raw_m", "pose_error_com_m", "joint_angle_error_deg", "root_error_mean_m",
                "along_path_mean_m", "sideways_mean_m", "heading_error_mean_deg", "power_W_per_kg"):
        assert np.isfinite(test[key]["mean"]) and test[key]["worst"] >= test[key]["mean"] - 1e-12, key
    walker = load_character("walker")
    assert set(test["joints"]) == {walker.body_names[b] for b in walker.joint_body}
    assert test["reference_one_step_lag_m"] < test["reference_frozen_start_m"]
    assert m["gradient"]["validation"]["count"] >= 1
    # the policy loads with weights_only=True and runs
    art = load_character("walker")
    pol = load_policy(out / "policy.pt", observation_size(art), art.action_size, PolicyConfig(hidden=(32,)))
    a = pol(torch.zeros(2, observation_size(art)))
    assert a.shape == (2, art.action_size) and torch.all(a.abs() <= 1)
    assert Reference.load(out / "reference.npz").character == "walker"
    from diffwalk.motion.bvh import read_bvh

    assert read_bvh(out / "motion.bvh").frame_count == 1 + 75  # 1 s at the physics rate
    # the run directory is not overwritten: exit 2, nothing lost
    before = (out / "metrics.json").read_text()
    capsys.readouterr()
    assert main(["imitate", CLIP, "--out", str(out), "--steps", "8"] + TINY) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "metrics.json").read_text() == before


def test_resume_continues_from_checkpoint(tmp_path):
    flat = ["--set", "gradient.lr_final=0.001"]  # a constant learning rate: the schedule does not depend on the budget
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["imitate", CLIP, "--out", str(a), "--steps", "16"] + TINY + flat) == 0
    assert main(["imitate", CLIP, "--out", str(b), "--steps", "8"] + TINY + flat) == 0
    hb = json.loads((b / "metrics.json").read_text())
    assert hb["time/env_steps"] == 8
    assert main(["imitate", CLIP, "--out", str(b), "--resume", "--steps", "16", "--no-progress"]) == 0
    mb = json.loads((b / "metrics.json").read_text())
    assert mb["time/env_steps"] == 16
    # resuming reproduces the uninterrupted run exactly
    pa = torch.load(a / "policy_last.pt", weights_only=True)
    pb = torch.load(b / "policy_last.pt", weights_only=True)
    for k in pa:
        torch.testing.assert_close(pa[k], pb[k], rtol=0, atol=0, msg=k)
    rows = (b / "history.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 16 // 8  # header + one row per iteration (4 worlds x 2 decisions)


def test_a_hostile_checkpoint_is_refused_and_nothing_is_lost(tmp_path, capsys):
    import pickle

    b = tmp_path / "b"
    assert main(["imitate", CLIP, "--out", str(b), "--steps", "8", "--no-robustness"] + TINY) == 0
    ran = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(ran), "w"))

    (b / "checkpoint.pt").write_bytes(pickle.dumps({"policy": Payload()}))
    before = {p.name: p.read_bytes() for p in b.iterdir() if p.is_file()}
    capsys.readouterr()
    assert main(["imitate", CLIP, "--out", str(b), "--resume", "--steps", "16", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "checkpoint.pt: not a diffwalk checkpoint" in err and len(err.splitlines()) == 1
    assert not ran.exists()
    assert {p.name: p.read_bytes() for p in b.iterdir() if p.is_file()} == before


def test_same_seed_same_result(walker, playback):
    p1, s1 = _tiny_train(walker, playback, seed=3)
    p2, s2 = _tiny_train(walker, playback, seed=3)
    p3, _ = _tiny_train(walker, playback, seed=4)
    for (k, v1), v2 in zip(p1.state_dict().items(), p2.state_dict().values()):
        torch.testing.assert_close(v1, v2, rtol=0, atol=0, msg=k)
    assert [m["train/loss"] for m in s1["history"]] == [m["train/loss"] for m in s2["history"]]
    assert any(not torch.equal(a, b) for a, b in zip(p1.state_dict().values(), p3.state_dict().values()))


class _NanGradient(torch.autograd.Function):
    """the identity forward, NaN backward: a batch whose gradient alone is not finite"""

    @staticmethod
    def forward(ctx, x):
        return x.clone()

    @staticmethod
    def backward(ctx, g):
        return g * float("nan")


def _poisoned_training(walker, playback, poison):
    torch.manual_seed(0)
    env = ImitationEnv(walker, playback, worlds=4, seed=0)
    pol = MLPPolicy(env.observation_size, env.action_size, PolicyConfig(hidden=(32,)))
    real = env.imitation_loss
    calls = {"n": 0}

    def poisoned(kin, ref, action, *rest):
        calls["n"] += 1
        loss, terms = real(kin, ref, action, *rest)
        if calls["n"] == 3:  # the second iteration's first decision (horizon 2)
            loss = poison(loss)
        return loss, terms

    env.imitation_loss = poisoned
    snaps, logs = [], []

    def snap(step, m):
        snaps.append({k: v.clone() for k, v in pol.state_dict().items() if not k.startswith("norm.")})

    state = train(env, policy=pol, horizon=2, max_env_steps=24, progress_fn=snap, log=logs.append)
    env.close()
    assert all(torch.isfinite(v).all() for v in pol.state_dict().values())
    assert torch.isfinite(env.q).all()
    return state, snaps, logs


def test_nan_guard_skips_poisoned_batch(walker, playback):
    state, snaps, logs = _poisoned_training(walker, playback, _NanGradient.apply)
    assert state["skipped_batches"] == 1
    assert len(logs) == 1 and "skipped" in logs[0] and "iteration 1" in logs[0]
    assert np.isnan(state["history"][1]["train/grad_norm"])
    for k in snaps[0]:  # the poisoned iteration left the weights as they were
        assert torch.equal(snaps[0][k], snaps[1][k]), k
    assert any(not torch.equal(snaps[1][k], snaps[2][k]) for k in snaps[1])  # training went on


def test_a_world_whose_loss_overflows_is_left_out(walker, playback):
    """a world whose loss is not finite (an exploding but finite state) is replayed and left out
    of the loss, like a non-finite state: the batch's other worlds still train"""

    def one_world(loss):
        return loss + torch.tensor([float("inf"), 0.0, 0.0, 0.0], dtype=loss.dtype)

    state, snaps, logs = _poisoned_training(walker, playback, one_world)
    assert state["skipped_batches"] == 0 and state["nan_world_resets"] == 1
    assert np.isfinite(state["history"][1]["train/loss"])
    assert any(not torch.equal(snaps[0][k], snaps[1][k]) for k in snaps[0])  # that iteration trained


def test_both_methods_in_one_run(tmp_path):
    out = tmp_path / "both"
    ppo = ["--set", "ppo.worlds=4", "--set", "ppo.n_steps=4", "--set", "ppo.batch_size=16",
           "--set", "ppo.eval_every_steps=16", "--set", "ppo.n_epochs=1"]
    import glob
    import tempfile

    sb3_dirs = set(glob.glob(f"{tempfile.gettempdir()}/SB3-*"))
    assert main(["imitate", CLIP, "--method", "both", "--out", str(out), "--steps", "32"] + TINY + ppo) == 0
    assert set(glob.glob(f"{tempfile.gettempdir()}/SB3-*")) == sb3_dirs  # nothing left in /tmp
    for f in OUTPUTS + ("ppo_policy.pt", "ppo_checkpoint.pt", "ppo_motion.bvh"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["gradient"]["time/env_steps"] == 32 and m["ppo"]["time/env_steps"] >= 32
    assert {"gradient", "ppo"} <= set(m["comparison"]["steps_to_0.15m"])
    assert np.isfinite(m["ppo"]["test/pose_error_m"])
    sd = torch.load(out / "ppo_policy.pt", weights_only=True)
    assert "obs_mean" in sd and any(k.startswith("policy.") for k in sd)
    assert any((out / "tensorboard" / "ppo").iterdir())
    methods = {r.split(",")[0] for r in (out / "history.csv").read_text().strip().splitlines()[1:]}
    assert methods == {"gradient", "ppo"}


def test_ppo_resumes_from_a_weights_only_checkpoint_and_refuses_a_hostile_one(tmp_path, capsys):
    import pickle

    out = tmp_path / "ppo"
    ppo = ["--method", "ppo", "--no-robustness", "--set", "ppo.worlds=4", "--set", "ppo.n_steps=4",
           "--set", "ppo.batch_size=16", "--set", "ppo.eval_every_steps=16", "--set", "ppo.n_epochs=1"]
    assert main(["imitate", CLIP, "--out", str(out), "--steps", "16"] + TINY + ppo) == 0
    st = torch.load(out / "ppo_checkpoint.pt", weights_only=True)  # plain data: no pickled code
    assert st["num_timesteps"] == 16 and st["obs_rms"]["count"] > 1
    assert main(["imitate", CLIP, "--out", str(out), "--resume", "--steps", "32", "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["ppo"]["time/env_steps"] == 32
    st2 = torch.load(out / "ppo_checkpoint.pt", weights_only=True)
    assert len(st2["history"]) > len(st["history"]) and st2["obs_rms"]["count"] > st["obs_rms"]["count"]
    ran = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(ran), "w"))

    (out / "ppo_checkpoint.pt").write_bytes(pickle.dumps({"format": Payload()}))
    capsys.readouterr()
    assert main(["imitate", CLIP, "--out", str(out), "--resume", "--steps", "48", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot resume PPO" in err and len(err.splitlines()) == 1 and not ran.exists()


def test_quick_config_is_small():
    from diffwalk.learn.config import quick_config

    q = quick_config(ImitateConfig())
    assert q.gradient.max_env_steps <= 10_000 and q.gradient.max_minutes <= 3 and q.eval.seconds >= 20


def test_playback_loops_continuously(walker, playback):
    pb = playback
    k = torch.arange(0, 3 * pb.frames)
    r = pb.at(k)
    q = r["q"].double().numpy()
    jumps = np.abs(np.diff(q[:, 7:], axis=0)).max(1)
    seam = jumps[pb.frames - 1]
    assert seam <= 2.0 * np.median(jumps) + 1e-3  # the seam is no bigger a step than the motion's own
    step = np.linalg.norm(np.diff(r["body_pos"].double().numpy(), axis=0), axis=-1).max(1)
    assert step[pb.frames - 1] < 0.05
    # every cycle moves on by the displacement, phase repeats
    np.testing.assert_allclose(q[pb.frames, :2] - q[0, :2], pb.displacement[:2].numpy(), atol=1e-5)
    assert float(pb.phase(torch.tensor([pb.frames + 3]))) == pytest.approx(3 / pb.frames)
    # velocities are the time derivative of the positions
    np.testing.assert_allclose(r["qd"].numpy()[1:-1, 6:], (q[2:, 7:] - q[:-2, 7:]) * pb.hz / 2, atol=2e-3)


def test_find_cycle_of_a_non_looping_reference(walker, playback):
    from diffwalk.learn.playback import find_cycle

    # three cycles of the walk at the physics rate, flagged as not looping, with a start offset
    n = playback.frames
    k = torch.arange(10, 10 + 3 * n)
    r = playback.at(k)
    ref = Reference(character="walker", q=r["q"].double().numpy(), qd=r["qd"].double().numpy(),
                    body_pos=r["body_pos"].double().numpy(), contacts=np.zeros((len(k), 0), bool),
                    contact_bodies=(), fps=playback.hz, loop=False)
    a, b = find_cycle(ref, min_seconds=0.8)
    assert b - a == n  # one cycle, not two or three
    pb2 = make_playback(ref, walker)
    assert pb2.cycle == (a, b) and abs(pb2.period - (b - a) / playback.hz) < 1.0 / playback.hz


def _brute_force_cycle(ref, min_seconds=0.8, velocity_weight=0.01, shortest_within=1.5):
    """find_cycle's rule over the whole T x T matrix of pose differences"""
    from diffwalk.learn.playback import _pose_features

    f, v = _pose_features(ref)
    T, gap = len(f), max(1, int(round(min_seconds * ref.fps)))
    d = ((f[:, None] - f[None]) ** 2).sum(-1) + velocity_weight * ((v[:, None] - v[None]) ** 2).sum(-1)
    i, j = np.meshgrid(np.arange(T), np.arange(T), indexing="ij")
    d = np.where(j - i >= gap, d, np.inf)
    L = int(np.where(d <= shortest_within * float(d.min()) + 1e-4, j - i, T).min())
    a, b = np.unravel_index(int(np.argmin(np.where((j - i >= L) & (j - i <= 1.25 * L), d, np.inf))), d.shape)
    return int(a), int(b)


def _noisy_walk(playback, frames, seed):
    n = playback.frames
    k = torch.arange(7, 7 + frames) % (3 * n)
    r = playback.at(k)
    rng = np.random.default_rng(seed)
    body = r["body_pos"].double().numpy() + rng.normal(0, 0.01, r["body_pos"].shape)
    return Reference(character="walker", q=r["q"].double().numpy(), qd=r["qd"].double().numpy(), body_pos=body,
                     contacts=np.zeros((frames, 0), bool), contact_bodies=(), fps=playback.hz, loop=False)


def test_find_cycle_equals_the_whole_matrix_rule_and_needs_little_memory(playback):
    import tracemalloc

    from diffwalk.learn.playback import find_cycle

    for seed, frames in ((0, 2 * playback.frames + 17), (1, 3 * playback.frames)):
        ref = _noisy_walk(playback, frames, seed)
        assert find_cycle(ref) == _brute_force_cycle(ref)
    # 20,000 frames (4.4 minutes at 75 Hz): the whole matrix would be 3.2 GB per array
    big = _noisy_walk(playback, 20_000, 2)
    tracemalloc.start()
    a, b = find_cycle(big)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 200e6 and 0.8 <= (b - a) / playback.hz <= 6.0


def test_seeds_run_and_summary(tmp_path):
    out = tmp_path / "seeds"
    assert main(["imitate", CLIP, "--out", str(out), "--steps", "8", "--seeds", "0", "1"] + TINY) == 0
    for s in (0, 1):
        assert (out / f"seed-{s}" / "metrics.json").is_file()
    summ = json.loads((out / "seeds.json").read_text())
    assert summ["seeds"] == [0, 1]
    pe = summ["rows"]["test/pose_error_m"]
    per = [json.loads((out / f"seed-{s}" / "metrics.json").read_text())["test/pose_error_m"] for s in (0, 1)]
    assert pe["mean"] == pytest.approx(np.mean(per)) and pe["worst"] == pytest.approx(max(per))
    assert summ["rows"]["test/starts_without_fall"]["worst"] == min(
        json.loads((out / f"seed-{s}" / "metrics.json").read_text())["test/starts_without_fall"] for s in (0, 1))
    assert "| pose error [m] |" in (out / "seeds.md").read_text()
    # a finished set resumes without training again
    before = (out / "seed-0" / "metrics.json").read_text()
    assert main(["imitate", CLIP, "--out", str(out), "--steps", "8", "--seeds", "0", "1", "--resume",
                 "--no-progress"]) == 0
    assert (out / "seed-0" / "metrics.json").read_text() == before


def test_action_noise_and_ema_change_training(walker, playback):
    p0, _ = _tiny_train(walker, playback, seed=3)
    p1, _ = _tiny_train(walker, playback, seed=3, action_noise=0.5)
    assert any(not torch.equal(a, b) for a, b in zip(p0.state_dict().values(), p1.state_dict().values()))
    _, s = _tiny_train(walker, playback, seed=3, ema=0.9)
    avg = s["ema_policy"]
    assert avg is not None and any(not torch.equal(avg[k], s["policy"][k]) for k in avg if not k.startswith("norm"))


def test_a_bad_clip_leaves_no_run_directory(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT hips\n{\n")
    out = tmp_path / "run"
    assert main(["imitate", str(bad), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()
    assert main(["imitate", CLIP, "--out", str(out), "--strength", "strong", "--no-progress"]) == 2
    assert "no strength preset 'strong'" in capsys.readouterr().err and not out.exists()


def test_humanoid3d_runs_at_deepmimics_rate_without_retargeting(tmp_path):
    out = tmp_path / "h3d"
    assert main(["imitate", CLIP, "--character", "humanoid3d", "--out", str(out), "--steps", "8"] + TINY) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["control"] == {"physics_hz": 60.0, "frame_skip": 2, "substeps": 10, "decision_hz": 30.0}
    assert m["strength"] == "human" and m["retargeter"].startswith("native")
    assert m["reference"]["retarget"]["keypoint_error_m"]["max"] < 1e-9
    assert set(m["gradient"]["test"]["joints"]) >= {"right_hip", "left_knee", "chest"}


def test_stable_validations_stop_training(walker, playback):
    from diffwalk.learn.runfiles import stable

    ok = {"val/score": 1.0, "val/starts_without_fall": 1.0, "val/pose_error_m": 0.010}
    hist = [{"train/loss": 1.0}] + [dict(ok) for _ in range(3)]
    assert stable(hist, 3, 0.03) and not stable(hist, 4, 0.03) and not stable(hist, 0, 0.03)
    assert not stable(hist[:-1] + [dict(ok, **{"val/starts_without_fall": 0.9375})], 3, 0.03)
    assert not stable(hist[:-1] + [dict(ok, **{"val/pose_error_m": 0.04})], 3, 0.03)
    # train() stops when stop_fn says so, and says so in its state
    _, s = _tiny_train(walker, playback, seed=0, steps=64, stop_fn=lambda h: len(h) >= 2)
    assert s["stopped_early"] and s["env_steps"] == 2 * 4 * 2


def test_the_budget_extends_while_the_validation_improves(walker, playback):
    from diffwalk.learn.runfiles import improving

    def vals(*scores):
        return [{"train/loss": 1.0}] + [{"val/score": s} for s in scores]

    assert improving(vals(0.1, 0.2, 0.3, 0.5), 2, 0.01)  # a new best in the last two
    assert not improving(vals(0.1, 0.6, 0.5, 0.55), 2, 0.01)  # the best came earlier
    assert not improving(vals(0.1, 0.5, 0.505, 0.5), 2, 0.01)  # better, but by less than the gain
    assert improving(vals(0.1), 2, 0.01) and not improving(vals(), 2, 0.01)
    # train(): 16 steps of budget, then 16 more while extend_fn says so, never beyond
    _, s = _tiny_train(walker, playback, seed=0, steps=16, extend_fn=lambda h: True, extend_env_steps=16,
                       extend_minutes=5.0)
    assert s["extended"] and s["env_steps"] == 32
    _, s = _tiny_train(walker, playback, seed=0, steps=16, extend_fn=lambda h: len(h) < 3, extend_env_steps=64,
                       extend_minutes=5.0)
    assert s["extended"] and s["env_steps"] == 3 * 8  # extended until extend_fn said no
    _, s = _tiny_train(walker, playback, seed=0, steps=16, extend_fn=lambda h: False, extend_env_steps=64,
                       extend_minutes=5.0)
    assert not s["extended"] and s["env_steps"] == 16
