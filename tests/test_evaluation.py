"""diffwalk.evaluation: the metrics of the whole motion on constructed trajectories, pushes as
generalized forces, the randomised training worlds, the MuJoCo drives, validation vs test, and
``diffwalk evaluate`` on a tiny run."""

import json

import numpy as np
import pytest
import torch

from diffwalk.character import load_character
from diffwalk.cli import main
from diffwalk.envs.imitation import ImitationEnv
from diffwalk.envs.perturb import push_generalized_force
from diffwalk.evaluation.metrics import motion_metrics, reference_scale
from diffwalk.evaluation.robustness import model_tests, spread_starts
from diffwalk.evaluation.rollout import Rollout
from diffwalk.learn.config import EvalConfig, RandomizeConfig
from diffwalk.learn.playback import make_playback

CLIP = "mocap/walk.bvh"


@pytest.fixture(scope="module")
def walker():
    return load_character("walker").with_strength("human")


@pytest.fixture(scope="module")
def env(walker):
    from diffwalk.learn.reference import load_reference

    ref, _ = load_reference(CLIP, walker)
    e = ImitationEnv(walker, make_playback(ref, walker), worlds=2, seed=0, sim_threads=1)
    yield e
    e.close()


def _reference_rollout(env, steps=150, start=(0, 30)):
    k = np.stack([np.asarray(start) + i for i in range(steps + 1)])  # (n + 1, W)
    q = np.stack([env.playback.at(torch.as_tensor(k[i]))["q"].double().numpy() for i in range(steps + 1)])
    return Rollout(q=q, k=k, fall_step=np.full(len(start), -1), effort=None, frame_skip=env.cfg.frame_skip,
                   hz=env.cfg.physics_hz)


def test_metrics_of_the_reference_itself_are_zero(env):
    m = motion_metrics(_reference_rollout(env), env)
    for key in ("pose_error_m", "pose_error_com_m", "joint_angle_error_deg", "root_error_mean_m",
                "heading_error_mean_deg", "along_path_mean_m", "sideways_mean_m"):
        assert np.all(np.abs(m[key]) < 1e-4), (key, m[key])
    # against the unblended clip the blended loop differs, a little
    assert np.all(m["pose_error_raw_m"] < 0.05)


def test_a_shifted_and_turned_root_shows_in_the_path_metrics(env):
    ro = _reference_rollout(env)
    fwd = env.playback.displacement.double().numpy()[:2]
    fwd = fwd / np.linalg.norm(fwd)
    left = np.array([-fwd[1], fwd[0]])
    ro.q[:, :, :2] += 0.1 * left + 0.05 * fwd  # 10 cm to the left, 5 cm ahead
    m = motion_metrics(ro, env)
    np.testing.assert_allclose(m["sideways_mean_m"], 0.1, atol=1e-4)
    np.testing.assert_allclose(m["sideways_final_m"], 0.1, atol=1e-4)
    np.testing.assert_allclose(m["along_path_final_m"], 0.05, atol=1e-4)
    np.testing.assert_allclose(m["root_error_mean_m"], np.hypot(0.1, 0.05), atol=1e-4)
    assert np.all(m["pose_error_m"] < 1e-4)  # root-relative: a shift does not change it
    # turn every pose by 10 degrees about the vertical through the root
    ro2 = _reference_rollout(env)
    rz = np.array([0.0, 0.0, np.sin(np.radians(5)), np.cos(np.radians(5))])
    from diffwalk.motion.rotations import quat_mul

    ro2.q[:, :, 3:7] = quat_mul(np.broadcast_to(rz, ro2.q[:, :, 3:7].shape), ro2.q[:, :, 3:7])
    m2 = motion_metrics(ro2, env)
    np.testing.assert_allclose(m2["heading_error_mean_deg"], 10.0, atol=1e-3)
    assert np.all(m2["pose_error_m"] > 0.01)


def test_reference_scale(env):
    r = reference_scale(env.playback, env.art)
    assert 0 < r["reference_one_step_lag_m"] < 0.02 < r["reference_frozen_start_m"]


def test_a_push_changes_the_momentum_by_its_impulse(walker):
    # no gravity, no contact: a force F on the pelvis for t gives the body momentum F t
    from diffwalk.sim import Model, SimOptions, Simulator

    model = Model(walker, options=SimOptions(gravity=(0, 0, 0), contact=False), dtype="float64")
    sim = Simulator(model)
    a, b, c = model.state(1), model.state(1), model.control(1)
    F = torch.tensor([[30.0, -20.0, 10.0]], dtype=torch.float64)
    c.tau.assign(push_generalized_force(walker, torch.as_tensor(a.q.numpy()), F).numpy())
    sim.simulate(a, b, c, 1.0 / 600.0, 60)  # 0.1 s
    from diffwalk.sim.torch_bridge import TorchKinematics

    kin = TorchKinematics(walker, dtype=torch.float64)(torch.as_tensor(b.q.numpy()), torch.as_tensor(b.qd.numpy()))
    mass = torch.as_tensor(np.array(walker.body_mass))
    p = (kin["com_vel"][0] * mass[:, None]).sum(0)
    np.testing.assert_allclose(p.numpy(), F[0].numpy() * 0.1, rtol=2e-3, atol=1e-3)


