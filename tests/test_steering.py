"""Steering: learning problems as files, the gait library, the commanded reference, the
steering environment, command schedules and their measurements, `diffwalk train` / `play`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


@pytest.fixture(scope="module")
def walker():
    from diffwalk.character import load_character

    return load_character("walker").with_strength("human")


@pytest.fixture(scope="module")
def forward_gait(walker):
    from diffwalk.learn.playback import make_playback
    from diffwalk.learn.reference import load_reference
    from diffwalk.tasks.gaits import gait_from_playback

    ref, _ = load_reference(ROOT / "mocap" / "walk.bvh", walker)
    pb = make_playback(ref, walker, hz=75.0, dtype=torch.float64)
    return pb, gait_from_playback(pb)


@pytest.fixture(scope="module")
def tables(walker, forward_gait):
    from diffwalk.tasks.gaits import GaitTables, standing_gait
    from diffwalk.tasks.library import standing_pose

    _, g = forward_gait
    return GaitTables([g, g.reverse("backward"), standing_gait(standing_pose(walker, g))])


def _problem(**kw):
    from diffwalk.tasks.problem import SteerProblem

    d = {"task": "steer", "character": "walker", "strength": "human",
         "commands": {"modes": {"forward": 0.5, "backward": 0.2, "left": 0.1, "stand": 0.2}},
         "style": {"gaits": [{"clip": str(ROOT / "mocap" / "walk.bvh"), "reverse": "backward"}]}}
    d.update(kw)
    return SteerProblem.from_dict(d)


# -- problem files ---------------------------------------------------------------------------
def _problem_files():
    return sorted(p for p in PROBLEMS.glob("*.yaml") if not p.name.startswith("schedule_"))


@pytest.mark.parametrize("path", _problem_files(), ids=lambda p: p.name)
def test_every_problem_file_is_valid(path):
    from diffwalk.problems import load

    prob = load(path)
    assert prob is not None
    if path.name.startswith(("steer_", "ybot_")):
        from diffwalk.tasks.problem import SteerProblem

        assert isinstance(prob, SteerProblem)
        for g in prob.style.gaits:
            assert prob.path(g.clip).is_file(), g.clip


def test_shipped_schedule_is_valid():
    from diffwalk.tasks.schedule import load_schedule

    s = load_schedule(PROBLEMS / "schedule_tour.yaml")
    modes = [x.mode for x in s]
    assert modes[0] == "stand" and modes[-1] == "stand"
    assert {"forward", "backward", "left", "look"} <= set(modes)
    assert any(abs(x.turn_deg) == 180 for x in s)


@pytest.mark.parametrize("text,needle", [
    ("task: steer\ncommandz: {}\n", "unknown key(s) 'commandz'"),
    ("task: steer\ncommands: {modes: {fly: 1}}\nstyle: {gaits: [{clip: x.bvh}]}\n", "unknown mode 'fly'"),
    ("task: steer\ncommands: {speed: {forward: [2, 1]}}\nstyle: {gaits: [{clip: x.bvh}]}\n", "low <= high"),
    ("task: steer\nmethod: sgd\nstyle: {gaits: [{clip: x.bvh}]}\n", "expected gradient, ppo or both"),
    ("task: steer\nstyle: {gaits: []}\n", "nothing to learn"),
    ("task: steer\nrewards: {walker_speed: 1}\n", "unknown reward 'walker_speed'"),
    ("task: steer\nstyle: {gaits: [{clip: x.bvh, revers: b}]}\n", "unknown key(s) 'revers'"),
    ("task: fly\n", "task: expected one of steer, imitate"),
    ("task: imitate\n", "needs clip"),
    ("task: imitate\nclip: a.bvh\ngradient: {wrolds: 3}\n", "unknown key(s) 'wrolds'"),
    ("task: steer\nstyle: {gaits: [{clip: x.bvh}]}\nenv: {episode: whole}\n", "env.episode: applies to imitating"),
])
def test_bad_problem_is_one_line(tmp_path, text, needle):
    from diffwalk.problems import ProblemFileError, load

    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ProblemFileError) as e:
        load(p, expect="learn")
    msg = str(e.value)
    assert needle in msg and "\n" not in msg and str(p) in msg


def test_problem_kinds_point_to_their_command(tmp_path):
    from diffwalk.problems import ProblemFileError, load

    with pytest.raises(ProblemFileError, match="diffwalk trajopt"):
        load(PROBLEMS / "gait_walk.yaml", expect="learn")
    with pytest.raises(ProblemFileError, match="diffwalk train"):
        load(PROBLEMS / "steer_all.yaml", expect="trajopt")
    from diffwalk.trajopt.problem import ProblemError, load_problem

    with pytest.raises(ProblemError, match="diffwalk train"):
        load_problem(PROBLEMS / "steer_all.yaml")


def test_imitation_problem_is_imitates_configuration():
    from diffwalk.learn.config import ImitateConfig
    from diffwalk.problems import load

    cfg = load(PROBLEMS / "imitate_walk.yaml")
    assert isinstance(cfg, ImitateConfig)
    assert Path(cfg.clip).resolve() == (ROOT / "mocap" / "walk.bvh").resolve()


def test_cli_bad_problem_exits_2_before_a_run_directory(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("task: steer\ncommands: {modes: {forward: -1}}\nstyle: {gaits: [{clip: x.bvh}]}\n")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "diffwalk", "train", str(p), "--out", str(out)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "modes.forward" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


# -- the gait library ------------------------------------------------------------------------
def test_gait_velocity_and_reverse(forward_gait):
    pb, g = forward_gait
    disp = pb.displacement.double().numpy()[:2]
    assert np.linalg.norm(g.velocity) == pytest.approx(np.linalg.norm(disp) / pb.period, rel=1e-6)
    assert g.velocity[0] > 0.8 and abs(g.direction_deg) < 15
    b = g.reverse("backward")
    np.testing.assert_allclose(b.velocity, -g.velocity)
    # frame i of the reverse is frame -i of the forward (aligned stance events)
    np.testing.assert_allclose(b.hinges[0], g.hinges[0])
    np.testing.assert_allclose(b.hinges[5], g.hinges[-5])
    assert abs(b.direction_deg) > 165


def test_gait_weights(tables):
    from diffwalk.tasks.gaits import GaitTables

    f, b, s = 0, 1, 2
    v = torch.tensor([[1.0, 0.0], [-0.6, 0.0], [0.0, 0.4], [0.7, 0.7], [1.0, 0.0]])
    stand = torch.tensor([False, False, False, False, True])
    w = tables.weights_for(v, stand)
    torch.testing.assert_close(w.sum(1), torch.ones(5))
    assert w[0, f] == 1 and w[1, b] == 1
    assert w[2, s] == 1  # no sidestep gait within 60 deg: the standing pose
    assert w[3, f] == 1  # 45 deg: the forward gait is the only one within 60 deg
    assert w[4, s] == 1
    # with a gait on each side the weights interpolate in angle
    g = tables.gaits
    left = type(g[0])("left", g[0].sway, g[0].height, g[0].quat, g[0].hinges, np.array([0.0, 0.4]), g[0].period)
    t2 = GaitTables([g[0], left, g[2]])
    w2 = t2.weights_for(torch.tensor([[0.5, 0.5]]), torch.tensor([False]))
    a_f = abs(math.degrees(t2.direction[0]) - 45)
    a_l = abs(math.degrees(t2.direction[1]) - 45)
    assert float(w2[0, 0]) == pytest.approx(a_l / (a_f + a_l), abs=1e-5)


# -- the commanded reference -----------------------------------------------------------------
def _cref(walker, tables, W=3, **kw):
    from diffwalk.tasks.reference import CommandedReference

    return CommandedReference(walker, tables, W, 75.0, dtype=torch.float64, **kw)


def test_commanded_reference_follows_the_command(walker, tables):
    from diffwalk.tasks.reference import heading_of

    W = 3
    cr = _cref(walker, tables, W)
    m = torch.ones(W, dtype=torch.bool)
    cr.command(m, velocity=torch.tensor([[1.2, 0.0], [-0.6, 0.0], [1.0, 0.0]], dtype=torch.float64),
               facing=torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64),
               stand=torch.tensor([False, False, True]))
    cr.reset(m, torch.zeros(W, dtype=torch.long), torch.zeros(W, 2, dtype=torch.float64))
    for _ in range(45):  # 3 s
        cr.commit(cr.k + 5)
    r = cr.at(cr.k)
    xy = r["path_xy"]
    assert float(xy[0, 0]) == pytest.approx(3.6, abs=1e-6) and abs(float(xy[0, 1])) < 1e-6
    back = torch.tensor([math.cos(0.5), math.sin(0.5)], dtype=torch.float64) * -1.8
    torch.testing.assert_close(xy[1], back, atol=1e-6, rtol=0)
    torch.testing.assert_close(xy[2], torch.zeros(2, dtype=torch.float64))  # standing stays
    yaw = heading_of(r["q"][:, 3:7])
    assert abs(float(yaw[0])) < math.radians(15) and abs(float(yaw[2]) - 1.0) < math.radians(5)
    # the root velocity of the reference is the command's plus the gait's sway
    v_mean = []
    for _ in range(19):  # one gait period at 1.2 / 1.03 cadence is ~1.08 s
        v_mean.append(cr.at(cr.k)["qd"][0, :2])
        cr.commit(cr.k + 5)
    assert float(torch.stack(v_mean).mean(0)[0]) == pytest.approx(1.2, abs=0.1)


def test_extrapolation_equals_commit(walker, tables):
    cr = _cref(walker, tables, 2)
    m = torch.ones(2, dtype=torch.bool)
    cr.command(m, velocity=torch.tensor([[1.0, 0.0], [0.0, 0.0]], dtype=torch.float64),
               facing=torch.tensor([0.0, 0.0], dtype=torch.float64), stand=torch.tensor([False, True]))
    cr.reset(m, torch.zeros(2, dtype=torch.long), torch.zeros(2, 2, dtype=torch.float64))
    cr.command(m, velocity=torch.tensor([[0.0, 0.0], [-0.6, 0.0]], dtype=torch.float64),
               facing=torch.tensor([2.0, 0.0], dtype=torch.float64), stand=torch.tensor([True, False]))
    ahead = cr.at(cr.k + 7)
    cr.commit(cr.k + 7)
    now = cr.at(cr.k)
    for key in ("q", "qd", "body_pos"):
        torch.testing.assert_close(ahead[key], now[key])
    # limited turning: 7 steps of 1/75 s at 2 rad/s
    assert float(cr.yaw[0]) == pytest.approx(7 / 75 * 2.0, abs=1e-9)
    with pytest.raises(ValueError):
        cr.at(cr.k - 1)


def test_blend_is_the_weighted_interpolation_of_each_gait(tables):
    """the one-gather blend against each gait's frames interpolated on their own (numpy)"""
    from diffwalk.tasks.gaits import GaitTables

    tables = GaitTables(tables.gaits, dtype=torch.float64)
    g = torch.Generator().manual_seed(4)
    W = 64
    ph = torch.rand(W, generator=g, dtype=torch.float64)
    ph[:2] = torch.tensor([0.0, 1.0 - 1e-9], dtype=torch.float64)
    w = torch.rand(W, tables.count, generator=g, dtype=torch.float64)
    w[:8] = torch.nn.functional.one_hot(torch.arange(8) % tables.count, tables.count).double()
    w = w / w.sum(1, keepdim=True)
    out = tables.sample(ph, w)
    for i in range(W):
        exp = {"sway": 0.0, "height": 0.0, "hinges": 0.0}
        quats = []
        for j, gait in enumerate(tables.gaits):
            n = len(gait.height)
            x = float(ph[i]) * n
            a = int(np.floor(x)) % n
            b, f = (a + 1) % n, x - np.floor(x)
            for key in exp:
                arr = np.asarray(getattr(gait, key), dtype=float)
                exp[key] = exp[key] + float(w[i, j]) * (arr[a] * (1 - f) + arr[b] * f)
            qa, qb = np.asarray(gait.quat[a], float), np.asarray(gait.quat[b], float)
            qb = -qb if qa @ qb < 0 else qb
            quats.append(qa * (1 - f) + qb * f)
        top = quats[int(np.argmax(w[i].numpy()))]
        q = sum(float(w[i, j]) * (qj if qj @ top >= 0 else -qj) for j, qj in enumerate(quats))
        for key, v in exp.items():
            np.testing.assert_allclose(out[key][i].numpy(), v, atol=1e-12)
        np.testing.assert_allclose(out["quat"][i].numpy(), q / np.linalg.norm(q), atol=1e-12)
    # the phase rate: each moving gait at speed / its speed (clamped) of its own rate
    speed = torch.linspace(0.0, 2.5, W, dtype=torch.float64)
    rate = tables.phase_rate(w, speed, 0.6, 1.5)
    exp = sum(w[:, j] * (speed / tables.gaits[j].speed).clamp(0.6, 1.5) / tables.gaits[j].period
              for j in range(tables.count) if tables.gaits[j].speed > 1e-6)
    torch.testing.assert_close(rate, exp)


