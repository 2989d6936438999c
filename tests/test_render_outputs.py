"""The outputs for animators' tools: motion.glb (read back with pygltflib and trimesh),
preview.mp4 / preview.gif, motion_source.bvh (the physics pass on the clip's own skeleton, read
with bvhio) and foot contact measured on a skeleton. Tiny motions only (no training)."""

import types
import warnings
from pathlib import Path

import numpy as np
import pytest

from diffwalk.character import forward_kinematics, load_character

HZ = 75.0
SHARED = Path(__file__).resolve().parents[2] / "shared" / "mocap"


def _motion(art, frames=61, seed=0, speed=1.2):
    """root walking and turning, every hinge swinging within its limits"""
    t = np.arange(frames) / HZ
    q = np.tile(art.rest_q(), (frames, 1))
    q[:, 0], q[:, 1], q[:, 2] = speed * t, 0.3 * np.sin(t), q[0, 2] + 0.02 * np.sin(6 * t)
    yaw, roll = 0.5 * np.sin(2 * t), 0.1 * np.cos(3 * t)
    qz = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    qx = np.stack([np.sin(roll / 2), 0 * t, 0 * t, np.cos(roll / 2)], 1)
    from diffwalk.motion.rotations import quat_mul

    q[:, 3:7] = quat_mul(qz, qx)
    rng = np.random.default_rng(seed)
    lo, hi = art.dof_lower[6:], art.dof_upper[6:]
    q[:, 7:] = 0.5 * (lo + hi) + 0.45 * (hi - lo) * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.5, 2, len(lo))
                                                           + rng.uniform(0, 6, len(lo)))
    return q


@pytest.fixture(scope="module")
def walker():
    return load_character("walker")


# ----------------------------------------------------------------------------------- GLB


@pytest.mark.parametrize("name", ["walker", "humanoid3d"])
def test_glb_reads_back_as_the_simulated_poses(tmp_path, name):
    from pygltflib import GLTF2

    from diffwalk.render.glb import check_glb, read_glb_poses, write_glb

    art = load_character(name)
    q, q_ref = _motion(art, seed=1), _motion(art, seed=2, speed=0.8)
    q[:, 0] += 15.0  # far from the origin, where float32 keys lose the most
    path = write_glb(art, q, tmp_path / "motion.glb", hz=HZ, q_ref=q_ref, reference_offset=(0.0, 1.0, 0.0))
    assert path.is_file() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert check_glb(path) == []
    back = read_glb_poses(path)
    P, R = forward_kinematics(art, q)
    sim = back["simulated"]
    assert sim["names"] == list(art.body_names)  # depth-first order is the bodies' order
    assert np.allclose(sim["times"], np.arange(len(q)) / HZ, atol=1e-6)
    assert np.abs(sim["pos"] - P).max() < 1e-5
    assert np.abs(sim["rot"] - R).max() < 1e-5
    Pr, _ = forward_kinematics(art, q_ref)
    assert np.abs(back["reference"]["pos"] - (Pr + [0.0, 1.0, 0.0])).max() < 1e-5
    # the node tree mirrors the character; every body with shapes has a mesh; Z up is glTF's Y up
    g = GLTF2.load_binary(str(path))
    by_name = {n.name: i for i, n in enumerate(g.nodes)}
    for b in range(1, art.body_count):
        parent = g.nodes[by_name["sim_" + art.body_names[art.body_parent[b]]]]
        assert by_name["sim_" + art.body_names[b]] in parent.children
    assert sum(g.nodes[by_name["sim_" + n]].mesh is not None for n in art.body_names) == len(set(art.geom_body))
    root_key = sim["pos"][:, 0]
    assert np.allclose(root_key, P[:, 0], atol=1e-5) and P[0, 0, 2] > 0.5  # height stays the third coordinate
    import trimesh

    scene = trimesh.load(path)
    assert len(scene.geometry) == 2 * len(set(art.geom_body))
    # the shapes: a capsule's mesh spans its length plus two radii
    g0 = int(np.flatnonzero(art.geom_type == 0)[0])
    from diffwalk.render.glb import body_meshes

    v = body_meshes(art)[int(art.geom_body[g0])][0]
    if (art.geom_body == art.geom_body[g0]).sum() == 1:
        r, h = art.geom_size[g0][:2]
        ext = np.linalg.norm(v.max(0) - v.min(0))
        assert ext == pytest.approx(np.sqrt((2 * h + 2 * r) ** 2 + 2 * (2 * r) ** 2), rel=0.05)


