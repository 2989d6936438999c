"""Gait collocation (diffwalk.trajopt.gait) on small problems, and the Warp replay.

- the hand-assembled constraint Jacobian and Lagrangian Hessian equal CasADi's own AD of the
  same NLP (the solver is given ours: a wrong entry would go unnoticed otherwise);
- the dynamics residual is left/right symmetric (what the half-cycle mirroring relies on);
- a small problem (the walker standing still, periodic, 3 Hermite-Simpson intervals) reaches IPOPT
  success with every constraint within 1e-6 in physical units;
- its torques, replayed in the Warp simulator from its start state (drive targets that
  reproduce the torques), stay within 5 cm of the optimised body positions over a cycle; a
  deliberately wrong replay (torques off by 30%) does not: the check has teeth;
- the outputs: the Reference round-trips through save/load in imitate's loop convention.

The full walking problem (problems/gait_walk.yaml) is in the slow test at the end.
"""

import dataclasses
import functools
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.trajopt.gait import GaitOCP
from diffwalk.trajopt.gaitmodel import GaitModel
from diffwalk.trajopt.mirror import mirror_maps
from diffwalk.trajopt.problem import GaitProblem, load_problem
from diffwalk.trajopt.runner import initial_guess
from diffwalk.trajopt.trajectory import GaitTrajectory

ROOT = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def walker_model():
    art = load_character("walker")
    return art, GaitModel(art), mirror_maps(art)


def stand_problem(**changes):
    p = GaitProblem(source="test-stand", speed=0.0, half_period=0.3)
    kw = {"mesh.intervals": 3, "mesh.method": "hermite_simpson", "solver.max_iter": 300, "cost.smoothness": 0.01}
    kw.update(changes)
    return p.replace(**kw)


@pytest.mark.parametrize("method", ["trapezoidal", "hermite_simpson", "radau"])
def test_custom_derivatives_match_casadi(method):
    art, md, mm = walker_model()
    prob = stand_problem(**{"mesh.method": method, "mesh.intervals": 2, "mesh.degree": 2,
                            "half_period": (0.3, 0.5), "speed": 0.5})
    ocp = GaitOCP(prob, md, mm)
    x0, _ = initial_guess(ocp, prob, None, 0.0)
    rng = np.random.default_rng(1)
    z0 = ocp.to_z(x0) + 0.01 * rng.normal(size=ocp.nz)
    z, g, f = ocp.nlp["x"], ocp.nlp["g"], ocp.nlp["f"]
    J_ad = np.array(ca.Function("J", [z], [ca.jacobian(g, z)])(z0))
    g1, J1 = ocp._jac_fn(z0, [])
    assert np.abs(np.array(J1) - J_ad).max() <= 1e-9 * max(1.0, np.abs(J_ad).max())
    lam = rng.normal(size=ocp.ng)
    H_ad = np.array(ca.Function("H", [z], [ca.triu(ca.hessian(0.7 * f + ca.dot(ca.MX(lam), g), z)[0])])(z0))
    H1 = np.array(ocp._hess_fn(z0, [], 0.7, lam))
    assert np.abs(H1 - H_ad).max() <= 1e-9 * max(1.0, np.abs(H_ad).max())
    # a deliberately wrong Jacobian is caught by the same comparison
    assert np.abs(np.array(J1) * 1.001 - J_ad).max() > 1e-9 * np.abs(J_ad).max()


def test_dynamics_mirror_symmetric():
    art, md, mm = walker_model()
    rng = np.random.default_rng(0)
    for _ in range(3):
        p = rng.normal(size=md.nv) * 0.2
        p[2] = 0.975
        v, a, u = rng.normal(size=md.nv), rng.normal(size=md.nv), 20 * rng.normal(size=md.nh)
        r = np.array(md.dynamics(p, v, a, u)).ravel()
        rm = np.array(md.dynamics(mm.p(p), mm.v(v), mm.v(a), mm.u(u))).ravel()
        assert np.abs(mm.v(r) - rm).max() <= 1e-9 * np.abs(r).max()