def test_randomised_worlds_get_pushes_and_their_own_model(walker, env):
    cfg = RandomizeConfig(push_rate=2.0, push_max_n_per_kg=4.0, mass=(0.8, 1.2), contact_stiffness=(0.3, 3.0),
                          contact_damping=(1.0, 1.0), start_offset_m=0.0, start_velocity_m_s=0.0,
                          friction=(0.5, 1.5), observation_noise=0.05)
    e = ImitationEnv(walker, env.playback, worlds=8, seed=1, sim_threads=1, randomize=cfg)
    sc = e.scale.numpy()
    assert np.all((sc[:, 0] >= 0.8) & (sc[:, 0] <= 1.2)) and np.ptp(sc[:, 0]) > 0
    assert np.all((sc[:, 1] >= 0.3) & (sc[:, 1] <= 3.0)) and np.all(sc[:, 2] == 1.0)
    with torch.no_grad():
        o1 = e.observe()
        o2 = e.observe()
        assert not torch.equal(o1, o2)  # noisy observations of one state
        for _ in range(15):
            r = e.step(torch.zeros(8, e.action_size))
            e.replay(r.terminated)
    assert e.randomizer.pushes > 0
    e.close()
    # the same seed, the same worlds
    e2 = ImitationEnv(walker, env.playback, worlds=8, seed=1, sim_threads=1, randomize=cfg)
    np.testing.assert_array_equal(e2.scale.numpy(), sc)
    e2.close()


def test_model_tests_and_starts():
    from diffwalk.evaluation.config import RobustnessConfig

    names = [n for n, _ in model_tests(RobustnessConfig())]
    assert names[0] == "baseline" and "action_noise_0.1" in names and "friction_x0.5" in names
    assert "contact_stiffness_x0.3" in names and "contact_stiffness_x3" in names and "mass_x1.2" in names
    test = spread_starts(75, 16)
    val = spread_starts(75, 16, offset=0.5)
    assert test[0] == 0 and not set(test) & set(val)


def test_mujoco_drives_apply_the_same_torques(walker):
    """at a state without contact, MuJoCo's actuators with the per-step gains equal the
    simulator's drive law (before the implicit part), torque limits included"""
    import mujoco

    from diffwalk.evaluation.transfer import _mjcf_with_pd
    from diffwalk.sim.mujoco_compare import to_mujoco_qpos

    h = 1.0 / 600.0
    art = walker
    mm = mujoco.MjModel.from_xml_string(_mjcf_with_pd(art, h))
    md = mujoco.MjData(mm)
    rng = np.random.default_rng(0)
    q = art.rest_q()
    q[7:] = rng.uniform(0.5 * art.dof_lower[6:], 0.5 * art.dof_upper[6:])
    qd = rng.normal(size=art.dof_count)
    driven = np.nonzero(art.dof_joint >= 0)[0]
    tg = rng.uniform(art.dof_lower[driven], art.dof_upper[driven])
    md.qpos[:] = to_mujoco_qpos(q)
    md.qvel[:] = qd
    kp, kd = art.dof_stiffness[driven], art.dof_drive_damping[driven]
    joint = art.dof_joint[driven]
    t = kp * (tg - q[driven + 1] - h * qd[driven]) - kd * qd[driven]
    n2 = np.bincount(joint, weights=t * t, minlength=art.joint_count)
    alpha = (1 + (n2 / art.joint_max_force ** 2) ** 4) ** -0.125
    al = alpha[joint]
    mm.actuator_gainprm[:, 0] = al * kp
    mm.actuator_biasprm[:, 1] = -al * kp
    mm.actuator_biasprm[:, 2] = -al * kd
    md.ctrl[:] = tg - h * qd[driven]
    mujoco.mj_forward(mm, md)
    np.testing.assert_allclose(md.actuator_force, al * t, rtol=1e-9, atol=1e-9)
    assert np.any(alpha < 0.99)  # some joints are at their limit here
    norms = np.sqrt(np.bincount(joint, weights=(al * t) ** 2, minlength=art.joint_count))
    assert np.all(norms <= art.joint_max_force * 1.0001)


