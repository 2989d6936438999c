"""Terrain in the simulator: heightfields (generated or EXR), their smooth contact, gradients on
the tape, the MuJoCo hfield cross-check, the imitation environment on terrain, the GLB mesh."""

import math

import numpy as np
import pytest
import warp as wp

from diffwalk.character import load_character
from diffwalk.character.articulation import GeomSpec, PartSpec, compile_parts
from diffwalk.sim import Model, SimOptions, Simulator, Tape
from diffwalk.sim.rollout import Rollout
from diffwalk.sim.terrain import Terrain, TerrainError, TerrainSet, place_on


def _bumps(**kw):
    args = dict(rough_m=0.03, feature_m=0.4, seed=1, size_m=(4.0, 4.0), origin_m=(-2.0, -2.0), pixel_m=0.05,
                flat_start_m=-10.0)
    args.update(kw)
    return Terrain.generate(**args)


# ------------------------------------------------------------------------------ the kernels
def _walker_run(terrain, layout):
    """2 worlds of the walker: 40 substeps forward (simulate) and a taped control step's gradients"""
    art = load_character("walker")
    m = Model(art, dtype="float64", requires_grad=True, layout=layout, terrain=terrain)
    sim = Simulator(m)
    q = np.tile(art.rest_q(), (2, 1))
    q[:, 7:] += 0.05
    q[1, 2] -= 0.002
    a, b, c = m.state(2), m.state(2), m.control(2)
    a.q.assign(q)
    for _ in range(10):
        sim.simulate(a, b, c, 1 / 600, 4)
        a, b = b, a
    ro = Rollout(sim, 2, 2, 8, 1 / 75)
    ro.initial.q.assign(q)
    tape = Tape()
    with tape:
        ro.run()
    seed = np.zeros((2, m.coord_count))
    seed[:, 2], seed[:, 9] = 1.0, 0.3
    tape.backward(grads={ro.final.q: wp.array(seed, dtype=wp.float64)})
    return (a.q.numpy().copy(), ro.final.q.numpy().copy(), ro.initial.q.grad.numpy().copy(),
            ro.initial.qd.grad.numpy().copy(), np.stack([x.target.grad.numpy() for x in ro.controls]))


@pytest.mark.parametrize("layout", ["world_major", "world_minor"])
def test_flat_terrain_equals_no_terrain(layout):
    """the terrain code on a level grid computes the plane's forces: the same states bit for bit
    (and the same gradients, up to the sign of a zero), whichever way the grid is given"""
    none = _walker_run(None, layout)
    for terrain in (Terrain.flat(), Terrain(np.zeros((30, 40)), 0.1, 0.1, -2.0, -1.5)):
        got = _walker_run(terrain, layout)
        assert np.array_equal(none[0], got[0]) and np.array_equal(none[1], got[1])
        for x, y in zip(none[2:], got[2:]):
            np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-15)


def test_height_and_normal_interpolation():
    t = _bumps()
    rng = np.random.default_rng(0)
    # at the samples: the samples; a plane: exactly (Catmull-Rom reproduces linear functions)
    j, i = rng.integers(0, t.ny, 20), rng.integers(0, t.nx, 20)
    np.testing.assert_allclose(t.height(t.x0 + i * t.dx, t.y0 + j * t.dy), t.heights[j, i], atol=1e-12)
    plane = Terrain.generate(slope_deg=10.0, direction_deg=30.0, size_m=(3.0, 2.0), origin_m=(-1.0, -1.0),
                             pixel_m=0.1)
    x, y = rng.uniform(-1.0, 2.0, 50), rng.uniform(-1.0, 1.0, 50)
    h, n = plane.height_and_normal(x, y)
    g = math.tan(math.radians(10.0))
    np.testing.assert_allclose(h, g * (x * math.cos(math.radians(30)) + y * math.sin(math.radians(30))), atol=1e-12)
    np.testing.assert_allclose(n[:, 2], math.cos(math.radians(10.0)), atol=1e-12)
    # slopes are the derivatives of the height, continuous across cell edges (C1)
    x, y = rng.uniform(-1.9, 1.9, 30), rng.uniform(-1.9, 1.9, 30)
    _, hx, hy = t.height_and_gradient(x, y)
    e = 1e-6
    np.testing.assert_allclose(hx, (t.height(x + e, y) - t.height(x - e, y)) / (2 * e), atol=1e-6)
    np.testing.assert_allclose(hy, (t.height(x, y + e) - t.height(x, y - e)) / (2 * e), atol=1e-6)
    edge = t.x0 + 17 * t.dx
    _, left, _ = t.height_and_gradient(edge - 1e-9, 0.3)
    _, right, _ = t.height_and_gradient(edge + 1e-9, 0.3)
    assert abs(left - right) < 1e-6
    # outside the grid: the edge's height, level
    hh, gx, gy = t.height_and_gradient(np.array([-5.0, 9.0]), np.array([0.3, 9.0]))
    np.testing.assert_allclose(hh, [t.height(t.x0, 0.3), t.heights[-1, -1]], atol=1e-12)
    assert np.all(gx == 0) and gy[1] == 0
    # the kernels' sample (Warp) and the torch evaluation equal numpy's
    _check_warp_and_torch(t, rng)


