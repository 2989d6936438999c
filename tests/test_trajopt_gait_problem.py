"""Gait problem files (diffwalk.trajopt.problem): the schema, its errors, the CLI's exit status,
and the pieces of the collocation that need no solve (schemes, mirror map)."""

import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from diffwalk.trajopt.collocation import METHODS, Scheme
from diffwalk.trajopt.problem import GaitProblem, ProblemError, load_problem, problem_from_dict

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path, text, name="p.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_problem_loads():
    p = load_problem(ROOT / "problems" / "gait_walk.yaml")
    assert p.character == "walker" and p.speed == pytest.approx(1.2)
    assert p.mesh.method in METHODS and p.solver.hessian in ("exact", "limited-memory")
    assert p.warm_start.source == "clip" and p.clip_path().resolve() == (ROOT / "mocap" / "walk.bvh").resolve()


def test_shipped_standing_problem_loads():
    p = load_problem(ROOT / "problems" / "gait_walk_standing.yaml")
    base = load_problem(ROOT / "problems" / "gait_walk.yaml")
    assert p.warm_start.source == "standing" and p.clip_path().resolve() == base.clip_path().resolve()
    assert p.limits.swing_clearance > 0 and p.limits.stance_height is not None
    assert p.mesh == base.mesh and p.cost == base.cost and p.solver == base.solver


def test_defaults_and_replace(tmp_path):
    p = load_problem(write(tmp_path, "speed: 0.5\nhalf_period: 0.6\n"))
    assert p.speed == 0.5 and p.half_period == 0.6 and p.mesh == GaitProblem().mesh
    q = p.replace(**{"mesh.intervals": 7, "solver.hessian": "limited-memory"})
    assert q.mesh.intervals == 7 and q.solver.hessian == "limited-memory" and p.mesh.intervals != 7


@pytest.mark.parametrize("text, words", [
    ("speeed: 1.0\n", ["p.yaml", "unknown key 'speeed'", "speed"]),
    ("mesh: {intervalz: 3}\n", ["unknown key 'mesh.intervalz'", "intervals"]),
    ("solver: {hessian: bfgs}\n", ["solver.hessian", "exact", "limited-memory"]),
    ("speed: fast\n", ["speed must be a number", "'fast'"]),
    ("half_period: [0.8, 0.5]\n", ["half_period", "low < high"]),
    ("mesh: {method: euler}\n", ["mesh.method", "hermite_simpson"]),
    ("cost: {effort: -1}\n", ["cost.effort", ">= 0"]),
    ("cost: {tracking: 1.0}\n", ["tracking", "clip"]),
    ("warm_start: {source: clip}\n", ["warm_start.clip"]),
    ("limits: {root_height: [1.0]}\n", ["limits.root_height", "2 numbers"]),
    ("speed: [1\n", ["p.yaml", "line 2", "YAML"]),
    ("- 1\n- 2\n", ["must be a mapping"]),
    ("solver: {ipopt: 3}\n", ["solver.ipopt", "dict"]),
    ("limits: {swing_window: [0.7, 0.2]}\n", ["limits.swing_window", "tau0 < tau1"]),
    ("limits: {stance_window: [0.0, 1.5]}\n", ["limits.stance_window", "<= 1"]),
    ("limits: {swing_clearance: -0.01}\n", ["limits.swing_clearance", ">= 0"]),
    ("limits: {stance_height: high}\n", ["limits.stance_height", "a number or null"]),
])
def test_bad_files_name_file_and_key(tmp_path, text, words):
    with pytest.raises(ProblemError) as e:
        load_problem(write(tmp_path, text))
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_missing_file(tmp_path):
    with pytest.raises(ProblemError, match="no such problem file"):
        load_problem(tmp_path / "nope.yaml")


def test_cli_bad_input_exit_2_no_output(tmp_path):
    bad = write(tmp_path, "mesh: {intervals: 10, methd: radau}\n")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "diffwalk.cli", "trajopt", str(bad), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and "mesh.methd" in lines[0] and str(bad) in lines[0]
    assert not out.exists()
    missing = write(tmp_path, "warm_start: {source: clip, clip: nothere.bvh}\n", "m.yaml")
    r = subprocess.run([sys.executable, "-m", "diffwalk.cli", "trajopt", str(missing), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "nothere.bvh" in r.stderr and not out.exists()


# ------------------------------------------------------------------------------ schemes


@pytest.mark.parametrize("method", METHODS)
def test_scheme_quadrature_and_defects(method):
    """weights integrate polynomials; the defects of an exact solution of dx/dt = x vanish to
    the scheme's order; the interpolation passes through the points"""
    S = Scheme(method, 8, degree=3)
    assert S.weights.sum() == pytest.approx(1.0)
    t = S.tau[S.dyn]
    assert np.dot(S.weights, t ** 2) == pytest.approx(1 / 3, abs=5e-3)
    errs = []
    for N in (8, 16):
        S = Scheme(method, N, degree=3)
        X = np.exp(S.tau)[None, :]
        F = np.exp(S.tau[S.dyn])[None, :]
        d = np.array(S.defects(ca.DM(X), ca.DM(F), 1.0 / N)).ravel()
        errs.append(np.abs(d).max())
    order = np.log2(errs[0] / errs[1])
    # local defect orders: trapezoidal 3, Hermite-Simpson 5 (x1 - x0) / 4 (midpoint), Radau(3) 4+
    assert order > {"trapezoidal": 2.8, "hermite_simpson": 3.8, "radau": 3.8}[method], (method, errs)
    x = S.interpolate(np.exp(S.tau)[None, :], np.exp(S.tau[S.dyn])[None, :] if S.ndyn == S.points else None, S.tau)
    assert np.allclose(x.ravel(), np.exp(S.tau), atol=1e-4)  # exact where the defects vanish


def test_mirror_map_of_the_walker():
    from diffwalk.character import load_character
    from diffwalk.trajopt.mirror import mirror_maps

    art = load_character("walker")
    m = mirror_maps(art)
    rng = np.random.default_rng(0)
    p = rng.normal(size=art.dof_count)
    assert np.allclose(m.p(m.p(p)), p) and np.allclose(m.v(m.v(p)), p)
    assert np.allclose(m.matrix_p() @ p, m.p(p))
    names = art.dof_names
    d = names.index("thigh_l:y")
    assert names[m.perm[d]] == "thigh_r:y" and m.sign_p[d] == 1  # flexion keeps its sign
    # abduction (the thigh's second axis, x or z) maps to the other thigh's, sign from the axes
    d2 = d + 1
    assert names[m.perm[d2]].startswith("thigh_r:")
    S = np.diag([1.0, -1.0, 1.0])
    assert m.sign_p[d2] == pytest.approx(np.dot(-S @ art.dof_axis[d2], art.dof_axis[m.perm[d2]]))


def test_extra_ipopt_options_reach_the_solver():
    prob = load_problem(Path(__file__).resolve().parents[1] / "problems" / "gait_walk.yaml")
    assert prob.solver.ipopt == {}
    prob = prob.replace(**{"solver.ipopt": {"perturb_dec_fact": 0.5}})
    from diffwalk.trajopt.gait import GaitOCP

    ocp = GaitOCP.__new__(GaitOCP)  # solver_options reads only these
    ocp.problem, ocp.extra_ipopt, ocp._jac_fn, ocp._hess_fn = prob, {"tol": 1e-3}, None, None
    o = ocp.solver_options("exact")
    assert o["ipopt.perturb_dec_fact"] == 0.5 and o["ipopt.tol"] == 1e-3