def test_evaluate_cli_on_a_tiny_run(tmp_path, capsys):
    out = tmp_path / "run"
    tiny = ["--set", "gradient.worlds=4", "--set", "gradient.horizon=2", "--set", "gradient.eval_every=5",
            "--set", "gradient.eval_seconds=0.5", "--set", "eval.seconds=1", "--set", "eval.starts=2",
            "--set", "policy.hidden=[32]", "--no-progress", "--no-robustness"]
    assert main(["imitate", CLIP, "--out", str(out), "--steps", "16"] + tiny) == 0
    assert not (out / "evaluation.json").exists()
    capsys.readouterr()
    quick = ["--quick", "--set", "robustness.seconds=1", "--set", "robustness.push_watch_s=1",
             "--set", "robustness.push_max_n=100", "--set", "robustness.mujoco_seconds=1", "--no-progress"]
    assert main(["evaluate", str(out), "--format", "json"] + quick) == 0
    ev = json.loads(capsys.readouterr().out)
    for f in ("evaluation.json", "evaluation.md", "evaluation.png"):
        assert (out / f).is_file(), f
    rob = ev["robustness"]
    assert set(rob["pushes"]) == {"forward", "backward", "left", "right"}
    for p in rob["pushes"].values():
        assert 0 <= p["largest_survived_N"] <= 100 and p["step_N"] == 50
    assert "baseline" in rob["model_tests"] and rob["mujoco"]["starts"] == 1
    assert "## Pushes" in (out / "evaluation.md").read_text()
    # bad input: exit 2 with one line, nothing written
    assert main(["evaluate", str(tmp_path / "nothing")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    assert main(["evaluate", str(out), "--set", "robustness.pushh=3"]) == 2
    # another ground than the run's: an EXR heightmap written by numpy + OpenEXR (no diffwalk)
    import importlib.util

    spec = importlib.util.spec_from_file_location("write_heightmap_exr", "examples/write_heightmap_exr.py")
    writer = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(writer)
    exr = tmp_path / "hills.exr"
    writer.write(str(exr), writer.heights(seed=1))
    before = (out / "evaluation.json").read_text()
    capsys.readouterr()
    ground = f"{{exr: {exr}, pixel_size_m: 0.05, origin_m: [-5, -5]}}"
    assert main(["evaluate", str(out), "--terrain", ground, "--format", "json", "--no-robustness"] + quick) == 0
    on = json.loads(capsys.readouterr().out)
    assert on["robustness"] is None and on["test"]["worlds"] == 4
    assert on["terrain"]["exr"] == str(exr) and on["terrain"]["pixel_size_m"] == 0.05
    assert (out / "terrain-hills" / "evaluation.json").is_file()
    assert (out / "evaluation.json").read_text() == before  # the run's own evaluation is kept
    assert on["test"]["pose_error_m"]["mean"] != ev["test"]["pose_error_m"]["mean"]  # the ground differs
    assert "On the terrain" in (out / "terrain-hills" / "evaluation.md").read_text()
    for bad in (str(tmp_path / "missing.exr"), "{hills_degg: 3}", str(out / "config.json")):
        assert main(["evaluate", str(out), "--terrain", bad]) == 2, bad
        assert capsys.readouterr().err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir() if p.name.startswith("terrain-")) == ["terrain-hills"]


def test_validation_selects_and_test_reports(tmp_path):
    from diffwalk.evaluation.evaluate import Validator, better, test_rollouts
    from diffwalk.learn.config import LossConfig
    from diffwalk.learn.policy import MLPPolicy

    art = load_character("walker").with_strength("human")
    from diffwalk.learn.reference import load_reference

    ref, _ = load_reference(CLIP, art)
    pb = make_playback(ref, art)
    e = ImitationEnv(art, pb, worlds=1, sim_threads=1)
    pol = MLPPolicy(e.observation_size, e.action_size)
    e.close()
    val = Validator(art, pb, e.cfg, LossConfig(), EvalConfig(), seconds=0.5, starts=4, threads=1)
    m1 = val(pol)
    m2 = val(pol)
    val.close()
    assert {"val/starts_without_fall", "val/pose_error_m", "val/score"} <= set(m1)
    assert m1["val/pose_error_m"] != m2["val/pose_error_m"]  # each validation draws new noise
    assert better(m1, None) and not better(m1, {"val/score": m1["val/score"] + 1})
    test, traj = test_rollouts(pol, art, pb, e.cfg, LossConfig(), EvalConfig(seconds=0.5, starts=4), threads=1)
    assert test["worlds"] == 4 and test["start_steps"][0] == 0
    decisions = int(np.ceil(0.5 / e.cfg.decision_seconds))
    assert traj["q"].shape[0] == 1 + decisions * e.cfg.frame_skip


def test_evaluation_plot_has_a_panel_per_part_it_has(tmp_path):
    """evaluation.png: pushes, model tests and effort where the evaluation has them; with
    --no-robustness the effort panel alone (no empty axes); nothing at all: a note"""
    from PIL import Image

    from diffwalk.evaluation.report import plot

    joints = {"hip": {"peak_Nm": 100.0, "limit_Nm": 200.0, "rms_Nm": 30.0}}
    rob = {"pushes": {"forward": {"largest_survived_N": 300.0}},
           "model_tests": {"baseline": {"starts": 16, "falls": 0}}}
    widths = {}
    for name, ev in {"all": {"test": {"joints": joints}, "robustness": rob},
                     "effort": {"test": {"joints": joints}}, "none": {}}.items():
        plot(dict(ev, character="walker", strength="human", clip="walk.bvh"), None, tmp_path / f"{name}.png")
        with Image.open(tmp_path / f"{name}.png") as im:
            widths[name] = im.size[0]
    assert widths["effort"] == widths["none"] < widths["all"] / 2