def _check_warp_and_torch(t, rng):
    import torch

    from diffwalk.sim.terrain_kernels import make_terrain_funcs

    tf = make_terrain_funcs(wp.float64)
    vec3 = wp.types.vector(3, wp.float64)

    @wp.kernel
    def sample(hs: wp.array(dtype=wp.float64), nx: int, ny: int, geo: tf.vec4, p: wp.array(dtype=vec3),
               out: wp.array(dtype=vec3)):
        i = wp.tid()
        out[i] = tf.terrain_sample(hs, 0, nx, ny, geo, p[i][0], p[i][1])

    ts = TerrainSet(t)
    p = np.c_[rng.uniform(-2.5, 2.5, (40, 2)), np.zeros(40)]
    out = wp.zeros(40, dtype=vec3)
    wp.launch(sample, 40, inputs=[wp.array(ts.heights, dtype=wp.float64), t.nx, t.ny, tf.vec4(*ts.geo[0]),
                                  wp.array(p, dtype=vec3)], outputs=[out])
    h, hx, hy = t.height_and_gradient(p[:, 0], p[:, 1])
    np.testing.assert_allclose(out.numpy(), np.c_[h, hx, hy], atol=1e-12)
    x = torch.tensor(p[:, 0], requires_grad=True)
    y = torch.tensor(p[:, 1], requires_grad=True)
    ht = ts.torch_height(torch.zeros(40, dtype=torch.long), x, y)
    ht.sum().backward()
    np.testing.assert_allclose(ht.detach().numpy(), h, atol=1e-12)
    np.testing.assert_allclose(x.grad.numpy(), hx, atol=1e-9)
    np.testing.assert_allclose(y.grad.numpy(), hy, atol=1e-9)


def test_terrain_set_heights_per_point_on_terrains_of_different_grids():
    import torch

    rng = np.random.default_rng(4)
    ts = [Terrain(rng.normal(size=(20 + 3 * k, 30 + 5 * k)) * 0.05, 0.1 + 0.01 * k, 0.12, -1.0 + 0.1 * k, -0.5 * k)
          for k in range(5)]
    s = TerrainSet(ts)
    x = torch.tensor(rng.uniform(-3, 6, (60, 3)), requires_grad=True)
    y = torch.tensor(rng.uniform(-3, 4, (60, 3)), requires_grad=True)
    idx = torch.tensor(rng.integers(-1, 7, (60, 3)))  # out of range: clamped, as the kernels do
    h = s.torch_height(idx, x, y)
    h.sum().backward()
    k = idx.clamp(0, 4).numpy()
    xs, ys = x.detach().numpy(), y.detach().numpy()
    for t in range(5):
        m = k == t
        want, gx, gy = ts[t].height_and_gradient(xs[m], ys[m])
        np.testing.assert_allclose(h.detach().numpy()[m], want, atol=1e-12)
        np.testing.assert_allclose(x.grad.numpy()[m], gx, atol=1e-9)
        np.testing.assert_allclose(y.grad.numpy()[m], gy, atol=1e-9)


