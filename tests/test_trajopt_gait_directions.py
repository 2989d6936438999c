"""Gait problems in other directions than forward (diffwalk.trajopt: ``velocity``, ``symmetry``).

- the schema: ``velocity: [vx, vy]`` beside ``speed`` (one of the two), ``symmetry: mirror |
  none`` (null: mirror unless the velocity has a sideways part), a sidestep with the mirror is an
  error, ``warm_start.reverse``; bad values exit the CLI with status 2 and one line;
- ``speed: v`` and ``velocity: [v, 0]`` build the same NLP;
- the full-cycle formulation (``symmetry: none``): twice the mesh, the period as the variable,
  the cycle's displacement in the periodicity, the mean heading constraint, the contact-timing
  limits in both half cycles with the feet swapped, derivatives that match CasADi's AD;
- the walk clip played backwards in time faces forward and moves backwards;
- small solves of a sidestep (full cycle) and a backward walk (mirrored half cycle, from the
  reversed clip): the Reference each writes moves at the commanded velocity in the heading
  frame, measured by the steering gait library (diffwalk.tasks.gaits.gait_from_playback).

The library problems themselves (problems/gait_lib_*.yaml) are in the slow test at the end.
"""

import functools
import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.trajopt.gait import GaitOCP
from diffwalk.trajopt.gaitmodel import GaitModel
from diffwalk.trajopt.mirror import mirror_maps
from diffwalk.trajopt.problem import GaitProblem, ProblemError, load_problem
from diffwalk.trajopt.runner import initial_guess
from diffwalk.trajopt.trajectory import GaitTrajectory

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "mocap" / "walk.bvh"