def test_reference_motion_is_computed_when_read(walker, tables):
    """``at`` gives the pose at once and the velocities and kinematics on first use: the same
    values, every key listed, a copy complete"""
    cr = _cref(walker, tables, 2)
    m = torch.ones(2, dtype=torch.bool)
    cr.command(m, velocity=torch.tensor([[1.0, 0.0], [-0.5, 0.0]], dtype=torch.float64),
               facing=torch.tensor([0.0, 0.3], dtype=torch.float64), stand=torch.tensor([False, False]))
    cr.reset(m, torch.zeros(2, dtype=torch.long), torch.zeros(2, 2, dtype=torch.float64))
    r = cr.at(cr.k + 3)
    assert "qd" in r and "body_pos" in r and "missing" not in r and r.get("missing", 5) == 5
    q0, q1 = r["q"], cr.at(cr.k + 4)["q"]
    torch.testing.assert_close(r["qd"][:, :3], (q1[:, :3] - q0[:, :3]) * 75.0)
    torch.testing.assert_close(r["qd"][:, 6:], (q1[:, 7:] - q0[:, 7:]) * 75.0)
    full = dict(r)
    assert set(full) >= {"q", "qd", "body_pos", "body_quat", "body_vel", "body_angvel", "com_vel", "path_xy"}
    torch.testing.assert_close(full["body_pos"], cr.kin(q0, r["qd"])["body_pos"])
    with pytest.raises(KeyError):
        r["missing"]