def _ball_on_slope(deg: float, seconds: float = 1.0):
    ball = compile_parts("ball", [PartSpec("ball", None, 1.0, (0.0, 0.0, 0.2), (GeomSpec("sphere", radius=0.1),))])
    t = Terrain.generate(slope_deg=deg, size_m=(8.0, 4.0), origin_m=(-6.0, -2.0), pixel_m=0.1)
    m = Model(ball, dtype="float64", terrain=t, options=SimOptions(friction=1.0))
    sim = Simulator(m)
    a, b, c = m.state(1), m.state(1), m.control(1)
    q = ball.rest_q()
    q[2] = 0.1 / math.cos(math.radians(deg))  # touching the incline
    a.q.assign(q[None])
    for _ in range(int(seconds * 600)):
        sim.simulate(a, b, c, 1 / 600, 1)
        a, b = b, a
    q, v = a.q.numpy()[0], a.qd.numpy()[0]
    h, n = t.height_and_normal(q[0], q[1])
    return (q[2] - h) * n[2], float(np.linalg.norm(v[:3]))


@pytest.mark.parametrize("deg", [20.0, 40.0, 50.0])
def test_sphere_on_a_slope(deg):
    """a sphere settles at its radius from the incline; below the friction angle (45 degrees at
    mu = 1) friction holds it (regularised Coulomb: a creep of eps tan / sqrt(mu^2 - tan^2)), above
    it slides off"""
    gap, speed = _ball_on_slope(deg)
    assert abs(gap - 0.1) < 3e-4, gap
    tan = math.tan(math.radians(deg))
    if tan < 1.0:
        creep = 5e-3 * tan / math.sqrt(1.0 - tan * tan)
        assert speed < 1.2 * creep + 1e-4, (speed, creep)
    else:
        assert speed > 1.0, speed  # about g (sin - mu cos) t = 1.2 m/s after 1 s


# --------------------------------------------------------------------------------------- EXR
def _write_exr_by_openexr(path, data, header_extra=None, channels=("Y",)):
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **(header_extra or {})}
    with OpenEXR.File(header, {c: np.ascontiguousarray(data, dtype=np.float32) for c in channels}) as f:
        f.write(str(path))


def test_exr_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    img = rng.uniform(-0.05, 0.05, (12, 20)).astype(np.float32)  # row 0: the top of the map (largest y)
    p = tmp_path / "other_program.exr"
    _write_exr_by_openexr(p, img, {"diffwalk_pixel_size": np.array([0.05, 0.04]),
                                   "diffwalk_origin": np.array([-1.0, 0.5])})
    t = Terrain.from_exr(p)
    assert (t.nx, t.ny, t.dx, t.dy, t.x0, t.y0) == (20, 12, 0.05, 0.04, -1.0, 0.5)
    np.testing.assert_array_equal(t.heights, img[::-1].astype(np.float64))
    assert t.height(-1.0, 0.5) == pytest.approx(float(img[-1, 0]))  # bottom-left pixel
    # without attributes: the pixel size given, the grid centred; several channels, one named Z
    q = tmp_path / "plain.exr"
    _write_exr_by_openexr(q, img, channels=("Z", "mask"))
    u = Terrain.from_exr(q, pixel_size=0.1)
    assert (u.dx, u.dy, u.x0, u.y0) == pytest.approx((0.1, 0.1, -0.95, -0.55))
    np.testing.assert_array_equal(u.heights, t.heights)
    # our writer, read back by OpenEXR's own API and by ours
    import OpenEXR

    r = t.to_exr(tmp_path / "ours.exr")
    with OpenEXR.File(str(r)) as f:
        np.testing.assert_array_equal(f.channels()["Y"].pixels, img)
        assert tuple(f.header()["diffwalk_pixel_size"]) == (0.05, 0.04)
    v = Terrain.from_exr(r)
    np.testing.assert_array_equal(v.heights, t.heights)
    assert (v.dx, v.dy, v.x0, v.y0) == (t.dx, t.dy, t.x0, t.y0)


