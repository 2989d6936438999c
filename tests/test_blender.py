"""Blender as the real client of a run's ``motion.bvh`` and ``motion.glb`` (slow: the first run
installs Blender's Python module, ``bpy`` from PyPI, about 400 MB, into a cache directory
outside the venv).

Blender's own importers read the files; the joint hierarchy, the frame count and the frame
rate are as written, and every joint's world position at sampled frames equals ours within
1 mm (BVH: the bone heads; GLB: the body nodes of both characters).

The files are written by the writers ``diffwalk imitate`` uses (``write_bvh`` of
``clip_from_trajectory``, ``write_glb``) from a short motion of the walker; with
``DIFFWALK_BLENDER_RUN=RUN_DIR`` a real run directory's files are checked instead (ours: the
BVH as our reader reads it, the GLB as pygltflib reads it).

``bpy`` 5.0.1 is built for CPython 3.11 only: the test uses this interpreter when it is 3.11,
else ``python3.11`` on the PATH, else it is skipped. Cache: ``DIFFWALK_BPY_DIR`` (default
``~/.cache/diffwalk/bpy-5.0.1``).
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BPY_VERSION = "5.0.1"
HZ = 75
TOL_M = 1e-3
B_GLTF_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _python311() -> str | None:
    if sys.version_info[:2] == (3, 11):
        return sys.executable
    return shutil.which("python3.11")


def _bpy_site(python: str) -> Path:
    site = Path(os.environ.get("DIFFWALK_BPY_DIR", Path.home() / ".cache" / "diffwalk" / f"bpy-{BPY_VERSION}"))
    if not (site / "bpy").is_dir():
        site.parent.mkdir(parents=True, exist_ok=True)
        r = subprocess.run([python, "-m", "pip", "install", "-q", "--target", str(site), f"bpy=={BPY_VERSION}"],
                           capture_output=True, text=True, timeout=3600)
        if r.returncode != 0:
            pytest.skip(f"bpy {BPY_VERSION} could not be installed: {r.stderr.strip().splitlines()[-1:]}")
    return site


def _blender(bvh: Path, glb: Path, frames: list[int]) -> dict:
    python = _python311()
    if python is None:
        pytest.skip("bpy 5.0.1 needs CPython 3.11, and there is none")
    site = _bpy_site(python)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = str(site)
    script = Path(__file__).with_name("blender_check.py")
    r = subprocess.run([python, "-S", str(script), str(bvh), str(glb), str(HZ), *map(str, frames)],
                       capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _blender_to_world(p) -> np.ndarray:
    """a BVH bone head in Blender (Y-up file imported with -Z forward: b = (w_y, -w_x, w_z)) to
    diffwalk's world"""
    b = np.asarray(p, dtype=float)
    return np.array([-b[1], b[0], b[2]])


def _motion(tmp_path):
    """a short walker motion (hinges swinging within their limits, the root walking and
    turning) written as imitate writes it; (run dir, q, q_ref)"""
    from diffwalk.character import load_character
    from diffwalk.motion.bvh import write_bvh
    from diffwalk.render.glb import write_glb
    from diffwalk.sim.export import clip_from_trajectory

    art = load_character("walker")
    t = np.arange(2 * HZ + 1) / HZ
    q = np.tile(art.rest_q(), (len(t), 1))
    q[:, 0], q[:, 1] = 1.1 * t, 0.2 * np.sin(t)
    yaw = 0.4 * np.sin(1.5 * t)
    q[:, 3:7] = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    rng = np.random.default_rng(3)
    lo, hi = art.dof_lower[6:], art.dof_upper[6:]
    mid, amp = 0.5 * (lo + hi), 0.45 * (hi - lo)
    q[:, 7:] = mid + amp * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.5, 1.5, len(lo)) + rng.uniform(0, 6, len(lo)))
    q_ref = q.copy()
    q_ref[:, 7:] = mid + 0.5 * amp * np.sin(2 * np.pi * t[:, None] + 1.0)
    write_bvh(clip_from_trajectory(art, q, HZ, source="test"), tmp_path / "motion.bvh")
    write_glb(art, q, tmp_path / "motion.glb", hz=HZ, q_ref=q_ref)
    return art, q, q_ref