# -- the environment -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env(walker, tables):
    from diffwalk.tasks.steering import COMMAND_FEATURES, SteeringEnv

    e = SteeringEnv(walker, tables, _problem(rewards={"walker_velocity": 0.5, "energy": 0.1}), worlds=4, seed=3,
                    randomize=None)
    assert e.observation_size == e.observer.size + COMMAND_FEATURES
    yield e
    e.close()


def test_env_gradient_reaches_the_action(env):
    obs = env.observe()
    assert obs.shape == (4, env.observation_size) and bool(torch.isfinite(obs).all())
    a = torch.zeros(4, env.action_size, dtype=env.dtype, requires_grad=True)
    r = env.step(a)
    assert bool(torch.isfinite(r.loss).all())
    assert "reward/walker_velocity" in r.terms and "velocity_error" in r.terms
    r.loss.sum().backward()
    assert a.grad is not None and float(a.grad.abs().sum()) > 0
    env.detach()


def test_env_observes_the_command(env):
    m = torch.ones(4, dtype=torch.bool)
    env.auto_commands = False
    env.commands.set(m, stand=torch.zeros(4, dtype=torch.bool), speed=torch.full((4,), 1.0, dtype=env.dtype),
                     offset_rad=torch.zeros(4, dtype=env.dtype))
    env.commands.write(env.cref.xy)
    f1 = env.command_features().clone()
    env.commands.set(m, stand=torch.ones(4, dtype=torch.bool))
    env.commands.write(env.cref.xy)
    f2 = env.command_features()
    assert torch.all(f1[:, 4] == 0) and torch.all(f2[:, 4] == 1)
    assert float(torch.linalg.vector_norm(f1[:, :2], dim=-1).mean()) == pytest.approx(1.0, abs=1e-5)
    assert float(f2[:, :2].abs().max()) == 0.0
    env.auto_commands = True