def test_glb_checker_catches_broken_files(tmp_path, walker):
    from pygltflib import GLTF2

    from diffwalk.render.glb import check_glb, write_glb

    path = write_glb(walker, _motion(walker, frames=5), tmp_path / "m.glb", hz=HZ)
    raw = bytearray(path.read_bytes())
    bad = tmp_path / "bad.glb"
    bad.write_bytes(bytes(raw[:-8]))  # truncated: the header's length is wrong
    assert check_glb(bad)
    g = GLTF2.load_binary(str(path))
    g.nodes[1].children.append(1)  # a cycle
    g.save_binary(str(tmp_path / "cycle.glb"))
    assert any("two parents" in p for p in check_glb(tmp_path / "cycle.glb"))


def test_glb_terrain_hook(tmp_path, walker):
    from diffwalk.render.glb import check_glb, write_glb

    v = np.array([[-1, -1, 0], [5, -1, 0], [5, 1, 0.1], [-1, 1, 0.1]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    path = write_glb(walker, _motion(walker, frames=5), tmp_path / "m.glb", hz=HZ, terrain=(v, f))
    assert check_glb(path) == []
    import trimesh

    scene = trimesh.load(path)
    terrain = [m for n, m in scene.geometry.items() if "terrain" in n]
    assert len(terrain) == 1 and np.isclose(terrain[0].vertices[:, 1].max(), 0.1)  # glTF Y: our Z


# ---------------------------------------------------------------------------------- video


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_video_frames_size_and_camera(tmp_path, walker, fmt):
    import imageio.v3 as iio

    from diffwalk.render.video import render_video

    q = _motion(walker, frames=76, speed=2.0)  # 1 s
    size = (320, 176)
    info = {}
    for cam in ("follow", "fixed"):
        info[cam] = render_video(walker, q, q, tmp_path / f"{cam}.{fmt}", hz=HZ, fps=20, camera=cam, size=size)
        assert info[cam]["frames"] == 21
    frames = {cam: iio.imread(tmp_path / f"{cam}.{fmt}", index=None) for cam in info}
    for cam, fr in frames.items():
        assert fr.shape[0] == 21, cam  # 1 s at 20 frames per second, both ends included
        assert fr.shape[1:3] == (size[1], size[0])
        assert fr[..., :3].std() > 5  # not blank
        assert np.abs(fr[0].astype(float) - fr[-1].astype(float)).mean() > 0.5  # it moves
    # the fixed camera sees the character travel; the following one keeps it in the middle
    def centre_x(img):
        orange = (img[..., 0] > 200) & (img[..., 1] > 80) & (img[..., 1] < 180) & (img[..., 2] < 90)
        return np.nonzero(orange)[1].mean()

    fixed = [centre_x(frames["fixed"][i]) for i in (0, -1)]
    follow = [centre_x(frames["follow"][i]) for i in (0, -1)]
    assert fixed[1] - fixed[0] > 0.2 * size[0]
    assert abs(follow[1] - follow[0]) < 0.1 * size[0]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------------------- foot contact


def _foot_clip(z_left, x_left, fps=100.0):
    """a skeleton of a root and two foot joints; the left foot at heights/positions given per
    frame, the right foot high in the air"""
    from diffwalk.motion.clip import Clip

    T = len(z_left)
    pos = np.zeros((T, 3, 3))
    pos[:, 0] = [0.0, 0.0, 1.0]
    pos[:, 1, 0], pos[:, 1, 2] = x_left, np.asarray(z_left) - 1.0
    pos[:, 2] = [0.0, -0.2, -0.5]
    rot = np.zeros((T, 3, 4))
    rot[..., 3] = 1.0
    return Clip(joint_names=("root", "foot_l", "foot_r"), parents=[-1, 0, 0], offsets=pos[0], local_rot=rot,
                local_pos=pos, fps=fps)


def test_foot_skate_and_penetration_on_a_synthetic_case():
    from diffwalk.motion.source_pass import foot_contact

    # one contact sphere per foot, radius 2 cm, at the foot joint; floor at z = 0.01
    smap = types.SimpleNamespace(floor_z=0.01, feet={s: (j, np.zeros((1, 3)), np.array([0.02]))
                                                     for s, j in (("l", 1), ("r", 2))})
    fps = 100.0
    T = 40
    # frames 0-19: standing, sliding 1 mm per frame (0.1 m/s), the sphere 5 mm into the floor
    # at frame 10; frames 20-39: a swing just above the floor, 5 cm per frame (too fast for
    # contact), then at frame 30 lifted away
    z = np.full(T, 0.01 + 0.02 + 0.001)
    z[10] = 0.01 + 0.02 - 0.005
    z[30:] = 0.3
    x = np.concatenate([np.arange(20) * 0.001, 0.019 + np.arange(1, 21) * 0.05])
    m = foot_contact(_foot_clip(z, x, fps), smap)
    assert m["foot_skate_m"]["foot_frames"] == 19  # frame pairs (f-1, f) of the stance
    assert m["foot_skate_m"]["mean"] == pytest.approx(0.001, abs=1e-9)
    assert m["foot_skate_m"]["mean_m_s"] == pytest.approx(0.1, abs=1e-6)
    assert m["penetration_m"]["max"] == pytest.approx(0.005, abs=1e-9)
    assert m["penetration_m"]["mean"] == pytest.approx(0.005 / (2 * T), abs=1e-9)
    assert m["contact_frames"] == 30  # low frames, the fast ones included; the skate leaves them out
    # a foot that slides faster than the contact speed is no contact; a slower one skates more
    x2 = np.arange(T) * 0.004  # 0.4 m/s
    m2 = foot_contact(_foot_clip(np.full(T, 0.031), x2, fps), smap)
    assert m2["foot_skate_m"]["mean"] == pytest.approx(0.004, abs=1e-9) and m2["penetration_m"]["max"] == 0.0
    m3 = foot_contact(_foot_clip(np.full(T, 0.031), np.arange(T) * 0.006, fps), smap)
    assert m3["foot_skate_m"]["foot_frames"] == 0


# ------------------------------------------------------------------------ motion_source.bvh


CLIPS = [Path("mocap/walk.bvh"), SHARED / "animtk_brynmawr" / "AverageWalk_LOOP.bvh",
         SHARED / "cmu_maxfriendly_bvh11" / "131_01.bvh"]


def _bvhio_tree(path):
    import bvhio

    b = bvhio.readAsBvh(str(path))
    out = []

    def walk(j):
        out.append((j.Name, tuple(np.round(np.asarray(j.Offset, dtype=float), 6)), tuple(j.Channels),
                    tuple(c.Name for c in j.Children), tuple(np.round(np.asarray(j.EndSite, dtype=float), 6))))
        for c in j.Children:
            walk(c)
    walk(b.Root)
    return out, b


@pytest.mark.parametrize("clip_path", CLIPS, ids=[p.name for p in CLIPS])
def test_motion_source_keeps_the_input_hierarchy(tmp_path, walker, clip_path):
    import bvhio

    from diffwalk.learn.playback import make_playback
    from diffwalk.motion.axes import file_to_world
    from diffwalk.motion.bvh import read_bvh
    from diffwalk.motion.retarget import retarget
    from diffwalk.motion.rotations import quat_mul
    from diffwalk.motion.source_pass import foot_contact, source_motion, write_bvh_like

    if not clip_path.is_file():
        pytest.skip(f"{clip_path}: not here")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clip = read_bvh(clip_path)
    if clip.duration > 3.0:  # keep it quick: the first 3 s
        clip = clip.subclip(0, int(3.0 * clip.fps) + 1)
        src_path = tmp_path / "input.bvh"
        write_bvh_like(clip_path, clip, src_path)
        clip = read_bvh(src_path, units=clip.units_scale, up=clip.up_axis)
    else:
        src_path = clip_path
    ref = retarget(clip, walker).reference
    pb = make_playback(ref, walker, hz=HZ)
    # the simulated motion: the looped playback with every hinge moved a little (what a policy's
    # tracking error does); 2 s
    q = pb.q_numpy(int(2 * HZ) + 1)
    q[:, 7:] += 0.05 * np.sin(np.arange(len(q))[:, None] / 7.0 + np.arange(q.shape[1] - 7)[None])
    q[:, 7:] = np.clip(q[:, 7:], walker.dof_lower[6:], walker.dof_upper[6:])
    out, sm = source_motion(clip, walker, ref, q, HZ, cycle=pb.cycle, cycle_frames=pb.frames)
    path = write_bvh_like(src_path, out, tmp_path / "motion_source.bvh")
    # bvhio reads it with the input's hierarchy: names, offsets, channels and their order, end sites
    tree_in, b_in = _bvhio_tree(src_path)
    tree_out, b_out = _bvhio_tree(path)
    assert tree_out == tree_in
    assert b_out.FrameTime == b_in.FrameTime and b_out.FrameCount == out.frame_count
    assert out.frame_count == min(clip.frame_count, int(2.0 * clip.fps + 1e-9) + 1)
    # ... and its joint positions are ours
    P = out.world_positions()
    M = file_to_world(clip.up_axis)
    root = bvhio.readAsHierarchy(str(path))
    names = list(out.joint_names)
    err = 0.0
    for f in (0, out.frame_count // 2, out.frame_count - 1):
        root.loadPose(f)
        for joint, _, _ in root.layout():
            p = M @ (np.asarray(joint.PositionWorld, dtype=float) * clip.units_scale)
            err = max(err, float(np.abs(p - P[f, names.index(joint.Name)]).max()))
    assert err < 1e-5
    # our reader reads it back as written
    back = read_bvh(path, units=clip.units_scale, up=clip.up_axis)
    assert np.abs(back.world_positions() - P).max() < 1e-5
    # the feet are the simulated feet: ankles where the simulated ankles map to, foot joints
    # turned with the simulated feet
    Ps, Rs = forward_kinematics(walker, q)
    from diffwalk.motion.rotations import quat_from_matrix

    k = np.round(np.arange(out.frame_count) / clip.fps * HZ).astype(int)
    exact = np.abs(np.arange(out.frame_count) / clip.fps * HZ - k) < 1e-6
    W = out.world_rotations()
    for s in "lr":
        _, _, jf, _, bf = sm.legs[s]
        lift = sm.sim_depth(Ps[k[exact]], quat_from_matrix(Rs[k[exact]]), s) / sm.scale
        assert np.abs(P[exact, jf] - sm.to_clip(Ps[k[exact], bf]) - lift[:, None] * [0, 0, 1]).max() < 1e-6
        want = quat_mul(quat_from_matrix(Rs[k[exact], bf]), sm.align[jf])
        assert np.abs(np.abs(np.sum(W[exact, jf] * want, axis=-1)) - 1.0).max() < 1e-9
    # unmapped joints keep the clip's local rotations at the same phase (fingers, extra spine joints)
    from diffwalk.motion.source_pass import _interp_clip

    mapped = set(sm.pairs) | {sm.legs[s][i] for s in "lr" for i in range(3)} | {0}
    free = [j for j in range(clip.joint_count) if j not in mapped and not clip.end_sites[j]]
    if free:  # (mocap/walk.bvh has none: every joint of DeepMimic's skeleton is a part)
        L0, _ = _interp_clip(clip, np.array([pb.cycle[0] / ref.fps * clip.fps]))
        assert np.abs(np.abs(np.sum(out.local_rot[0, free] * L0[0, free], -1)) - 1).max() < 1e-9
    m_in, m_out = foot_contact(clip, sm), foot_contact(out, sm)
    assert m_in["frames"] == clip.frame_count and m_out["frames"] == out.frame_count
    assert np.isfinite(m_out["foot_skate_m"]["mean"]) and m_out["contact_frames"] > 0
    # the lift: the sole rests on the floor where the simulated foot was pressed into it
    depth = max(sm.sim_depth(Ps[k[exact]], quat_from_matrix(Rs[k[exact]]), s).max() for s in "lr") / sm.scale
    assert m_out["penetration_m"]["max"] < 1e-6
    unlifted, _ = source_motion(clip, walker, ref, q, HZ, cycle=pb.cycle, cycle_frames=pb.frames, smap=sm, lift=False)
    assert foot_contact(unlifted, sm)["penetration_m"]["max"] >= depth - 1e-9


def test_foot_lock_holds_standing_feet(walker):
    """step 4 on the walk's own playback, moved forward 1 mm per frame more (a standing foot that
    skates): wherever the lock is within its 3 cm, the lowest sphere of a foot in contact stays
    exactly where it was; no foot moves up or down, the upper body not at all"""
    from diffwalk.learn.playback import make_playback
    from diffwalk.motion.bvh import read_bvh
    from diffwalk.motion.retarget import retarget
    from diffwalk.motion.source_pass import (CONTACT_HEIGHT_M, CONTACT_SPEED_M_S, LOCK_MAX_M, _foot_points,
                                             foot_contact, lock_offsets, source_motion)

    clip = read_bvh("mocap/walk.bvh")
    ref = retarget(clip, walker).reference
    pb = make_playback(ref, walker, hz=HZ)
    q = pb.q_numpy(int(1.2 * HZ) + 1)
    q[:, 0] += 0.001 * clip.fps / HZ * np.arange(len(q))
    kw = dict(cycle=pb.cycle, cycle_frames=pb.frames)
    plain, sm = source_motion(clip, walker, ref, q, HZ, **kw)
    off = lock_offsets(plain, sm)
    locked, _ = source_motion(clip, walker, ref, q, HZ, smap=sm, ankle_offset=off, **kw)
    same, _ = source_motion(clip, walker, ref, q, HZ, smap=sm, foot_lock=True, **kw)
    np.testing.assert_allclose(same.world_positions(), locked.world_positions(), atol=1e-12)
    before, after = foot_contact(plain, sm), foot_contact(locked, sm)
    assert before["foot_skate_m"]["foot_frames"] > 10
    assert after["foot_skate_m"]["mean"] < 0.5 * before["foot_skate_m"]["mean"]
    assert after["penetration_m"]["max"] == pytest.approx(before["penetration_m"]["max"], abs=1e-6)
    held = 0
    for s in "lr":
        n = np.linalg.norm(off[s][:, :2], axis=-1)
        assert n.max() <= LOCK_MAX_M + 1e-12 and np.all(off[s][:, 2] == 0)
        jf = sm.legs[s][2]  # the ankle is moved by the offset and by nothing else
        d = locked.world_positions()[:, jf] - plain.world_positions()[:, jf]
        np.testing.assert_allclose(d, off[s], atol=1e-6)
        pts0, h0 = _foot_points(plain, sm, s)
        pts1, h1 = _foot_points(locked, sm, s)
        np.testing.assert_allclose(h1, h0, atol=1e-6)
        lo = np.argmin(h0, axis=1)
        for f in range(1, len(h0)):
            step = np.linalg.norm(pts0[f, lo[f], :2] - pts0[f - 1, lo[f], :2])
            if (h0[f].min() < CONTACT_HEIGHT_M and h0[f - 1].min() < CONTACT_HEIGHT_M
                    and step * clip.fps < CONTACT_SPEED_M_S and n[f] < LOCK_MAX_M - 1e-9):
                assert np.linalg.norm(pts1[f, lo[f], :2] - pts1[f - 1, lo[f], :2]) < 1e-6, (s, f)
                held += 1
    assert held > 10
    head = list(clip.joint_names).index("neck")  # the upper body is the simulated one, untouched
    np.testing.assert_allclose(locked.world_positions()[:, head], plain.world_positions()[:, head], atol=1e-9)


# ------------------------------------------------------------------------------- options


def test_video_options_reach_the_configuration():
    import argparse

    from diffwalk.learn.config import ConfigError, ImitateConfig
    from diffwalk.learn.imitate import add_arguments, resolve_config

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = resolve_config(parser.parse_args(["mocap/walk.bvh", "--video", "gif", "--camera", "fixed"]))
    assert (cfg.eval.video, cfg.eval.video_camera) == ("gif", "fixed")
    cfg = resolve_config(parser.parse_args(["mocap/walk.bvh"]))
    assert (cfg.eval.video, cfg.eval.video_camera, cfg.eval.video_seconds) == ("mp4", "follow", 10.0)
    assert resolve_config(parser.parse_args(["mocap/walk.bvh", "--video", "none"])).eval.video == "none"
    with pytest.raises(ConfigError, match="video"):
        ImitateConfig().override({"eval.video": "avi"})
    with pytest.raises(ConfigError, match="video_camera"):
        ImitateConfig().override({"eval.video_camera": "orbit"})
    with pytest.raises(SystemExit):
        parser.parse_args(["mocap/walk.bvh", "--video", "webm"])


def test_run_outputs_follow_the_options_and_never_lose_the_run(tmp_path, walker, capsys):
    from diffwalk.render.outputs import write_run_outputs

    q = _motion(walker, frames=16)
    traj = {"q": q, "q_ref": q}
    for video in ("none", "gif"):
        out = tmp_path / video
        out.mkdir()
        ev = types.SimpleNamespace(video=video, video_camera="fixed", video_seconds=0.2)
        res = write_run_outputs(ev, walker, None, None, "ref.npz", out, traj, HZ, title="t")
        names = sorted(p.name for p in out.iterdir())
        assert names == (["motion.glb"] if video == "none" else ["motion.glb", "preview.gif"])
        assert res["motion_source"] == {"skipped": "the clip is not a BVH file"}
        assert res["glb"]["frames"] == 16 and res["glb"]["wall_seconds"] > 0
    # a BVH clip without a playback: that output fails with one line and an entry, the others stay
    out = tmp_path / "broken"
    out.mkdir()
    ev = types.SimpleNamespace(video="none", video_camera="follow", video_seconds=1.0)
    res = write_run_outputs(ev, walker, None, None, "mocap/walk.bvh", out, traj, HZ, title="t")
    assert "error" in res["motion_source"] and (out / "motion.glb").is_file()
    assert "motion_source.bvh not written" in capsys.readouterr().err
