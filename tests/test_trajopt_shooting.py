"""Shooting and multiple shooting through the Warp simulator (diffwalk.trajopt.shooting): the
schema and its errors, gradients against central finite differences at the shipped problems'
horizons (float64), the constraint Jacobian, every algorithm, the replay, the CLI's run
directory."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from diffwalk.trajopt.problem import ProblemError, load_problem
from diffwalk.trajopt.shooting.problem import ALGORITHMS, ShootingProblem, shooting_problem_from_dict
from diffwalk.trajopt.shooting.setup import make_setup
from diffwalk.trajopt.shooting.transcription import Transcription

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["walk_cycle", "walk_cycle4", "jump_height", "jump_distance", "stand_up", "reach_floor"]


def write(tmp_path, text, name="p.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def small(**kw):
    """a short standing problem: 12 physics steps of the walker in 2 segments"""
    d = {"method": "multiple_shooting", "character": "walker", "strength": "human", "horizon": {"seconds": 0.16},
         "segments": 2, "start": {"source": "standing", "free": False},
         "objective": {"final_pose": 1.0, "effort": 0.01, "smooth": 0.01},
         "constraints": [{"quantity": "com_height", "at": "end", "min": 0.5}],
         "solver": {"max_seconds": 30, "window": 0}}
    d.update(kw)
    return shooting_problem_from_dict(d, "<small>")


def test_shipped_problems_load():
    for name in SHIPPED:
        p = load_problem(ROOT / "problems" / f"{name}.yaml")
        assert isinstance(p, ShootingProblem), name
        assert p.method in ("shooting", "multiple_shooting") and p.solver.algorithm in ALGORITHMS
    assert type(load_problem(ROOT / "problems" / "gait_walk.yaml")).__name__ == "GaitProblem"
    clip = load_problem(ROOT / "problems" / "gait_walk_clip.yaml")  # the collocation side of --compare
    assert type(clip).__name__ == "GaitProblem" and clip.half_period == "clip" and clip.cost.tracking == 10.0


@pytest.mark.parametrize("text, words", [
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nsegmnts: 3\n", ["unknown key 'segmnts'"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nsegments: 3\n", ["segments", "multiple_shooting"]),
    ("method: multiple_shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nsolver: {algorithm: bfgs}\n",
     ["solver.algorithm", "alm", "slsqp"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {jump: 1}\n",
     ["objective.jump", "com_apex"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {reach: {wieght: 1}}\n",
     ["objective.reach.wieght", "point"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {track: 1}\n",
     ["objective.track", "reference clip"]),
    ("method: shooting\nhorizon: {cycles: 1}\nstart: {source: standing}\n", ["horizon.cycles", "reference"]),
    ("method: shooting\nhorizon: {seconds: 1, cycles: 1}\nstart: {source: standing}\n", ["exactly one"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: sitting}\n", ["start.source", "lying_back"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {effort: 1}\nconstraints: [{quantity: height}]\n",
     ["constraints[0].quantity", "com_height"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {effort: 1}\nconstraints: [{quantity: com_height}]\n",
     ["constraints[0]", "min or max"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {effort: 1}\nsim: {frcition: 1}\n", ["sim.frcition"]),
    ("method: shootin\n", ["method must be one of", "multiple_shooting"]),
    ("method: shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nobjective: {reward: {name: nope}}\n",
     ["objective.reward.name", "deepmimic"]),
])
def test_bad_problem_files_name_the_key(tmp_path, text, words):
    with pytest.raises(ProblemError) as e:
        load_problem(write(tmp_path, text))
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_unknown_body_is_a_problem_error():
    p = small(objective={"reach": {"body": "tail", "point": [0, 0, 0]}})
    with pytest.raises(ProblemError, match="no body 'tail'"):
        Transcription(p, make_setup(p))


def test_cli_bad_problem_exits_2(tmp_path):
    bad = write(tmp_path, "method: multiple_shooting\nhorizon: {seconds: 1}\nstart: {source: standing}\nsegments: 0\n")
    r = subprocess.run([sys.executable, "-m", "diffwalk", "trajopt", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "segments" in lines[0]
    assert not (tmp_path / "o").exists()
    good = ROOT / "problems" / "jump_height.yaml"
    r = subprocess.run([sys.executable, "-m", "diffwalk", "trajopt", str(good), "--hessian", "exact"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "collocation" in r.stderr


def _fd_check(tr, z, rng, combine, h=1e-6, directions=2):
    r = tr.evaluate(z, combine)
    g = r["grad"]
    worst = 0.0
    for _ in range(directions):
        v = rng.standard_normal(tr.n)
        v /= np.linalg.norm(v)
        fp = tr.evaluate(z + h * v, combine)["value"]
        fm = tr.evaluate(z - h * v, combine)["value"]
        fd = (fp - fm) / (2 * h)
        worst = max(worst, abs(fd - g @ v) / max(1e-8, abs(fd), abs(g @ v)))
    return worst


@pytest.mark.parametrize("name", SHIPPED)
def test_gradient_against_finite_differences_at_shipped_horizons(name):
    """the gradient of the objective plus the squared defects and constraint violations (what
    the solvers minimise) against central differences, float64, at each shipped problem's own
    horizon and segments, at the initial guess moved by a random step"""
    prob = load_problem(ROOT / "problems" / f"{name}.yaml")
    prob = prob.replace(**{"solver.window": 0, "solver.segment_starts": "reference"}) \
        if prob.reference.clip else prob.replace(**{"solver.window": 0})
    tr = Transcription(prob, make_setup(prob))
    rng = np.random.default_rng(1)
    z = tr.initial_guess() + 0.01 * rng.standard_normal(tr.n)
    z = np.clip(z, tr.lower, tr.upper)

    def combine(out, eq):
        return out["f"] + 10.0 * (eq ** 2).sum() + 10.0 * (torch.relu(out["ineq"]) ** 2).sum()

    assert tr.model.dtype_name == "float64"
    err = _fd_check(tr, z, rng, combine)
    assert err < 1e-5, (name, tr.N, tr.S, err)


def test_constraint_jacobian_against_finite_differences():
    prob = small(periodic=False)
    tr = Transcription(prob, make_setup(prob))
    rng = np.random.default_rng(2)
    z = tr.initial_guess() + 0.01 * rng.standard_normal(tr.n)
    eq, J, ineq, Ji = tr.jacobian(z)
    assert J.shape == (tr.n_eq, tr.n) and Ji.shape == (tr.n_in, tr.n) and tr.n_eq == tr.nx
    h = 1e-6
    for _ in range(2):
        v = rng.standard_normal(tr.n)
        v /= np.linalg.norm(v)
        a, b = tr.evaluate(z + h * v), tr.evaluate(z - h * v)
        np.testing.assert_allclose((a["eq"] - b["eq"]) / (2 * h), J @ v, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose((a["ineq"] - b["ineq"]) / (2 * h), Ji @ v, rtol=1e-5, atol=1e-7)


def test_propagation_closes_the_defects_and_equals_single_shooting():
    # raw targets: with the lead, a segment's first knot differences against its own start
    prob = small(solver={"window": 0, "segment_starts": "reference"}, controls={"lead": False})
    tr = Transcription(prob, make_setup(prob))
    z = tr.initial_guess()
    z[0] += 0.3  # some defect
    assert np.abs(tr.evaluate(z)["eq"]).max() > 1e-3
    zp = tr.propagate(z)
    assert np.abs(tr.evaluate(zp)["eq"]).max() < 1e-12
    single = prob.replace(method="shooting", segments=1)
    ts = Transcription(single, make_setup(single))
    a = tr.evaluate(zp)["out"]["motion"].q
    b = ts.evaluate(zp[:ts.n])["out"]["motion"].q
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-12)


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_every_algorithm_improves_a_small_problem(algo):
    from diffwalk.trajopt.shooting.solvers import solve

    prob = small(solver={"algorithm": algo, "max_iter": 8 if algo in ("mma", "slsqp", "auglag") else 40,
                         "max_seconds": 60, "window": 0, "inner_iter": 20, "outer_iter": 2})
    tr = Transcription(prob, make_setup(prob))
    f0 = tr.evaluate(tr.initial_guess())["f"]
    res = solve(tr, prob.solver)
    assert np.isfinite(res["objective"]) and res["evaluations"] >= 1
    assert res["objective"] <= f0 + 1e-12
    assert np.all(res["x"] >= tr.lower - 1e-9) and np.all(res["x"] <= tr.upper + 1e-9)


def test_run_directory_and_replay(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "diffwalk", "trajopt", str(ROOT / "problems" / "walk_cycle.yaml"),
                        "--out", str(out), "--max-seconds", "8"], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    for f in ("controls.npz", "motion.bvh", "reference.npz", "convergence.png", "tracking.png", "report.json"):
        assert (out / f).exists() and f in rep["files"], f
    # the open-loop replay (Simulator.simulate) reproduces the optimised motion (torch bridge)
    assert rep["replay"]["drift_max_m"] < 1e-6
    assert rep["solve"]["evaluations"] > 0 and rep["horizon_steps"] == 94 and rep["segments"] == 8
    assert "posture_error_m" in rep["replay"] and "root_path_error_m" in rep["replay"]
    # the replay is a reference diffwalk imitate accepts
    from diffwalk.character import load_character
    from diffwalk.learn.reference import load_reference

    ref, how = load_reference(out / "reference.npz", load_character("walker"))
    assert how == "file" and ref.frame_count == 95 and ref.fps == pytest.approx(75.0)
    assert "posture error" in r.stdout and "largest defect" in r.stdout