@functools.lru_cache(maxsize=1)
def stand_solution():
    art, md, mm = walker_model()
    prob = stand_problem()
    ocp = GaitOCP(prob, md, mm)
    x0, _ = initial_guess(ocp, prob, None, 0.0)
    sol = ocp.solve(x0)
    return ocp, sol


def test_small_solve_succeeds():
    ocp, sol = stand_solution()
    r = sol.report
    assert r["success"], r["status"]
    assert r["max_constraint_violation"] <= 1e-6, r["max_constraint_violation_by_kind"]
    assert r["max_bound_violation"] <= 1e-6
    assert 0 < r["function_evaluation_share"] <= 1
    # it stands: the soles carry the weight, nothing moves
    traj = GaitTrajectory(sol, ocp.model, ocp.mirror)
    f = traj.foot_forces(np.linspace(0, traj.period, 7))
    assert np.allclose(f[..., 2].sum(1), ocp.model.total_mass * 9.81, rtol=0.02)
    assert np.abs(sol.V).max() < 0.05


def test_replay_within_5cm_and_the_check_has_teeth():
    from diffwalk.trajopt.replay import replay

    ocp, sol = stand_solution()
    traj = GaitTrajectory(sol, ocp.model, ocp.mirror)
    good = replay(traj, cycles=1, control="drive")["report"]
    assert good["within_5cm"] and good["max_body_drift_m"] < 0.05, good
    # wrong torques (30% short): the character sags away from the optimised poses
    bad_sol = dataclasses.replace(sol, U=0.7 * sol.U)
    bad = replay(GaitTrajectory(bad_sol, ocp.model, ocp.mirror), cycles=1, control="torque")["report"]
    assert bad["max_body_drift_m"] > 3 * good["max_body_drift_m"], (good, bad)


def test_reference_loads_in_imitate_convention(tmp_path):
    from diffwalk.motion.reference import Reference
    from diffwalk.trajopt.outputs import gait_reference

    ocp, sol = stand_solution()
    traj = GaitTrajectory(sol, ocp.model, ocp.mirror)
    ref = gait_reference(traj, source="test", info={"status": sol.report["status"]})
    path = ref.save(tmp_path / "reference.npz")
    back = Reference.load(path)
    assert back.character == "walker" and back.loop and back.frame_count == ref.frame_count
    # one cycle: the last frame is the first of the next cycle (period (T - 1) / fps)
    assert (back.frame_count - 1) / back.fps == pytest.approx(traj.period)
    assert np.allclose(back.q[-1, 7:], back.q[0, 7:], atol=1e-9)
    assert back.info["status"] == sol.report["status"]
    # diffwalk imitate's playback takes it (a blended loop at the physics rate)
    from diffwalk.learn.playback import make_playback

    pb = make_playback(back, ocp.model.articulation)
    assert pb.frames == round(traj.period * 75.0) and pb.period == pytest.approx(traj.period, abs=1 / 75)


@pytest.mark.slow
def test_full_walk_problem(tmp_path):
    """problems/gait_walk.yaml end to end: success, violation, foot-switch period within 10% of
    the clip's, replay drift within 5 cm over one cycle (minutes on 2 cores)"""
    from diffwalk.trajopt.runner import run_problem

    prob = load_problem(ROOT / "problems" / "gait_walk.yaml")
    res = run_problem(prob, tmp_path)
    rep = res["report"]
    assert rep["solve"]["success"], rep["solve"]["status"]
    assert rep["solve"]["max_constraint_violation"] <= 1e-6
    assert abs(rep["gait"]["foot_switch_period_vs_clip"]) <= 0.10
    assert rep["replay"]["max_body_drift_m"] <= 0.05
    for f in rep["files"]:
        assert (tmp_path / f).exists()


