"""``diffwalk trajopt --quick``: a short solve of any shipped problem (coarser mesh, looser
tolerance, a wall-clock budget); the options only ever lower what the problem asks for."""

import argparse
from pathlib import Path

import pytest

from diffwalk.problems import load as load_any
from diffwalk.trajopt import cli as tcli
from diffwalk.trajopt.problem import GaitProblem

ROOT = Path(__file__).resolve().parents[1]


def parse(*argv):
    p = argparse.ArgumentParser()
    tcli.add_arguments(p)
    return p.parse_args(["x.yaml", *argv])


def test_quick_collocation_lowers_only():
    prob = GaitProblem()
    ch = tcli.collocation_changes(prob, parse("--quick"))
    assert ch["mesh.intervals"] == min(prob.mesh.intervals, tcli.QUICK_INTERVALS) < prob.mesh.intervals
    assert ch["solver.tol"] == max(prob.solver.tol, tcli.QUICK_TOL)
    assert ch["solver.max_seconds"] == tcli.QUICK_SECONDS < prob.solver.max_seconds
    # an explicit coarser mesh stays; a finer one is lowered to the quick mesh
    assert tcli.collocation_changes(prob, parse("--quick", "--intervals", "6"))["mesh.intervals"] == 6
    assert tcli.collocation_changes(prob, parse("--quick", "--intervals", "40"))["mesh.intervals"] == tcli.QUICK_INTERVALS
    assert tcli.collocation_changes(prob, parse()) == {}
    loose = prob.replace(**{"solver.tol": 1e-3, "solver.max_seconds": 60.0})
    ch = tcli.collocation_changes(loose, parse("--quick"))
    assert ch["solver.tol"] == 1e-3 and ch["solver.max_seconds"] == 60.0


def test_quick_shooting_budget():
    prob = load_any(ROOT / "problems" / "walk_cycle.yaml").replace(**{"solver.max_seconds": 900.0})
    q = tcli.shooting_changes(prob, parse("--quick"), "walk_cycle.yaml")
    assert q.solver.max_seconds == tcli.QUICK_SECONDS
    q = tcli.shooting_changes(prob, parse("--quick", "--max-seconds", "20"), "walk_cycle.yaml")
    assert q.solver.max_seconds == 20
    assert tcli.shooting_changes(prob, parse(), "walk_cycle.yaml") is prob


@pytest.mark.parametrize("name", ["gait_walk", "gait_lib_left_0.4"])
def test_quick_collocation_problem_is_valid(name):
    prob = load_any(ROOT / "problems" / f"{name}.yaml")
    q = tcli._checked(prob.replace(**tcli.collocation_changes(prob, parse("--quick"))), name)
    assert q.mesh.intervals == tcli.QUICK_INTERVALS and q.solver.max_seconds == tcli.QUICK_SECONDS


def test_one_wall_clock_budget_for_every_stage():
    """solver.max_seconds bounds the whole solve: each IPOPT call gets what is left of it"""
    import time
    from types import SimpleNamespace

    from diffwalk.trajopt.gait import GaitOCP

    prob = GaitProblem().replace(**{"solver.max_seconds": 50.0})
    ocp = SimpleNamespace(problem=prob, deadline=None)
    assert GaitOCP._wall_budget(ocp) == 50.0
    ocp.deadline = time.perf_counter() + 20.0
    assert 19.0 < GaitOCP._wall_budget(ocp) <= 20.0
    ocp.deadline = time.perf_counter() - 5.0  # spent: the next stage stops at once
    assert GaitOCP._wall_budget(ocp) == 1.0