def test_reference_follows_the_character(walker, tables):
    """style.follow_seconds pulls the path towards the character's root after every decision by
    decision_seconds / follow_seconds of the offset; 0 leaves it"""
    from diffwalk.tasks.steering import SteeringEnv

    offsets = {}
    for follow in (0.0, 0.5):
        e = SteeringEnv(walker, tables, _problem(style={"gaits": [{"clip": str(ROOT / "mocap" / "walk.bvh")}],
                                                        "follow_seconds": follow}),
                        worlds=2, seed=3, randomize=None, auto_commands=False)
        m = torch.ones(2, dtype=torch.bool)
        e.commands.set(m, stand=torch.ones(2, dtype=torch.bool))
        e.reset(m)
        q = e.q.clone()
        q[1, 0] += 0.3  # world 1 stands 0.3 m ahead of its reference
        e.q = q
        e._kin = None
        before = (e.q[:, :2] - e.cref.at(e.k)["q"][:, :2]).detach()
        e.step(torch.zeros(2, e.action_size, dtype=e.dtype))
        after = (e.q[:, :2] - e.cref.at(e.k)["q"][:, :2]).detach()
        offsets[follow] = (float(before[1, 0]), float(after[1, 0]))
        e.close()
    a = min(1.0, (1 / 15) / 0.5)
    b0, a0 = offsets[0.0]
    b1, a1 = offsets[0.5]
    assert b0 == pytest.approx(0.3, abs=1e-3) and b1 == pytest.approx(0.3, abs=1e-3)
    assert a0 == pytest.approx(0.3, abs=0.03)  # the free path stays (the character moves a little)
    assert a1 == pytest.approx(a0 * (1 - a), abs=1e-4)


