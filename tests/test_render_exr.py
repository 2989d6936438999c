"""`diffwalk render RUN --exr`: ray-cast frames with colour, Z depth and part id (OpenEXR) and PNGs.

The depth test renders a sphere, a capsule and a box at known poses with a known camera and
compares the EXR's Z, read back with OpenEXR, with distances computed here independently
(textbook quadratic and slab formulas in numpy, float64; each reference hit checked against
the shape's signed distance function). The CLI tests use a tiny run directory made without
the simulator (a motion BVH on the walker's skeleton and a record naming the character)."""

import json

import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.character.articulation import GEOM_BOX, GEOM_CAPSULE, GEOM_SPHERE
from diffwalk.cli import main

W, H = 240, 135


def _rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


SCENE = [  # kind, body (part id), size, centre, rotation
    (GEOM_SPHERE, 0, (0.30, 0.0, 0.0), (0.0, 0.0, 1.0), np.eye(3)),
    (GEOM_CAPSULE, 1, (0.15, 0.40, 0.0), (1.0, 0.3, 0.8), _rot(2, 20) @ _rot(1, 60)),
    (GEOM_BOX, 2, (0.30, 0.20, 0.15), (-1.0, -0.2, 0.5), _rot(0, 25) @ _rot(2, -35)),
]


def _scene_shapes():
    from diffwalk.render.raycast import Shapes

    kind, body, size, centre, rot = zip(*SCENE)
    return Shapes(kind=np.array(kind, dtype=np.int32), body=np.array(body, dtype=np.int32), size=np.array(size),
                  local_pos=np.array(centre), local_rot=np.array(rot), color=np.full((3, 3), 0.5, dtype=np.float32),
                  part_names=("ball", "stick", "brick"))


def _rays(cam):
    u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    dc = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1)
    d = dc @ cam.rotation.T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _quadratic(a, b, c):
    """smaller root of a t^2 + b t + c = 0 (nan where none)"""
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(disc >= 0, (-b - np.sqrt(disc)) / (2 * a), np.nan)


def _reference(o, d):
    """per pixel (distance along the ray, id) by textbook formulas; ground z = 0 included"""
    best = np.full(d.shape[:2], np.inf)
    ids = np.full(d.shape[:2], -1.0)
    for kind, body, size, c, R in SCENE:
        ol, dl = (o - np.asarray(c)) @ R, d @ R  # into the shape's frame (R^T x for row vectors)
        r = size[0]
        if kind == GEOM_SPHERE:
            t = _quadratic((dl * dl).sum(-1), 2 * (ol * dl).sum(-1), (ol * ol).sum() - r * r)
        elif kind == GEOM_CAPSULE:
            h = size[1]
            a = dl[..., 0] ** 2 + dl[..., 1] ** 2
            t = _quadratic(a, 2 * (ol[0] * dl[..., 0] + ol[1] * dl[..., 1]), ol[0] ** 2 + ol[1] ** 2 - r * r)
            t = np.where(np.abs(ol[2] + t * dl[..., 2]) <= h, t, np.nan)
            for s in (-h, h):
                oc = ol - np.array([0.0, 0.0, s])
                ts = _quadratic(np.ones(a.shape), 2 * (oc * dl).sum(-1), (oc * oc).sum() - r * r)
                t = np.fmin(t, ts)
        else:
            e = np.asarray(size)
            with np.errstate(divide="ignore"):
                t1, t2 = (-e - ol) / dl, (e - ol) / dl
            near, far = np.minimum(t1, t2).max(-1), np.maximum(t1, t2).min(-1)
            t = np.where(near <= far, near, np.nan)
        t = np.where(t > 0, t, np.nan)
        nearer = t < best
        best, ids = np.where(nearer, t, best), np.where(nearer, body, ids)
    with np.errstate(divide="ignore"):
        tg = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
    ground = tg < best
    return np.where(ground, tg, best), np.where(ground, -2.0, ids)


def _sdf(p, kind, size, c, R):
    q = (p - np.asarray(c)) @ R
    if kind == GEOM_SPHERE:
        return np.linalg.norm(q, axis=-1) - size[0]
    if kind == GEOM_CAPSULE:
        q = q - np.stack([0 * q[..., 0], 0 * q[..., 0], np.clip(q[..., 2], -size[1], size[1])], -1)
        return np.linalg.norm(q, axis=-1) - size[0]
    k = np.abs(q) - np.asarray(size)
    return np.linalg.norm(np.maximum(k, 0), axis=-1) + np.minimum(k.max(-1), 0)