def write(tmp_path, text, name="p.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@functools.lru_cache(maxsize=1)
def walker_model():
    art = load_character("walker")
    return art, GaitModel(art), mirror_maps(art)


# ------------------------------------------------------------------------------ the schema


def test_velocity_speed_and_symmetry_defaults(tmp_path):
    p = load_problem(write(tmp_path, "velocity: [0.0, 0.4]\n"))
    assert p.travel_velocity() == (0.0, 0.4) and p.speed is None
    assert not p.mirrored() and p.symmetry is None  # a sideways velocity: the full cycle by default
    assert isinstance(p.velocity, tuple)
    p = load_problem(write(tmp_path, "velocity: [-0.6, 0]\n"))
    assert p.travel_velocity() == (-0.6, 0.0) and p.mirrored() and p.travel_speed() == pytest.approx(0.6)
    assert p.clip_reversed()  # backwards: the clip is played backwards unless told otherwise
    p = load_problem(write(tmp_path, "velocity: [-0.6, 0]\nwarm_start: {reverse: false}\n"))
    assert not p.clip_reversed()
    p = load_problem(write(tmp_path, "speed: 0.8\n"))
    assert p.travel_velocity() == (0.8, 0.0) and p.mirrored() and not p.clip_reversed()
    assert GaitProblem().travel_velocity() == (1.2, 0.0)  # neither: the old default speed
    p = load_problem(write(tmp_path, "velocity: [0.5, 0]\nsymmetry: none\n"))
    assert not p.mirrored()  # a forward walk may be solved over the full cycle too
    for name in ("gait_walk", "gait_walk_standing", "gait_walk_clip"):
        q = load_problem(ROOT / "problems" / f"{name}.yaml")
        assert q.mirrored() and q.travel_velocity()[1] == 0 and not q.clip_reversed()


@pytest.mark.parametrize("text, words", [
    ("velocity: [0.0, 0.4]\nsymmetry: mirror\n", ["symmetry", "mirror", "sideways", "symmetry: none"]),
    ("speed: 1.0\nvelocity: [1.0, 0.0]\n", ["speed", "velocity", "give one"]),
    ("velocity: [0.5]\n", ["velocity must be a list of 2 numbers"]),
    ("velocity: fast\n", ["velocity must be", "'fast'"]),
    ("velocity: [0.5, true]\n", ["velocity must be a list of 2 numbers"]),
    ("velocity: [20.0, 0.0]\n", ["velocity", "at most 10 m/s"]),
    ("symmetry: half\n", ["symmetry must be one of mirror, none"]),
    ("speed: -0.6\n", ["speed", ">= 0", "velocity"]),
    ("warm_start: {reverse: maybe}\n", ["warm_start.reverse must be"]),
    ("velocityy: [0.5, 0]\n", ["unknown key 'velocityy'", "velocity", "symmetry"]),
    ("limits: {foot_gap: 2.0}\n", ["limits.foot_gap", "(-0.5, 0.5)"]),
    ("warm_start: {source: step}\n", ["warm_start.source", "steps"]),
])
def test_bad_direction_values(tmp_path, text, words):
    with pytest.raises(ProblemError) as e:
        load_problem(write(tmp_path, text))
    msg = str(e.value)
    assert "\n" not in msg and "p.yaml" in msg
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize("text, word", [
    ("velocity: [0.0, -0.4]\nsymmetry: mirror\n", "symmetry"),
    ("velocity: [0.3]\n", "velocity"),
])
def test_cli_bad_direction_exit_2_no_output(tmp_path, text, word):
    bad = write(tmp_path, text)
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "diffwalk.cli", "trajopt", str(bad), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and word in lines[0] and str(bad) in lines[0], lines
    assert not out.exists()


def test_library_problems_load():
    want = {"forward_0.6": (0.6, 0.0), "forward_1.2": (1.2, 0.0), "forward_1.8": (1.8, 0.0),
            "backward_0.6": (-0.6, 0.0), "left_0.4": (0.0, 0.4), "right_0.4": (0.0, -0.4)}
    base = load_problem(ROOT / "problems" / "gait_walk.yaml")
    for name, v in want.items():
        p = load_problem(ROOT / "problems" / f"gait_lib_{name}.yaml")
        assert p.character == "walker" and p.travel_velocity() == v, name
        assert p.limits.torque == base.limits.torque, name  # the other gait problems' torque bound
        assert p.mirrored() == (v[1] == 0), name
    assert load_problem(ROOT / "problems" / "gait_lib_backward_0.6.yaml").clip_reversed()
    # the right sidestep is the left one's mirror image: the other foot leads
    left = load_problem(ROOT / "problems" / "gait_lib_left_0.4.yaml")
    right = load_problem(ROOT / "problems" / "gait_lib_right_0.4.yaml")
    assert {left.warm_start.start, right.warm_start.start} == {"left_touchdown", "right_touchdown"}
    assert left.replace(velocity=(0.0, -0.4), source=right.source, **{"warm_start.start": "right_touchdown"}) == right


# ------------------------------------------------------------------------------ the formulation


def small(**changes):
    p = GaitProblem(source="test-directions", half_period=(0.4, 0.6))
    kw = {"mesh.intervals": 2, "mesh.method": "hermite_simpson", "cost.smoothness": 0.01}
    kw.update(changes)
    return p.replace(**kw)


def nlp_arrays(ocp):
    x0, _ = initial_guess(ocp, ocp.problem, None, 0.0)
    z0 = ocp.to_z(x0)
    g = np.array(ocp.g_fn(z0)).ravel()
    return {"x0": x0, "lb": ocp.x_lb, "ub": ocp.x_ub, "lbg": ocp.lbg, "ubg": ocp.ubg, "g": g}


def test_speed_is_velocity_along_x():
    _, md, mm = walker_model()
    a = nlp_arrays(GaitOCP(small(speed=0.9), md, mm))
    b = nlp_arrays(GaitOCP(small(velocity=(0.9, 0.0)), md, mm))
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    c = nlp_arrays(GaitOCP(small(velocity=(0.8, 0.0)), md, mm))  # the comparison has teeth
    assert not np.array_equal(a["g"], c["g"]) or not np.array_equal(a["ub"], c["ub"])


@pytest.mark.parametrize("method", ["hermite_simpson", "radau"])
def test_full_cycle_formulation(method):
    _, md, mm = walker_model()
    vx, vy = 0.1, 0.4
    prob = small(velocity=(vx, vy), **{"mesh.method": method, "mesh.degree": 2, "limits.swing_clearance": 0.02,
                                      "limits.swing_window": (0.2, 0.6), "limits.stance_height": 0.003,
                                      "limits.stance_window": (0.0, 0.8)})
    ocp = GaitOCP(prob, md, mm)
    half = GaitOCP(small(velocity=(vx, 0.0), **{"mesh.method": method, "mesh.degree": 2}), md, mm)
    assert ocp.segments == 2 and not ocp.mirrored and ocp.mirror.is_identity and half.segments == 1
    assert ocp.scheme.N == 2 * half.scheme.N
    assert ocp.T_bounds == (0.4, 0.6)  # the half period's; the variable is the period
    T = ocp.blocks["T"]
    assert ocp.x_lb[T.offset] == pytest.approx(0.8) and ocp.x_ub[T.offset] == pytest.approx(1.2)
    names = set(ocp.g_names)
    assert {"periodic_p", "periodic_v", "heading"} <= names and not any(n.startswith("mirror") for n in names)
    assert "heading" not in set(half.g_names)
    # x(0) = y(0) = 0; the lateral bounds leave room for the cycle's displacement
    P = ocp.blocks["P"]
    for i in (0, 1):
        assert ocp.x_lb[P.offset + i] == ocp.x_ub[P.offset + i] == 0.0
    assert ocp.x_ub[P.offset + md.nv * (ocp.scheme.points - 1) + 1] >= vy * 1.2

    # the constraints' values on a motion that is periodic with the displacement (v T) and faces
    # forward on average: the periodicity and heading rows vanish; shift it and they do not
    x0, _ = initial_guess(ocp, prob, None, 0.0)
    Tv, Pm, V, A, U, F = ocp.unpack(x0)
    assert Tv == pytest.approx(1.0)  # the guess spans the cycle: twice the middle of the half period
    assert Pm[1, -1] == pytest.approx(vy * Tv) and Pm[0, -1] == pytest.approx(vx * Tv)
    g = np.array(ocp.g_fn(ocp.to_z(x0))).ravel() * ocp.g_scale
    for name in ("periodic_p", "periodic_v", "heading"):
        assert np.abs(g[ocp.g_names == name]).max() < 1e-9, name
    Pm2 = Pm.copy()
    Pm2[3] += 0.05  # turned by 0.05 rad: the mean heading is off
    Pm2[1, -1] += 0.03  # and the cycle ends 3 cm off to the side
    g2 = np.array(ocp.g_fn(ocp.to_z(ocp.pack(Tv, Pm2, V, A, U, F)))).ravel() * ocp.g_scale
    assert abs(g2[ocp.g_names == "heading"][0]) == pytest.approx(0.05, rel=1e-6)
    assert np.abs(g2[ocp.g_names == "periodic_p"]).max() == pytest.approx(0.03, rel=1e-6)

    # contact timing: in the second half the feet change roles
    S = ocp.scheme
    sw_pts = int(np.sum(md.contact_foot == ocp.swing_foot()))
    ld_pts = int(np.sum(md.contact_foot == ocp.leading_foot()))
    loc = [(h, 2 * S.tau[i] - h) for i in S.dyn for h in (0, 1) if h <= 2 * S.tau[i] <= h + 1]
    n_sw = [sum(1 for h, t in loc if h == k and 0.2 <= t <= 0.6) for k in (0, 1)]
    n_st = [sum(1 for h, t in loc if h == k and 0.0 <= t <= 0.8) for k in (0, 1)]
    assert (ocp.g_names == "swing").sum() == n_sw[0] * sw_pts + n_sw[1] * ld_pts
    assert (ocp.g_names == "stance").sum() == n_st[0] * ld_pts + n_st[1] * sw_pts
    from diffwalk.trajopt.warmstart import Guesser

    stance = Guesser(ocp).walking_stance(S.tau)
    lead, swing = ocp.leading_foot(), ocp.swing_foot()
    first = (S.tau > 0.5 * 0.2) & (S.tau < 0.5 * 0.6)
    second = (S.tau > 0.5 + 0.5 * 0.2) & (S.tau < 0.5 + 0.5 * 0.6)
    assert first.any() and second.any()
    assert not stance[swing][first].any() and stance[lead][first].all()
    assert not stance[lead][second].any() and stance[swing][second].all()

    # the hand-assembled derivatives equal CasADi's AD of the same NLP
    rng = np.random.default_rng(2)
    z0 = ocp.to_z(x0) + 0.01 * rng.normal(size=ocp.nz)
    z, gs, f = ocp.nlp["x"], ocp.nlp["g"], ocp.nlp["f"]
    J_ad = np.array(ca.Function("J", [z], [ca.jacobian(gs, z)])(z0))
    J1 = np.array(ocp._jac_fn(z0, [])[1])
    assert np.abs(J1 - J_ad).max() <= 1e-9 * max(1.0, np.abs(J_ad).max())
    lam = rng.normal(size=ocp.ng)
    H_ad = np.array(ca.Function("H", [z], [ca.triu(ca.hessian(0.7 * f + ca.dot(ca.MX(lam), gs), z)[0])])(z0))
    H1 = np.array(ocp._hess_fn(z0, [], 0.7, lam))
    assert np.abs(H1 - H_ad).max() <= 1e-9 * max(1.0, np.abs(H_ad).max())


def test_reversed_clip_faces_forward_and_moves_backwards():
    from diffwalk.trajopt.warmstart import clip_motion

    art = load_character("walker")
    fwd, _ = clip_motion(WALK, art)
    bwd, how = clip_motion(WALK, art, reverse=True)
    assert "backwards" in how
    assert fwd.speed > 0.5 and bwd.speed == pytest.approx(-fwd.speed, rel=1e-6)
    t = np.linspace(0, bwd.period, 80, endpoint=False)
    assert abs(np.mean(bwd.p(t)[:, 3])) < 0.2 and abs(np.mean(fwd.p(t)[:, 3])) < 0.2  # yaw near 0: facing +x
    assert bwd.foot_switch_period() == pytest.approx(fwd.foot_switch_period(), abs=0.05)
    # frame i of the reversed clip is frame n - i of the forward one, its velocities negated
    n = fwd.n
    fq, bq = np.array(fwd.reference.q), np.array(bwd.reference.q)
    assert bq.shape == fq.shape and np.array_equal(bq[7], fq[n - 7]) and np.array_equal(bq[0], fq[n])
    assert np.array_equal(np.array(bwd.reference.qd)[7], -np.array(fwd.reference.qd)[n - 7])
    # its touchdowns are the forward clip's lift-offs
    ref = fwd.reference
    c = np.array(ref.contacts[:-1, list(ref.contact_bodies).index("foot_l")], dtype=bool)
    lift = [i for i in range(n) if not c[i] and c[i - 1]]  # forward lift-off frames (first frame off)
    td = bwd.touchdowns["foot_l"] * bwd.fps
    assert any(min(abs((n - 1 - lo) - x), abs(n - lo - x)) <= 1 for lo in lift for x in td), (lift, td)


@pytest.mark.parametrize("velocity", [(0.0, 0.4), (0.3, 0.0)])
def test_stepping_guess_plants_and_swings_the_feet(velocity):
    """warm_start.source: steps: the stance foot stays flat on its footprint (no slip), the swing
    foot is up inside the swing window and lands a cycle's displacement on; the guess is periodic
    (full cycle) or the mirror of itself (half cycle). (Flat feet and the walker's ankle range of
    +-20 degrees limit its reach: from about 0.5 m/s forward the ends of the stance tilt the foot.)"""
    from diffwalk.trajopt.warmstart import Guesser

    _, md, mm = walker_model()
    prob = small(velocity=velocity, **{"mesh.intervals": 6, "warm_start.source": "steps",
                                       "limits.swing_clearance": 0.02, "limits.swing_window": (0.1, 0.6)})
    ocp = GaitOCP(prob, md, mm)
    x0, how = initial_guess(ocp, prob, None, 0.0)
    assert how == "steps"
    T, P, V = ocp.unpack(x0)[:3]
    S = ocp.scheme
    plan = Guesser(ocp).step_plan(T / ocp.segments)
    stance = Guesser(ocp)._step_stance(S.tau * T, plan)
    r = md.dyn.cp_radius[md.contact_index]
    lead, swing = ocp.leading_foot(), ocp.swing_foot()
    for i in range(S.points):
        pos, vel = (np.array(x) for x in md.contact_points(P[:, i], V[:, i]))
        for j in range(2):
            pts = md.contact_foot == j
            h = pos[pts, 2] - r[pts]
            if stance[j, i]:
                assert np.ptp(h) < 1e-4 and h.max() < 0.0  # flat, carrying weight
                assert np.abs(vel[pts, :2]).max() < 1e-3  # planted
        loc = (S.tau[i] * ocp.segments) % 1.0
        up = swing if S.tau[i] * ocp.segments < 1 else lead
        if 0.1 <= loc <= 0.6 and S.tau[i] < 1:
            pts = md.contact_foot == up
            assert (pos[pts, 2] - r[pts]).min() > 0.01, (i, S.tau[i])
    if ocp.mirrored:
        assert np.abs(mm.p(P[:, 0]) + np.r_[velocity[0] * T, np.zeros(md.nv - 1)] - P[:, -1]).max() < 1e-3
    else:
        assert np.abs(P[2:, 0] - P[2:, -1]).max() < 1e-6 and np.allclose(P[:2, -1], np.array(velocity) * T)


def test_foot_gap_rows():
    """limits.foot_gap: per dynamics point, every left sole point's y minus every right one's,
    bounded below by the gap; off by default"""
    _, md, mm = walker_model()
    assert "foot_gap" not in set(GaitOCP(small(), md, mm).g_names)
    ocp = GaitOCP(small(velocity=(0.0, 0.3), **{"limits.foot_gap": 0.05}), md, mm)
    sel = ocp.g_names == "foot_gap"
    left = np.nonzero(md.contact_foot == md.left_foot)[0]
    right = np.nonzero(md.contact_foot != md.left_foot)[0]
    assert sel.sum() == len(left) * len(right) * ocp.scheme.ndyn
    assert np.allclose(ocp.lbg[sel] * ocp.g_scale[sel], 0.05) and np.all(np.isinf(ocp.ubg[sel]))
    x0, _ = initial_guess(ocp, ocp.problem, None, 0.0)
    rng = np.random.default_rng(3)
    T, P, V, A, U, F = ocp.unpack(x0)
    P = P + rng.normal(scale=0.1, size=P.shape) * (np.arange(md.nv) >= 6)[:, None]
    z = ocp.to_z(ocp.pack(T, P, V, A, U, F))
    g = np.array(ocp.g_fn(z)).ravel()[sel] * ocp.g_scale[sel]
    P = ocp.unpack(ocp.to_x(z))[1]
    want = []
    for i in ocp.scheme.dyn:
        y = np.array(md.contact_points(P[:, i], np.zeros(md.nv))[0])[:, 1]
        want += [y[a] - y[b] for a in left for b in right]
    assert np.allclose(g, want, atol=1e-9) and np.ptp(want) > 0.01


# ------------------------------------------------------------------------------ small solves


def gait_velocity(ref):
    """the Reference's velocity and period as the steering gait library measures them"""
    from diffwalk.learn.playback import make_playback
    from diffwalk.tasks.gaits import gait_from_playback

    art = load_character("walker").with_strength("human")
    g = gait_from_playback(make_playback(ref, art))
    return np.asarray(g.velocity, dtype=float), float(g.period)


def small_solve(prob, tmp_path):
    from diffwalk.motion.reference import Reference
    from diffwalk.trajopt.outputs import gait_reference
    from diffwalk.trajopt.runner import setup, solve_problem

    su = setup(prob)
    ocp, sol, su, _ = solve_problem(prob, setup_result=su)
    traj = GaitTrajectory(sol, ocp.model, su[2])
    path = gait_reference(traj, source="test").save(tmp_path / "reference.npz")
    return ocp, sol, traj, Reference.load(path)


def quick(**changes):
    """a small problem (3 Hermite-Simpson intervals per half cycle) that IPOPT solves in a few
    hundred iterations (half a minute to a minute on a busy 2-core machine)"""
    kw = {"mesh.intervals": 3, "mesh.method": "hermite_simpson", "solver.max_iter": 800, "cost.smoothness": 0.01}
    kw.update(changes)
    return GaitProblem(source="test-quick", half_period=0.35).replace(**kw)


def test_small_sidestep_moves_left(tmp_path):
    vy = 0.2
    prob = quick(velocity=(0.0, vy), **{"warm_start.source": "steps"})
    assert not prob.mirrored()
    ocp, sol, traj, ref = small_solve(prob, tmp_path)
    r = sol.report
    assert r["success"], r["status"]
    assert r["symmetry"] == "none" and r["max_constraint_violation"] <= 1e-6, r["max_constraint_violation_by_kind"]
    assert r["warm_start"] == "steps"
    assert np.allclose(traj.velocity, [0.0, vy], atol=1e-6)
    # the Reference: one cycle; its root moves left at vy in the heading frame
    assert ref.loop and (ref.frame_count - 1) / ref.fps == pytest.approx(traj.period)
    v, period = gait_velocity(ref)
    assert period == pytest.approx(traj.period, abs=1 / 75)
    assert np.allclose(v, [0.0, vy], atol=0.02), v
    # the character faces forward: the mean yaw over the cycle is zero
    t = np.linspace(0, traj.period, 400, endpoint=False)
    assert abs(np.mean(traj.p(t)[:, 3])) < 2e-3
    # and it is periodic: one cycle later, the same pose moved by the displacement
    p0, p1 = traj.p(np.array([0.1]))[0], traj.p(np.array([0.1 + traj.period]))[0]
    assert np.allclose(p1[:2] - p0[:2], traj.displacement) and np.allclose(p1[2:], p0[2:])
    assert traj.displacement[1] == pytest.approx(vy * traj.period)


def test_small_backward_walk_from_the_reversed_clip(tmp_path):
    prob = quick(velocity=(-0.4, 0.0), half_period="clip", **{
        "warm_start.source": "clip", "warm_start.clip": str(WALK), "cost.tracking": 10.0})
    assert prob.clip_reversed() and prob.mirrored()
    ocp, sol, traj, ref = small_solve(prob, tmp_path)
    r = sol.report
    assert r["success"], r["status"]
    assert r["symmetry"] == "mirror" and r["max_constraint_violation"] <= 1e-6
    assert ocp.clip.speed < 0  # the tracked clip is the reversed walk
    assert traj.stride < 0 and np.allclose(traj.velocity, [-0.4, 0.0], atol=1e-6)
    v, _ = gait_velocity(ref)
    assert np.allclose(v, [-0.4, 0.0], atol=0.02), v


# ------------------------------------------------------------------------------ the library


@pytest.mark.slow
@pytest.mark.parametrize("name", ["forward_0.6", "forward_1.2", "forward_1.8", "backward_0.6", "left_0.4",
                                  "right_0.4"])
def test_library_gait(name, tmp_path):
    """problems/gait_lib_NAME.yaml end to end: success, constraint violation, a reference whose
    velocity (as the steering gait library measures it) is the commanded one, a Warp replay that
    stays near the optimised motion (minutes to tens of minutes each on 2 cores)"""
    from diffwalk.motion.reference import Reference
    from diffwalk.trajopt.runner import run_problem

    prob = load_problem(ROOT / "problems" / f"gait_lib_{name}.yaml")
    rep = run_problem(prob, tmp_path)["report"]
    assert rep["solve"]["success"], rep["solve"]["status"]
    assert rep["solve"]["max_constraint_violation"] <= 1e-6
    v, _ = gait_velocity(Reference.load(tmp_path / "reference.npz"))
    assert np.allclose(v, prob.travel_velocity(), atol=0.03), v
    assert rep["replay"]["max_body_drift_m"] <= 0.10
    assert math.isclose(rep["gait"]["half_period_s"] * 2, rep["gait"]["contact_timing"]["foot_switch_period_s"] * 2,
                        rel_tol=0.25)


# ------------------------------------------------------------------------------ the shipped library

SHIPPED = ROOT / "mocap" / "gaits"


@pytest.mark.parametrize("name", ["forward_0.6", "forward_1.2", "forward_1.8", "backward_0.6", "left_0.4",
                                  "right_0.4"])
def test_shipped_library_gait(name):
    """mocap/gaits/walker_NAME.npz: a looping walker Reference that moves at its problem's
    commanded velocity, solved to IPOPT's success, documented in mocap/gaits/README.md"""
    import json

    from diffwalk.motion.reference import Reference

    path = SHIPPED / f"walker_{name}.npz"
    ref = Reference.load(path)
    prob = load_problem(ROOT / "problems" / f"gait_lib_{name}.yaml")
    assert ref.loop and ref.character == "walker"
    v, period = gait_velocity(ref)
    assert np.allclose(v, prob.travel_velocity(), atol=0.03), (v, prob.travel_velocity())
    assert 0.9 <= period <= 1.6
    info = json.loads(ref.info) if isinstance(ref.info, str) else ref.info
    assert info["trajopt"]["success"] and info["trajopt"]["max_constraint_violation"] <= 1e-6
    assert info["trajopt"]["velocity_m_s"] == pytest.approx(list(prob.travel_velocity()))
    assert "/work/" not in str(ref.source) and path.name in (SHIPPED / "README.md").read_text()


def test_gait_library_problem_has_every_direction():
    """problems/steer_all_gait_library.yaml: the clip and the six library gaits, grouped by
    direction as the commanded reference blends them"""
    import torch

    from diffwalk.problems import load
    from diffwalk.tasks.library import build_library

    p = load(ROOT / "problems" / "steer_all_gait_library.yaml")
    art = load_character(p.character).with_strength(p.strength)
    _, info = build_library(p, art, hz=30.0, dtype=torch.float32, log=lambda s: None)
    got = {g["name"]: np.asarray(g["velocity_m_s"]) for g in info}
    assert set(got) == {"forward_clip", "forward_0.6", "forward_1.2", "forward_1.8", "backward_0.6", "left_0.4",
                        "right_0.4", "stand"}
    for name, v in got.items():
        if name in ("forward_clip", "stand"):
            continue
        d, s = name.split("_")
        want = {"forward": (1, 0), "backward": (-1, 0), "left": (0, 1), "right": (0, -1)}[d]
        assert np.allclose(v, float(s) * np.asarray(want), atol=0.03), (name, v)