def test_joint_power_equals_generalized_power(env):
    target, strength = env.actions_to_control(torch.zeros(4, env.action_size, dtype=env.dtype))
    tau, om = env.joint_drive(target, strength)
    d = env.driven
    q = env.q[:, 7:][:, d - 6]
    t = env._kp * (target[:, d] - q) - env._kd * env.qd[:, d]
    lim = torch.sqrt(env._lim2)[env._dof_joint] * strength[:, env._dof_joint]
    t = lim * torch.tanh(t / lim)
    torch.testing.assert_close((tau * om).sum((1, 2)), (t * env.qd[:, d]).sum(1))


def test_state_dict_round_trip(env):
    sd = env.state_dict()
    obs0 = env.observe().clone()
    env.step(torch.zeros(4, env.action_size, dtype=env.dtype))
    env.load_state_dict(sd)
    torch.testing.assert_close(env.observe(), obs0)


# -- schedules and their measurements --------------------------------------------------------
def test_schedule_errors(tmp_path):
    from diffwalk.tasks.schedule import ScheduleError, load_schedule

    for text, needle in (("segments: [{seconds: 2, mode: fly}]", "mode"), ("segments: []", "non-empty"),
                         ("segments: [{mode: stand}]", "needs seconds"), ("steps: []", "'segments'"),
                         ("segments: [{seconds: 2, sped: 1}]", "unknown key(s) 'sped'"),
                         ("segments: [{seconds: -1}]", "> 0")):
        p = tmp_path / "s.yaml"
        p.write_text(text)
        with pytest.raises(ScheduleError, match=None) as e:
            load_schedule(p)
        assert needle in str(e.value), (text, str(e.value))


def test_random_schedule_follows_the_distribution():
    from diffwalk.tasks.schedule import random_schedule

    prob = _problem()
    s = random_schedule(prob.commands, 200.0, (3.0, 6.0), seed=4)
    assert sum(x.seconds for x in s) >= 200.0
    modes = {x.mode for x in s}
    assert modes <= {"forward", "backward", "left", "stand"} and len(modes) == 4
    for x in s:
        if x.mode != "stand":
            lo, hi = prob.commands.speed.get(x.mode, prob.commands.speed["forward"])
            assert lo <= x.speed <= hi
    assert random_schedule(prob.commands, 30.0, (3.0, 6.0), seed=4) == s[:len(random_schedule(
        prob.commands, 30.0, (3.0, 6.0), seed=4))]


