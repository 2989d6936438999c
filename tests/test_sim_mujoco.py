"""The simulator's dynamics against MuJoCo (PyPI) on the same characters exported to MJCF."""

import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.sim import mujoco_compare as mc

CHARACTERS = ["walker", "ybot", "humanoid3d"]


@pytest.fixture(scope="module", params=CHARACTERS)
def art(request):
    return load_character(request.param)


def test_mass_matrix_and_bias_forces_equal_mujoco(art):
    r = mc.compare_terms(art, states=20, seed=1)
    assert r["mass_matrix_rel_err"] <= 1e-6, r
    assert r["bias_rel_err"] <= 1e-6, r


def test_passive_trajectory_equals_mujoco_euler(art):
    # free fall with spinning, limbs swinging under gravity and joint damping, 1 s
    r = mc.compare_passive(art, seconds=1.0, h=1.0 / 600.0, seed=2)
    assert r["max_abs_err"] <= 1e-4, r


def test_driven_trajectory_converges_to_mujoco(art):
    # implicit drives (ours) and explicit position actuators (MuJoCo) at 1e-4 s
    r = mc.compare_drives(art, seconds=1.0, h=1e-4, seed=3)
    assert r["max_abs_err"] <= 1e-3, r


@pytest.mark.parametrize("scenario", ["standing", "falling"])
def test_contact_outcome_agrees_with_mujoco(art, scenario):
    r = mc.compare_contact(art, scenario, seconds=2.0)
    assert r["difference_m"] <= 0.05, r
    rest = art.body_pos[0][2]
    if scenario == "standing":
        assert r["root_height_ours"] > 0.9 * rest
    else:
        assert r["root_height_ours"] < 0.3 * rest


def test_comparison_detects_a_wrong_model(art):
    # the harness itself: a 5 % heavier thigh must show up in the mass matrix comparison
    import mujoco

    from diffwalk.character.mjcf import export_mjcf
    from diffwalk.sim.terms import dynamics_terms, passive_articulation

    mass = art.body_mass.copy()
    mass[int(np.argmax(mass[1:])) + 1] *= 1.05  # the heaviest part but the root
    wrong = art.replace(body_mass=mass, body_inertia=art.body_inertia * (mass / art.body_mass)[:, None, None])
    mm = mujoco.MjModel.from_xml_string(export_mjcf(passive_articulation(art), floor=False))
    md = mujoco.MjData(mm)
    q, qd = mc.random_state(art, np.random.default_rng(0))
    M, _ = dynamics_terms(wrong, q, qd)
    md.qpos[:] = mc.to_mujoco_qpos(q)
    md.qvel[:] = qd
    mujoco.mj_forward(mm, md)
    Mm = np.zeros((mm.nv, mm.nv))
    mujoco.mj_fullM(mm, md, Mm)
    assert np.abs(M - Mm).max() / np.abs(Mm).max() > 1e-3