def test_depth_equals_analytic_distances(tmp_path):
    from diffwalk.render.exr import read_exr, write_exr
    from diffwalk.render.raycast import GROUND_ID, SKY_ID, Raycaster, look_camera

    cam = look_camera(np.array([[0.0, 0.0, 0.8]]), (W, H), distance=4.5, fov_y_deg=40.0, azim_deg=-70.0,
                      elev_deg=12.0)
    fr = Raycaster(_scene_shapes()).render(cam, np.zeros((1, 3, 3)), np.tile(np.eye(3), (1, 3, 1, 1)))
    write_exr(tmp_path / "scene.exr", fr.rgb[0], fr.z[0], fr.id[0])
    ch, _ = read_exr(tmp_path / "scene.exr")
    o, d = cam.positions[0], _rays(cam)
    t_ref, id_ref = _reference(o, d)
    # the reference's hits lie on the shapes' surfaces (checked by their signed distance functions)
    for kind, body, size, c, R in SCENE:
        on = id_ref == body
        assert on.sum() > 200, f"shape {body} covers too few pixels of the test scene"
        assert np.abs(_sdf(o + t_ref[on][:, None] * d[on], kind, size, c, R)).max() < 1e-9
    z_ref = t_ref * (d @ cam.rotation[:, 2])
    assert np.array_equal(ch["id"], id_ref.astype(np.float32))
    hit = np.isfinite(z_ref)
    err = np.abs(ch["Z"][hit].astype(float) - z_ref[hit])
    shape_err = err[id_ref[hit] >= 0].max()
    assert shape_err <= 1e-4 and err.max() <= 1e-4, (shape_err, err.max())
    print(f"depth error: shapes {shape_err:.2e} m, ground {err[id_ref[hit] == GROUND_ID].max():.2e} m")
    assert np.all(np.isposinf(ch["Z"][~hit])) and np.all(ch["id"][~hit] == SKY_ID) and (~hit).sum() > 100
    assert (ch["id"] == GROUND_ID).sum() > 1000
    # colour: the sky is the sky's colour, shapes are lit (brighter where they face the light)
    from diffwalk.render.raycast import SKY_RGB

    assert np.allclose(ch["R"][~hit], SKY_RGB[0], atol=1e-3)
    assert ch["R"].dtype == np.float16 and ch["Z"].dtype == np.float32


def test_screen_rectangles_hold_the_shapes():
    from diffwalk.render.raycast import look_camera, screen_rects

    shapes = _scene_shapes()
    cam = look_camera(np.array([[0.0, 0.0, 0.8]]), (W, H), distance=4.5)
    rect = screen_rects(cam, shapes.local_pos[None], shapes.bounding_radius)[0]
    _, id_ref = _reference(cam.positions[0], _rays(cam))
    for s, (_, body, *_rest) in enumerate(SCENE):
        v, u = np.nonzero(id_ref == body)
        assert u.min() >= rect[s, 0] and u.max() <= rect[s, 2] and v.min() >= rect[s, 1] and v.max() <= rect[s, 3]
    # behind the camera: an empty rectangle
    behind = cam.positions[0] - 2.0 * cam.rotation[:, 2]
    r = screen_rects(cam, behind[None, None], np.array([0.3]))[0, 0]
    assert r[0] > r[2] or r[1] > r[3]


# ---------------------------------------------------------------------------------------- CLI


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """a walker walking 1 s at 75 Hz (motion.bvh, reference.bvh) and a record naming it"""
    from diffwalk.motion.bvh import write_bvh
    from diffwalk.sim.export import clip_from_trajectory

    art = load_character("walker")
    t = np.arange(76) / 75.0
    q = np.tile(art.rest_q(), (len(t), 1))
    q[:, 0] = 1.2 * t
    q[:, 8] = 0.4 * np.sin(2 * np.pi * t)
    d = tmp_path_factory.mktemp("run")
    write_bvh(clip_from_trajectory(art, q, 75.0), d / "motion.bvh")
    qr = q.copy()
    qr[:, 1] += 0.5
    write_bvh(clip_from_trajectory(art, qr, 75.0), d / "reference.bvh")
    (d / "metrics.json").write_text(json.dumps({"character": "walker"}))
    return d


