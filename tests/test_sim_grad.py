"""Gradient regression: the simulator's tape gradients against central finite differences
(float64), golden gradients, and a negative test proving the harness catches a wrong gradient."""

import os
from pathlib import Path

import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.sim import Model
from diffwalk.sim import gradcheck as gc
from diffwalk.sim.rollout import PHYSICS_HZ

GOLDEN = Path(__file__).parent / "golden_data" / "walker_stepping_h8_grads.npz"
GOLDEN_RTOL = 1e-6
"""golden gradients are float64 on the CPU; 1e-6 relative allows other compilers and CPUs"""


@pytest.fixture(scope="module")
def results():
    return gc.default_cases(horizons=(1, 8, 32, 60), directions=4, seed=0)


def test_every_case_passes(results):
    failed = [r for r in results if not r.passed]
    assert not failed, failed


@pytest.mark.parametrize("horizon", [1, 8, 32, 60])
def test_cosine_and_nan_at_every_horizon_with_contact(results, horizon):
    rows = [r for r in results if r.horizon == horizon]
    assert {r.name.split("/")[0] for r in rows} == {"walker_standing", "walker_stepping"}
    assert {r.name.split("/")[-1] for r in rows} == set(gc.GROUPS)
    for r in rows:
        assert r.cosine >= 0.999, r
        assert r.nan_count == 0, r
        assert r.grad_norm > 0, r


def test_full_jacobian_of_one_substep(results):
    (r,) = [r for r in results if r.horizon == 0]
    assert r.cosine >= 0.999999 and r.max_rel_err <= 1e-5, r


def _stepping_problem(horizon=8, seed=0):
    art = load_character("walker")
    model = Model(art, dtype="float64", requires_grad=True)
    rng = np.random.default_rng(seed)
    q = art.rest_q()
    q[2] -= 0.001
    tg = gc.stepping_targets(art, horizon, 1.0 / PHYSICS_HZ)
    return gc.Problem(model, horizon, tg, q, np.zeros(art.dof_count), 3, rng)