def test_segment_measurements_on_a_synthetic_trace():
    from diffwalk.tasks.evaluate import _segment_rows, summarize
    from diffwalk.tasks.schedule import Segment, segment_starts

    dt = 1 / 15
    n = 150  # 10 s
    t = (np.arange(n) + 1) * dt
    sch = [[Segment(5.0, "forward", 1.2), Segment(5.0, "stand")]]
    W = 1
    xy = np.zeros((n, W, 2))
    xy[:75, 0, 0] = t[:75] * 1.0  # 1.0 m/s where 1.2 is commanded
    xy[75:, 0, 0] = 5.0 + (t[75:] - 5.0) * 0.002  # drifts 1 cm over 5 s standing
    cmd = np.zeros((n, W, 2))
    cmd[:75, 0, 0] = 1.2
    tr = {"t": t, "xy": xy, "cmd_v": cmd, "yaw": np.full((n, W), 5.0), "head_yaw": np.full((n, W), -10.0),
          "cmd_facing": np.zeros((n, W)), "fell": np.zeros((n, W), dtype=bool),
          "work": np.cumsum(np.full((n, W), 100.0 * dt), 0), "stand": np.zeros((n, W), dtype=bool)}
    rows = _segment_rows(tr, sch, [segment_starts(sch[0])], dt, 1.5, 2.0)
    assert rows[0]["velocity_error_m_s"] == pytest.approx(0.2, abs=1e-9)
    assert rows[0]["facing_error_deg"] == pytest.approx(5.0) and rows[0]["look_error_deg"] == pytest.approx(10.0)
    assert rows[0]["power_w"] == pytest.approx(100.0, rel=0.05)
    assert rows[1]["stand_drift_m"] == pytest.approx(0.002 * (5.0 - 1.5 - dt), abs=1e-3)
    s = summarize(rows, tr, sch, [segment_starts(sch[0])], 2.0)
    assert s["falls"] == 0 and s["schedules_without_fall_at_switch"] == 1
    # a fall just after the switch
    tr["fell"][80:, 0] = True
    rows = _segment_rows(tr, sch, [segment_starts(sch[0])], dt, 1.5, 2.0)
    assert rows[1]["fell_at_switch"] and not rows[0]["fell"]
    assert rows[1]["fell_after_s"] == pytest.approx(81 * dt - 5.0) and rows[1]["previous_mode"] == "forward"
    s = summarize(rows, tr, sch, [segment_starts(sch[0])], 2.0)
    assert s["schedules_without_fall_at_switch"] == 0
    assert s["falls_by_mode"] == {"stand": 1} and s["falls_at_switch_by_change"] == {"forward->stand": 1}
    # a fall within the first segment: counted there, not at a switch
    tr["fell"][30:, 0] = True
    rows = _segment_rows(tr, sch, [segment_starts(sch[0])], dt, 1.5, 2.0)
    s = summarize(rows, tr, sch, [segment_starts(sch[0])], 2.0)
    assert s["falls_by_mode"] == {"forward": 1} and s["falls_at_switch_by_change"] == {}
    assert rows[1].get("after_fall")