def test_cli_writes_exr_png_and_render_json(run_dir, capsys):
    from PIL import Image

    from diffwalk.render.exr import read_exr
    from diffwalk.render.raycast import srgb_encode

    out = run_dir / "render_a"
    assert main(["render", str(run_dir), "--frames", "0:5", "--size", "64x36", "--out", str(out), "--no-progress"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([f"frame_{i:05d}.{e}" for i in range(5) for e in ("exr", "png")] + ["render.json"])
    info = json.loads((out / "render.json").read_text())
    parts = list(load_character("walker").body_names)
    assert info["ids"] == {"parts": parts, "sky": -1, "ground": -2} and info["size"] == [64, 36]
    st = info["streams"][0]
    assert st["name"] == "motion" and [f["index"] for f in st["frames"]] == list(range(5))
    assert st["camera"]["fx"] > 0 and len(st["frames"][0]["camera_position"]) == 3
    ch, hdr = read_exr(out / "frame_00003.exr")
    assert sorted(ch) == ["B", "G", "R", "Z", "id"] and ch["R"].shape == (36, 64)
    assert hdr["diffwalk:partNames"] == parts and hdr["diffwalk:frame"] == 3
    assert hdr["diffwalk:skyId"] == -1 and hdr["diffwalk:groundId"] == -2 and hdr["worldToCamera"].shape == (4, 4)
    ids = set(np.unique(ch["id"]).tolist())
    assert {-2.0, -1.0} <= ids and len(ids - {-1.0, -2.0}) >= 5  # ground, sky and the character's parts
    assert np.all(np.isfinite(ch["Z"][ch["id"] != -1])) and np.all(np.isposinf(ch["Z"][ch["id"] == -1]))
    # the camera looks at the character: its depth lies about the camera's distance away
    z_char = ch["Z"][ch["id"] >= 0]
    assert abs(float(np.median(z_char)) - st["camera"]["distance_m"]) < 0.5
    # the PNG is the EXR's colour, sRGB-encoded and quantised
    png = np.asarray(Image.open(out / "frame_00003.png").convert("RGB")).astype(int)
    rgb = np.stack([ch[c].astype(np.float64) for c in "RGB"], -1)
    assert np.abs(png - np.round(255 * srgb_encode(rgb))).max() <= 1
    assert "5 frames" in capsys.readouterr().out


def test_cli_reference_fixed_camera_exr_only(run_dir):
    out = run_dir / "render_b"
    assert main(["render", str(run_dir), "--what", "both", "--camera", "fixed", "--exr", "--frames", "70:",
                 "--size", "32x18", "--out", str(out), "--no-progress"]) == 0
    names = sorted(p.name for p in out.iterdir())
    want = [f"{p}_{i:05d}.exr" for p in ("frame", "reference") for i in range(70, 76)]
    assert names == sorted(want + ["render.json"])
    info = json.loads((out / "render.json").read_text())
    cams = [s["camera"] for s in info["streams"]]
    assert [s["name"] for s in info["streams"]] == ["motion", "reference"] and info["png"] is False
    positions = np.array([f["camera_position"] for f in info["streams"][0]["frames"]])
    assert cams[0]["mode"] == "fixed" and np.ptp(positions, axis=0).max() == 0.0


def test_cli_bad_input_one_line_exit_2(run_dir, tmp_path, capsys):
    cases = [
        ([str(tmp_path / "missing")], "no such run directory"),
        ([str(tmp_path)], "no motion.bvh"),
        ([str(run_dir), "--size", "64by36"], "--size"),
        ([str(run_dir), "--frames", "5:2"], "--frames"),
        ([str(run_dir), "--frames", "900:"], "has 76 frames"),
        ([str(run_dir), "--character", "nobody"], "nobody"),
    ]
    for argv, text in cases:
        capsys.readouterr()
        assert main(["render", *argv, "--no-progress"]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert text in err and len(err.splitlines()) == 1, (argv, err)
    assert not (run_dir / "render").exists()  # nothing written for bad input
    no_char = tmp_path / "no_char"
    no_char.mkdir()
    (no_char / "motion.bvh").write_bytes((run_dir / "motion.bvh").read_bytes())
    assert main(["render", str(no_char)]) == 2
    assert "naming the character" in capsys.readouterr().err


def test_cli_refuses_an_existing_render(run_dir, capsys):
    out = run_dir / "render_c"
    argv = ["render", str(run_dir), "--png", "--frames", "0:2", "--size", "16x16", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    before = (out / "render.json").read_bytes()
    capsys.readouterr()
    assert main(argv) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "render.json").read_bytes() == before
    assert main(argv + ["--overwrite"]) == 0
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_bench_render_prints_its_fields(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "bench_render.py"
    spec = importlib.util.spec_from_file_location("bench_render", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--frames", "4", "--seconds", "0.2", "--size", "32x18", "--format", "json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["frames"] == 4 and row["size"] == [32, 18] and row["rc"] == 0 and row["peer_frames"] == 4
    for k in ("wall_s", "cpu_s", "frames_per_s", "peer_frames_per_s", "ratio_vs_peer", "bytes_per_frame"):
        assert row[k] > 0, k