def test_golden_gradients():
    grads, nan = _stepping_problem().gradients()
    assert nan == 0
    if os.environ.get("DIFFWALK_UPDATE_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        np.savez(GOLDEN, **grads)
    golden = np.load(GOLDEN)
    for g in gc.GROUPS:
        scale = np.abs(golden[g]).max()
        np.testing.assert_allclose(grads[g], golden[g], rtol=GOLDEN_RTOL, atol=GOLDEN_RTOL * scale, err_msg=g)


class _WrongGradient(gc.Problem):
    """returns tape gradients with one entry per group off by 1 %"""

    def gradients(self):
        grads, nan = super().gradients()
        for g in grads:
            flat = grads[g].reshape(len(grads[g]), -1)
            k = int(np.argmax(np.abs(flat[0])))
            flat[:, k] *= 1.01
        return grads, nan


def test_harness_catches_a_wrong_gradient():
    p = _stepping_problem()
    p.__class__ = _WrongGradient
    results = gc.run_case(p, "wrong", directions=4, tolerance=1e-3)
    assert not any(r.passed for r in results), results


def test_stress_random_rollouts_have_no_nan():
    r = gc.stress(rollouts=64, steps=60, batch=64, seed=1)
    assert r.nan_count == 0 and r.passed, r
    assert r.grad_norm > 0


@pytest.mark.slow
def test_stress_1000_random_rollouts():
    r = gc.stress(rollouts=1000, steps=60, batch=250, seed=2)
    assert r.nan_count == 0 and r.passed, r


def test_gradcheck_cli_json(capsys):
    import json

    from diffwalk.cli import main

    rc = main(["gradcheck", "--format", "json", "--horizons", "1", "--directions", "2", "--stress-rollouts", "4"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["passed"] is True
    for c in out["cases"]:
        assert set(c) >= {"name", "horizon", "cosine", "max_rel_err", "grad_norm", "nan_count"}
    assert out["device"] == "cpu"


def test_gradcheck_cli_unknown_device(capsys):
    from diffwalk.cli import main

    rc = main(["gradcheck", "--device", "cuda:97", "--horizons", "1", "--stress-rollouts", "0"])
    assert rc == 2
    assert "cuda:97" in capsys.readouterr().err


def _taped_grads(sim, ro, tape_cls):
    """gradients of the final root heights w.r.t. the initial state, the targets and the masses"""
    import warp as wp

    tape = tape_cls()
    with tape:
        ro.run()
    seed = np.zeros((ro.world_count, sim.model.coord_count))
    seed[:, 2] = 1.0
    tape.backward(grads={ro.final.q: wp.array(seed, dtype=wp.float64)})
    out = [ro.final.q.numpy().copy(), ro.initial.q.grad.numpy().copy(), ro.initial.qd.grad.numpy().copy(),
           np.stack([c.target.grad.numpy() for c in ro.controls]), sim.model.body_mass.grad.numpy().copy()]
    tape.zero()
    return out


@pytest.mark.parametrize("layout", ["world_major", "world_minor"])
def test_replayed_steps_give_the_same_gradients(layout):
    """a taped substep records its launches once per Scratch: running a Rollout again (on a
    new tape, after tape.zero) replays them, with bit-identical gradients, and tape.zero
    leaves no gradient behind (the scratch sets' gradients are one array each)"""
    import warp as wp

    from diffwalk.sim import Simulator, Tape
    from diffwalk.sim.rollout import Rollout

    art = load_character("walker")
    model = Model(art, dtype="float64", requires_grad=True, layout=layout)
    sim = Simulator(model)
    ro = Rollout(sim, 2, 3, 8, 1.0 / PHYSICS_HZ)
    ro.set_targets(np.tile(gc.stepping_targets(art, 3, 1.0 / PHYSICS_HZ)[:, None], (1, 2, 1)))
    first = _taped_grads(sim, ro, Tape)
    records = [sc._taped for sc in ro.scratch]
    again = _taped_grads(sim, ro, wp.Tape)
    assert all(sc._taped is r for sc, r in zip(ro.scratch, records))  # replayed, not recorded again
    fresh = Rollout(sim, 2, 3, 8, 1.0 / PHYSICS_HZ)
    fresh.set_targets(np.tile(gc.stepping_targets(art, 3, 1.0 / PHYSICS_HZ)[:, None], (1, 2, 1)))
    other = _taped_grads(sim, fresh, Tape)
    for a, b, c in zip(first, again, other):
        assert np.abs(a).sum() > 0
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    assert not np.any(ro.scratch[0].buffer.grad.numpy()) and not np.any(ro.scratch[0].c_ww.grad.numpy())
    assert not np.any(ro.initial.q.grad.numpy()) and not np.any(model.body_mass.grad.numpy())
    # a Scratch stepped with other States records again
    ro.scratch[0], ro.scratch[8] = ro.scratch[8], ro.scratch[0]
    swapped = _taped_grads(sim, ro, Tape)
    assert ro.scratch[0]._taped is not records[8]
    for a, b in zip(first, swapped):
        np.testing.assert_array_equal(a, b)


def test_scratch_arrays_are_views_of_one_buffer():
    from diffwalk.sim import Scratch

    model = Model(load_character("walker"), dtype="float32", layout="world_minor")
    sc = Scratch(model, 5, True)
    lo, hi = sc.buffer.ptr, sc.buffer.ptr + sc.buffer.capacity
    glo = sc.buffer.grad.ptr
    for name in ("x_pos", "c_ww", "cp_force", "hoff", "dqd"):
        a = getattr(sc, name)
        assert lo <= a.ptr and a.ptr + a.capacity <= hi and a.ptr % 64 == lo % 64
        assert a.grad.ptr - glo == a.ptr - lo
        assert a.shape[-1] == 5  # world_minor: (items, worlds)
    assert sc.cp_force.shape == (model.contact_point_count, 5)
    assert sc.contact_forces().shape == (5, model.contact_point_count, 3)