def test_bad_exr_files_are_one_line_errors(tmp_path):
    img = np.zeros((4, 5), np.float32)
    cases = {}
    cases["missing"] = (tmp_path / "missing.exr", {}, "no such EXR file")
    (tmp_path / "text.exr").write_text("not an image\n")
    cases["text"] = (tmp_path / "text.exr", {}, "not an OpenEXR file")
    _write_exr_by_openexr(tmp_path / "rgb.exr", img, {"diffwalk_pixel_size": 0.1}, channels=("G", "B"))
    cases["channels"] = (tmp_path / "rgb.exr", {}, "say which holds the heights")
    nan = img.copy()
    nan[1, 2] = np.nan
    _write_exr_by_openexr(tmp_path / "nan.exr", nan, {"diffwalk_pixel_size": 0.1})
    cases["nan"] = (tmp_path / "nan.exr", {}, "1 height(s) that are not finite")
    _write_exr_by_openexr(tmp_path / "zero.exr", img, {"diffwalk_pixel_size": np.array([0.1, 0.0])})
    cases["pixel"] = (tmp_path / "zero.exr", {}, "pixel size must be positive")
    _write_exr_by_openexr(tmp_path / "nosize.exr", img)
    cases["nosize"] = (tmp_path / "nosize.exr", {}, "no pixel size")
    cases["negative"] = (tmp_path / "nosize.exr", {"pixel_size": -0.1}, "pixel size must be positive")
    for name, (path, kw, what) in cases.items():
        with pytest.raises(TerrainError) as e:
            Terrain.from_exr(path, **kw)
        msg = str(e.value)
        assert "\n" not in msg and str(path) in msg and what in msg, (name, msg)


def test_terrain_config_and_problem_files(tmp_path):
    from diffwalk.learn.config import ConfigError, ImitateConfig
    from diffwalk.problems import load

    with pytest.raises(ConfigError, match=r"env\.terrain: unknown key\(s\) 'rugh_m'; known keys are: exr"):
        ImitateConfig.from_dict({"env": {"terrain": {"rugh_m": 0.03}}})
    with pytest.raises(ConfigError, match="read or generated, not both"):
        ImitateConfig.from_dict({"env": {"terrain": {"exr": "a.exr", "steps_m": 0.05}}})
    cfg = ImitateConfig().override({"env.terrain.steps_m": 0.05, "env.terrain.variants": 2})
    assert cfg.env.terrain.enabled and not ImitateConfig().env.terrain.enabled
    _write_exr_by_openexr(tmp_path / "h.exr", np.zeros((3, 4), np.float32), {"diffwalk_pixel_size": 0.5})
    (tmp_path / "p.yaml").write_text("task: imitate\nclip: walk.bvh\nenv:\n  terrain:\n    exr: h.exr\n")
    prob = load(tmp_path / "p.yaml")
    assert prob.env.terrain.exr == str((tmp_path / "h.exr").absolute())
    (t,) = prob.env.terrain.build()
    assert (t.nx, t.ny, t.dx) == (4, 3, 0.5)