@pytest.mark.slow
def test_blender_reads_bvh_and_glb_as_written(tmp_path):
    from diffwalk.motion.bvh import read_bvh
    from diffwalk.render.glb import read_glb_poses

    run = os.environ.get("DIFFWALK_BLENDER_RUN")
    if run:
        run = Path(run)
    else:
        run = tmp_path
        art, q, q_ref = _motion(run)
    clip = read_bvh(run / "motion.bvh", units="cm", up="y")  # as imitate writes it (a fallen body fools the guess)
    ours = clip.world_positions()  # (nf, nj, 3): the body origins as written
    names = list(clip.joint_names)
    glb_ours = read_glb_poses(run / "motion.glb")
    if not os.environ.get("DIFFWALK_BLENDER_RUN"):
        from diffwalk.character import forward_kinematics

        P, _ = forward_kinematics(art, q)
        assert np.abs(ours - P).max() < 1e-5  # our own reader: the BVH is the motion
        Pr, _ = forward_kinematics(art, q_ref)
        assert np.abs(glb_ours["simulated"]["pos"] - P).max() < 1e-5
        assert np.abs(glb_ours["reference"]["pos"] - (Pr + [0.0, 1.0, 0.0])).max() < 1e-5
    nf = clip.frame_count
    frames = sorted({0, 1, nf // 3, nf // 2, nf - 2, nf - 1})
    got = _blender(run / "motion.bvh", run / "motion.glb", frames)

    # BVH: hierarchy, frame count, frame rate, joint positions
    b = got["bvh"]
    bones = {n: p for n, p in b["bones"]}
    assert set(bones) == set(names)
    for j, n in enumerate(names):
        assert bones[n] == (names[clip.parents[j]] if clip.parents[j] >= 0 else None), n
    assert b["frame_end"] - b["frame_start"] + 1 == nf
    assert b["fps"] == pytest.approx(clip.fps, rel=1e-4)
    err_bvh = max(np.linalg.norm(_blender_to_world(b["heads"][str(f)][n]) - ours[f, j])
                  for f in frames for j, n in enumerate(names))
    # GLB: the node tree, one key per frame, body nodes of both characters
    g = got["glb"]
    parent = {n: p for n, p, _ in g["objects"]}
    err_glb = 0.0
    for cname, pre in (("simulated", "sim_"), ("reference", "ref_")):
        c = glb_ours[cname]
        assert parent[pre + names[0]] == cname
        for j, n in enumerate(names):
            p = clip.parents[j]
            assert parent[pre + n] == (cname if p < 0 else pre + names[p])
        assert g["key_counts"][pre + names[0]] == nf
        for f in frames:
            for k, n in enumerate(c["names"]):
                pos, rot = g["pose"][str(f)][pre + n]
                err_glb = max(err_glb, float(np.linalg.norm(np.asarray(pos) - c["pos"][f, k])))
                # Blender turns the glTF's mesh data from Y up to Z up too: an object's frame is
                # the body's turned by B^-1 (B: glTF axes to Blender's, (x, y, z) -> (x, -z, y))
                assert np.abs(np.asarray(rot) @ B_GLTF_TO_BLENDER - c["rot"][f, k]).max() < 1e-4
        if cname == "simulated":
            idx = [names.index(n) for n in c["names"]]
            assert np.abs(c["pos"][frames][:, np.arange(len(idx))] - ours[frames][:, idx]).max() < 1e-5
    print(f"Blender vs ours: BVH joints {err_bvh * 1e3:.4f} mm, GLB body nodes {err_glb * 1e3:.4f} mm "
          f"(max over {len(frames)} frames)")
    assert err_bvh < TOL_M
    assert err_glb < TOL_M