# -- the commands ----------------------------------------------------------------------------
def test_train_and_play_write_their_outputs(tmp_path):
    top = tmp_path / "seeds"
    out = top / "seed-0"
    cmd = [sys.executable, "-m", "diffwalk", "train", str(PROBLEMS / "steer_all.yaml"), "--quick", "--out", str(top),
           "--seeds", "0", "1", "--no-progress", "--steps", "96", "--set", "gradient.worlds=4", "--set", "gradient.horizon=4",
           "--set", "evaluation.test_schedules=2", "--set", "evaluation.test_seconds=3",
           "--set", "evaluation.validation_seconds=2", "--set", "evaluation.stand_seconds=2"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    for f in ("problem.yaml", "problem.json", "gaits.json", "policy.pt", "checkpoint.pt", "metrics.json",
              "history.csv", "learning_curve.png", "commands.png", "contacts.png", "power.png", "motion.bvh",
              "reference.bvh", "preview.png", "test_gradient.json"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["gradient"]["time/env_steps"] >= 96 and m["test/schedules"] == 2
    m1 = json.loads((top / "seed-1" / "metrics.json").read_text())
    assert m1["seed"] == 1 and m["seed"] == 0
    seeds = json.loads((top / "seeds.json").read_text())
    row = seeds["rows"]["test/schedules_without_fall"]
    vals = [m["test/schedules_without_fall"], m1["test/schedules_without_fall"]]
    assert row["worst"] == min(vals) and row["mean"] == pytest.approx(sum(vals) / 2)
    assert "schedules without a fall" in (top / "seeds.md").read_text()
    assert "targets" in m and "no_fall_at_switch_31_of_32" in m["targets"]
    from diffwalk.motion import read

    clip = read(out / "motion.bvh")
    assert clip.frame_count >= 3 * 75
    sched = tmp_path / "s.yaml"
    sched.write_text("segments:\n  - {seconds: 1, mode: stand}\n  - {seconds: 1.5, mode: forward, speed: 1.0}\n")
    r = subprocess.run([sys.executable, "-m", "diffwalk", "play", str(out), "--commands", str(sched), "--format",
                        "json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert [s["mode"] for s in rep["segments"]] == ["stand", "forward"]
    assert (out / "play" / "s" / "play.json").is_file() and (out / "play" / "s" / "motion.bvh").is_file()
    bad = tmp_path / "bad.yaml"
    bad.write_text("segments: [{seconds: 1, mode: hop}]")
    r = subprocess.run([sys.executable, "-m", "diffwalk", "play", str(out), "--commands", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "mode" in r.stderr and "Traceback" not in r.stderr


def test_gaits_of_one_direction_blend_by_speed(forward_gait):
    from diffwalk.tasks.gaits import Gait, GaitTables, align_phase

    _, g = forward_gait
    slow = Gait("slow", g.sway, g.height, g.quat, g.hinges, g.velocity * 0.6, g.period)
    fast = Gait("fast", g.sway, g.height, g.quat, g.hinges, g.velocity * 1.6, g.period)
    t = GaitTables([slow, g, fast])
    assert t.groups == [[0, 1, 2]]
    u = torch.tensor(g.velocity / g.speed, dtype=torch.float32)
    v = torch.tensor([0.3, float(g.speed) * 0.8, float(g.speed) * 1.6, 5.0])[:, None] * u[None]
    w = t.weights_for(v, torch.zeros(4, dtype=torch.bool))
    torch.testing.assert_close(w.sum(1), torch.ones(4))
    assert float(w[0, 0]) == 1.0 and float(w[3, 2]) == 1.0  # clamped at the ends
    assert float(w[1, 0]) == pytest.approx(0.5, abs=0.02) and float(w[1, 1]) == pytest.approx(0.5, abs=0.02)
    assert float(w[2, 2]) == pytest.approx(1.0, abs=1e-3)
    # speed_blend nearest: one gait of the group, the nearest by speed ratio (0.8 of g: g, not slow;
    # 0.7 of g: slow, 0.6 < 0.7 and 0.7 / 0.6 < 1 / 0.7)
    v2 = torch.tensor([0.3, float(g.speed) * 0.8, float(g.speed) * 0.7, float(g.speed) * 1.2])[:, None] * u[None]
    wn = t.weights_for(v2, torch.zeros(4, dtype=torch.bool), speed_blend="nearest")
    assert wn.tolist() == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    # a cycle that starts elsewhere is shifted back onto the first
    k = g.frames // 3
    rolled = Gait("r", np.roll(g.sway, k, 0), np.roll(g.height, k, 0), np.roll(g.quat, k, 0), np.roll(g.hinges, k, 0),
                  g.velocity, g.period)
    back = align_phase(rolled, g)
    assert np.abs(back.hinges - g.hinges).max() < 0.15


def test_gait_pattern_measures():
    from diffwalk.tasks.evaluate import _foot_switches

    dt = 1 / 15
    n = 60
    t = np.arange(n) * dt
    ph = 2 * np.pi * t / 1.0  # a 1 s stride
    tr = {"cmd_v": np.tile([[[1.0, 0.0]]], (n, 1, 1)), "xy": np.stack([t, 0 * t], -1)[:, None],
          "foot_l": np.stack([t + 0.3 * np.sin(ph), 0 * t], -1)[:, None],
          "foot_r": np.stack([t - 0.3 * np.sin(ph), 0 * t], -1)[:, None],
          "hand_l": np.stack([t - 0.2 * np.sin(ph), 0 * t], -1)[:, None],  # antiphase with its own leg
          "hand_r": np.stack([t + 0.2 * np.sin(ph), 0 * t], -1)[:, None],
          "contact_l": (np.sin(ph) < 0.3)[:, None], "contact_r": (np.sin(ph) > -0.3)[:, None]}
    m = _foot_switches(tr, 0, np.arange(n), dt)
    assert m["arm_leg_correlation"] == pytest.approx(-1.0, abs=1e-6)
    assert m["foot_switch_mean_s"] == pytest.approx(0.5, abs=dt + 1e-9)  # a switch every half stride
    assert m["contact_correlation"] < 0 and m["flight_fraction"] == 0.0
    tr["contact_r"] = tr["contact_l"]  # both feet together: a gallop's or hop's pattern
    assert _foot_switches(tr, 0, np.arange(n), dt)["contact_correlation"] == pytest.approx(1.0)


def test_steering_on_terrain(walker, tables):
    """env.terrain in a steering problem: worlds start on the ground, training worlds draw a
    variant per episode, the schedule test counts falls from the ground under the root"""
    from diffwalk.learn.config import RandomizeConfig
    from diffwalk.tasks.evaluate import run_schedules
    from diffwalk.tasks.schedule import Segment
    from diffwalk.tasks.steering import SteeringEnv

    prob = _problem(env={"terrain": {"hills_deg": 8.0, "rough_m": 0.02, "variants": 3, "size_m": [12.0, 12.0]}})
    e = SteeringEnv(walker, tables, prob, worlds=6, seed=1, randomize=RandomizeConfig())
    try:
        first = e.terrain_index.clone()
        e.reset(torch.ones(6, dtype=torch.bool))
        gap = e.observer.lowest_point(e.kinematics()).min(1).values
        assert torch.all(gap > -1e-5) and torch.all(gap < 0.02), gap
        assert len(set(first.tolist()) | set(e.terrain_index.tolist())) > 1
        # standing on its terrain: not a fall; the same states 1 m lower (below the ground): fallen
        q = e.q.clone()
        assert not bool(e.fell(q, 0.3).any())
        q[:, 2] -= 1.0
        assert bool(e.fell(q, 0.3).all())
    finally:
        e.close()
    ev = SteeringEnv(walker, tables, prob, worlds=2, seed=2, randomize=None)
    try:
        policy = lambda obs: torch.zeros(obs.shape[0], ev.action_size, dtype=ev.dtype)  # noqa: E731
        out = run_schedules(policy, ev, [[Segment(mode="stand", seconds=0.5)]] * 2, 0.5, fall_height_m=0.3)
        assert out["summary"]["schedules"] == 2
        assert out["summary"]["schedules_without_fall"] == 2  # standing on the hills is not a fall
    finally:
        ev.close()


def test_reference_foot_slip():
    """a sidestep with no sidestep gait is the standing pose sliding: its feet slide at the
    commanded speed; a trajectory-optimised sidestep gait at its own speed slides none"""
    from diffwalk.character import load_character
    from diffwalk.tasks.library import build_library, reference_foot_slip

    art = load_character("walker").with_strength("human")
    p = _problem(commands={"modes": {"forward": 0.5, "left": 0.5}, "speed": {"forward": [1.0, 1.0],
                                                                         "left": [0.2, 0.4]}})
    t, _ = build_library(p, art, 75.0, log=lambda s: None)
    rows = {(r["mode"], round(r["speed_m_s"], 2)): r["stance_foot_speed_m_s"] for r in reference_foot_slip(p, art, t, 75.0)}
    assert set(rows) == {("forward", 1.0), ("left", 0.2), ("left", 0.3), ("left", 0.4)}
    for v in (0.2, 0.3, 0.4):
        assert rows[("left", v)] == pytest.approx(v, abs=0.02)
    p2 = _problem(commands={"modes": {"left": 1.0}, "speed": {"forward": [1.0, 1.0], "left": [0.4, 0.4]}},
                  style={"gaits": [{"clip": str(ROOT / "mocap" / "gaits" / "walker_left_0.4.npz")}]})
    t2, _ = build_library(p2, art, 75.0, log=lambda s: None)
    (row,) = reference_foot_slip(p2, art, t2, 75.0)
    assert row["mode"] == "left" and row["stance_foot_speed_m_s"] < 0.02