def test_imitate_with_a_bad_terrain_exits_2_before_a_run_directory(tmp_path, capsys):
    from diffwalk.cli import main

    out = tmp_path / "run"
    rc = main(["imitate", "mocap/walk.bvh", "--quick", "--out", str(out), "--set",
               f"env.terrain.exr={tmp_path / 'nothere.exr'}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not out.exists()
    assert err[-1].startswith("diffwalk imitate: error: ") and "nothere.exr: no such EXR file" in err[-1]


# ----------------------------------------------------------------------------------- gradients
def test_gradient_cosine_on_terrain_at_60_control_steps():
    """tape gradients against float64 central differences over 60 control steps (0.8 s, 480
    substeps): standing on a 5 degree incline, marching in place on +-3 cm noise"""
    from diffwalk.sim import gradcheck as gc

    results = gc.terrain_cases(horizons=(60,), directions=3)
    assert {r.name.split("/")[0] for r in results} == {"walker_slope", "walker_rough"}
    for r in results:
        assert r.cosine >= 0.999 and r.nan_count == 0 and r.grad_norm > 0 and r.passed, r


# -------------------------------------------------------------------------------------- MuJoCo
def test_mjcf_hfield_is_the_terrain_grid():
    import mujoco

    from diffwalk.character.mjcf import export_mjcf

    t = _bumps(size_m=(2.0, 1.0), origin_m=(0.5, -1.5), pixel_m=0.1)
    mm = mujoco.MjModel.from_xml_string(export_mjcf(load_character("walker"), terrain=t))
    md = mujoco.MjData(mm)
    mujoco.mj_forward(mm, md)
    geom = np.zeros(1, np.int32)
    for j, i in [(0, 0), (3, 7), (t.ny - 1, t.nx - 1), (5, 2)]:
        x, y = t.x0 + i * t.dx, t.y0 + j * t.dy
        d = mujoco.mj_ray(mm, md, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geom)
        assert 5.0 - d == pytest.approx(t.heights[j, i], abs=1e-6)


@pytest.mark.parametrize("name", ["walker", "humanoid3d"])
def test_mujoco_hfield_agrees_standing_and_fallen(name):
    """on smooth bumps (+-2 cm, sampled every 2 cm into MuJoCo's hfield) the standing height
    agrees within 2 mm (1.1 and 0.4 mm on the plane), the fallen body as on the plane (5 cm)"""
    from diffwalk.sim import mujoco_compare as mc

    art = load_character(name)
    bumps = mc.comparison_terrains()["bumps"]
    r = mc.compare_contact(art, "standing", terrain=bumps)
    assert r["difference_m"] <= 0.002, r
    assert r["root_above_ground_ours"] > 0.9 * art.body_pos[0][2], r
    r = mc.compare_contact(art, "falling", terrain=bumps)
    assert r["difference_m"] <= 0.05, r
    assert r["root_above_ground_ours"] < 0.3 * art.body_pos[0][2], r


# ------------------------------------------------------------------------- imitation on terrain
@pytest.fixture(scope="module")
def walk():
    from diffwalk.learn.playback import make_playback
    from diffwalk.learn.reference import load_reference

    art = load_character("walker")
    ref, _ = load_reference("mocap/walk.bvh", art)
    return art, make_playback(ref, art)


def test_imitation_env_on_terrain(walk):
    import torch

    from diffwalk.envs.imitation import ImitationEnv
    from diffwalk.learn.config import EnvConfig, RandomizeConfig
    from diffwalk.sim.terrain_config import TerrainConfig

    art, pb = walk
    tc = TerrainConfig(hills_deg=10.0, steps_m=0.05, rough_m=0.03, variants=3, size_m=(12.0, 4.0),
                       flat_start_m=-2.0)
    env = ImitationEnv(art, pb, EnvConfig(terrain=tc), worlds=6, seed=0)
    assert env.terrain_index.tolist() == [0, 1, 2, 0, 1, 2]
    # started on the ground: no contact point below it, the lowest at most 1 cm above it
    gap = env.observer.lowest_point(env.kinematics()).min(1).values
    assert torch.all(gap > -1e-5) and torch.all(gap < 0.01), gap
    # observed root heights count from the ground: the flat reference's, plus the lift that kept
    # the (flat-ground) start pose out of the slopes and steps
    obs = env.observe()
    flat = pb.at(env.k)["q"][:, 2].to(obs.dtype)
    lift = env.q[:, 2] - env.ref(env.k)["q"][:, 2]
    assert torch.all(lift >= 0) and torch.all(lift < 0.1), lift
    assert torch.allclose(obs[:, 0], flat + lift, atol=1e-5)
    r = env.step(torch.zeros(6, art.action_size))
    assert torch.isfinite(env.q).all() and not bool(r.causes["root_height"].any())
    assert not bool(env.fell(env.q, 0.5).any())
    # falls count from the ground too: the same states moved 1 m under the terrain have fallen
    q = env.q.clone()
    q[:, 2] -= 1.0
    assert bool(env.fell(q, 0.5).all())
    # training worlds draw their terrain at every episode start (the env's seeded generator)
    tr = ImitationEnv(art, pb, EnvConfig(terrain=tc), worlds=8, seed=3, randomize=RandomizeConfig())
    first = tr.terrain_index.clone()
    tr.reset(torch.ones(8, dtype=torch.bool))
    assert len(set(first.tolist()) | set(tr.terrain_index.tolist())) > 1
    a = torch.zeros(8, art.action_size, requires_grad=True)
    tr.step(a).loss.sum().backward()  # the differentiable path on per-world terrains
    assert torch.isfinite(a.grad).all() and float(a.grad.norm()) > 0
    env.close()
    tr.close()


def test_terrain_scan_observes_the_ground_ahead(walk):
    import torch

    from diffwalk.envs.imitation import ImitationEnv
    from diffwalk.learn.config import EnvConfig
    from diffwalk.learn.observations import SCAN_POINTS, observation_groups, observation_size
    from diffwalk.rewards.quat import heading_frame
    from diffwalk.sim.terrain_config import TerrainConfig

    art, pb = walk
    tc = TerrainConfig(steps_m=0.05, rough_m=0.02, variants=2, size_m=(12.0, 4.0), flat_start_m=-2.0)
    env = ImitationEnv(art, pb, EnvConfig(terrain=tc), worlds=4, seed=0)
    blind = ImitationEnv(art, pb, EnvConfig(terrain=tc, terrain_scan=False), worlds=4, seed=0)
    flat = ImitationEnv(art, pb, EnvConfig(), worlds=4, seed=0)
    n = len(SCAN_POINTS) + art.body_count
    assert env.observation_size == observation_size(art) + n == sum(s for _, s in observation_groups(art, True))
    assert blind.observation_size == flat.observation_size == observation_size(art)
    obs = env.observe()
    assert torch.allclose(obs[:, :-n], blind.observe(), atol=1e-6)  # the scan only adds a group at the end
    scan = obs[:, -n:].double()
    # the scan against the terrain's own (numpy) heights at the points of the heading frame
    k = env.kinematics()
    root = k["body_pos"][:, 0].double()
    c, s = heading_frame(k["body_quat"][:, 0], (1.0, 0.0, 0.0))
    for w in range(4):
        t = env.terrain.terrains[int(env.terrain_index[w])]
        px = np.array([p[0] for p in SCAN_POINTS])
        py = np.array([p[1] for p in SCAN_POINTS])
        x = float(root[w, 0]) + float(c[w]) * px - float(s[w]) * py
        y = float(root[w, 1]) + float(s[w]) * px + float(c[w]) * py
        bx, by = k["body_pos"][w, :, 0].double().numpy(), k["body_pos"][w, :, 1].double().numpy()
        under = np.mean(t.height(float(root[w, 0]) + np.array([0, .25, -.25, 0, 0]),
                                 float(root[w, 1]) + np.array([0, 0, 0, .25, -.25])))
        want = np.concatenate([t.height(x, y), t.height(bx, by)]) - under
        assert np.allclose(scan[w].numpy(), want, atol=1e-5), (scan[w], want)
    assert float(scan.abs().max()) > 0.01  # steps and noise are seen
    # differentiable in the state: the scan moves with the root over the rough ground
    q = env.q.clone().requires_grad_(True)
    kk = env.observer.kinematics(q, env.qd)
    cc, ss = heading_frame(kk["body_quat"][:, 0], (1.0, 0.0, 0.0))
    g, = torch.autograd.grad(env.observer.terrain_scan(kk, cc, ss).sum(), q)
    assert torch.isfinite(g).all() and float(g[:, :2].abs().max()) > 0
    for e in (env, blind, flat):
        e.close()
    # a run directory written before the scan existed trained blind, and is loaded so
    from diffwalk.learn.config import ImitateConfig

    old = ImitateConfig().to_dict()
    del old["env"]["terrain_scan"]
    assert ImitateConfig.from_run(old).env.terrain_scan is False
    assert ImitateConfig.from_run(ImitateConfig().to_dict()).env.terrain_scan is True


def test_glb_contains_the_terrain_mesh(tmp_path, walk):
    from diffwalk.render.glb import check_glb, write_glb
    from diffwalk.render.outputs import terrain_mesh

    art, pb = walk
    t = _bumps(size_m=(10.0, 4.0), origin_m=(-2.0, -2.0))
    q = pb.q[:40].double().numpy()
    q = np.stack([place_on(t, art, x) for x in q])
    v, f = terrain_mesh(t, q, margin=1.0)
    path = write_glb(art, q, tmp_path / "motion.glb", hz=75.0, terrain=(v, f))
    assert check_glb(path) == []
    import trimesh

    scene = trimesh.load(path)
    (mesh,) = [m for n, m in scene.geometry.items() if "terrain" in n]
    assert len(mesh.vertices) == len(v)
    # glTF Y is diffwalk's Z: the mesh's heights are the terrain's
    assert np.isclose(mesh.vertices[:, 1].max(), v[:, 2].max(), atol=1e-6)
    assert np.isclose(mesh.vertices[:, 1].min(), v[:, 2].min(), atol=1e-6)
    np.testing.assert_allclose(v[:, 2], t.height(v[:, 0], v[:, 1]))
    assert v[:, 0].min() <= q[:, 0].min() - 0.9 and v[:, 0].max() >= q[:, 0].max() + 0.9