@pytest.mark.slow
def test_walk_from_standing(tmp_path):
    """problems/gait_walk_standing.yaml end to end: success, violation, one touchdown per foot
    and cycle (no extra taps) with a foot-switch period within 10% of the clip's, and a replay
    that stays near the optimised motion (measured 5.7 cm; bound 8 cm) (minutes on 2 cores)"""
    from diffwalk.trajopt.runner import run_problem

    prob = load_problem(ROOT / "problems" / "gait_walk_standing.yaml")
    rep = run_problem(prob, tmp_path)["report"]
    assert rep["solve"]["success"] and rep["solve"]["warm_start"] == "standing", rep["solve"]["status"]
    assert rep["solve"]["max_constraint_violation"] <= 1e-6
    ct = rep["gait"]["contact_timing"]
    assert ct["raw_contact_changes"] == 4 and all(len(v) == 1 for v in ct["touchdowns_s"].values()), ct
    assert abs(rep["gait"]["foot_switch_period_vs_clip"]) <= 0.10
    assert rep["replay"]["max_body_drift_m"] <= 0.08


@pytest.mark.parametrize("start", ["left_touchdown", "right_touchdown"])
def test_contact_timing_constraints(start):
    """limits.swing_clearance / stance_height: one row per swing-foot sole point and dynamics
    point inside swing_window, one per stance-foot sole point and dynamics point inside
    stance_window; their values are the sole heights that the model's contact kinematics give;
    the swing foot is the one that does not lead the half cycle; the standing guess unloads it
    inside the swing window."""
    art, md, mm = walker_model()
    prob = GaitProblem(source="test-timing", speed=1.0, half_period=0.5).replace(**{
        "mesh.intervals": 4, "limits.swing_clearance": 0.03, "limits.swing_window": (0.2, 0.6),
        "limits.stance_height": 0.01, "limits.stance_window": (0.0, 0.8), "warm_start.start": start})
    ocp = GaitOCP(prob, md, mm)
    S = ocp.scheme
    left = md.contact_feet.index("foot_l")
    assert ocp.leading_foot() == (left if start == "left_touchdown" else 1 - left)
    swing_pts = np.nonzero(md.contact_foot == ocp.swing_foot())[0]
    stance_pts = np.nonzero(md.contact_foot == ocp.leading_foot())[0]
    in_swing = [i for i in S.dyn if 0.2 <= S.tau[i] <= 0.6]
    in_stance = [i for i in S.dyn if 0.0 <= S.tau[i] <= 0.8]
    sw, st = ocp.g_names == "swing", ocp.g_names == "stance"
    assert sw.sum() == len(swing_pts) * len(in_swing) and st.sum() == len(stance_pts) * len(in_stance)
    assert np.allclose(ocp.lbg[sw] * ocp.g_scale[sw], 0.03) and np.all(np.isinf(ocp.ubg[sw]))
    assert np.allclose(ocp.ubg[st] * ocp.g_scale[st], 0.01) and np.all(np.isinf(ocp.lbg[st]))
    # values at a guess: the sole heights
    x0, how = initial_guess(ocp, prob, None, 0.0)
    assert how == "standing"
    rng = np.random.default_rng(1)
    T, P, V, A, U, F = ocp.unpack(x0)
    P = P + rng.normal(scale=0.05, size=P.shape) * (np.arange(md.nv) >= 6)[:, None]
    x = ocp.pack(T, P, V, A, U, F)
    g = np.array(ocp.g_fn(ocp.to_z(x))).ravel() * ocp.g_scale
    P = ocp.unpack(ocp.to_x(ocp.to_z(x)))[1]
    r = md.dyn.cp_radius[md.contact_index]

    def heights(i):
        return np.array(md.contact_points(P[:, i], np.zeros(md.nv))[0])[:, 2] - r

    want_sw = np.concatenate([heights(i)[swing_pts] for i in in_swing])
    want_st = np.concatenate([heights(i)[stance_pts] for i in in_stance])
    assert np.allclose(g[sw], want_sw, atol=1e-9) and np.allclose(g[st], want_st, atol=1e-9)
    assert np.ptp(want_sw) > 1e-3  # the perturbation moved the feet: the comparison is not vacuous
    # the guess loads the swing foot only outside its window
    from diffwalk.trajopt.warmstart import Guesser

    stance = Guesser(ocp).walking_stance(S.tau)
    win = (S.tau >= 0.2) & (S.tau <= 0.6)
    assert stance[ocp.leading_foot()].all() and not stance[ocp.swing_foot()][win].any()
    assert stance[ocp.swing_foot()][~win].all()
