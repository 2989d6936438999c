"""The outputs of an imitate run for the tools animators use: ``motion.glb``, ``preview.mp4``
(or ``preview.gif``) and ``motion_source.bvh``; each timed, none of them able to lose the run
(a failure is one line on stderr and an ``error`` entry in metrics.json's ``outputs``)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np


def _timed(what: str, fn, log) -> dict:
    t0 = time.perf_counter()
    try:
        info = fn() or {}
    except Exception as e:  # noqa: BLE001 - an output that fails must not lose the trained run
        from ..rundir import error_line

        log(f"diffwalk imitate: warning: {what} not written ({type(e).__name__}: {error_line(e)})")
        info = {"error": f"{type(e).__name__}: {error_line(e)}"}
    info["wall_seconds"] = time.perf_counter() - t0
    return info


def terrain_mesh(terrain, q: np.ndarray, margin: float = 3.0):
    """(vertices, faces) of a terrain (``diffwalk.sim.terrain.Terrain``) around the root path of
    q (nf, nq), ``margin`` [m] beyond it, for the GLB"""
    lo, hi = q[:, :2].min(0) - margin, q[:, :2].max(0) + margin
    mesh = terrain.mesh(bounds=(lo[0], hi[0], lo[1], hi[1]))
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def write_run_outputs(ev, art, pb, ref, clip_path: str, out: Path, traj: dict, hz: float, title: str,
                      log=None, terrain=None) -> dict:
    """Write the GLB, the video (``ev.video``: mp4, gif or none; ``ev.video_camera``;
    ``ev.video_seconds``) and, for a BVH clip, the physics pass on the clip's skeleton, from the
    primary method's test trajectory ``traj`` (``q``, ``q_ref`` at ``hz``). ``terrain``: the
    ground the trajectory was simulated on (a Terrain, or a list of them: the first, on which
    the test's first start walked), a mesh in the GLB. Returns what metrics.json keeps under
    ``outputs``."""
    from .glb import write_glb
    from .video import render_video

    log = log or (lambda s: print(s, file=sys.stderr))
    q, q_ref = np.asarray(traj["q"]), np.asarray(traj["q_ref"])
    res: dict = {}
    if isinstance(terrain, (list, tuple)):
        terrain = terrain[0] if terrain else None
    res["glb"] = _timed("motion.glb", lambda: {"file": write_glb(
        art, q, out / "motion.glb", hz=hz, q_ref=q_ref, title=title,
        terrain=None if terrain is None else terrain_mesh(terrain, np.concatenate([q, q_ref]))).name,
        "frames": int(len(q)), **({"terrain": terrain.source} if terrain is not None else {})}, log)
    if ev.video != "none":
        name = f"preview.{ev.video}"
        res["video"] = _timed(name, lambda: {**render_video(art, q, q_ref, out / name, hz=hz, camera=ev.video_camera,
                                                            seconds=ev.video_seconds, fmt=ev.video, title=title,
                                                            **({"fps": 15.0, "size": (480, 272)}
                                                               if ev.video == "gif" else {})),
                                             "path": name}, log)
    if Path(clip_path).suffix.lower() == ".bvh":
        from ..motion.source_pass import write_source_bvh

        res["motion_source"] = _timed("motion_source.bvh", lambda: write_source_bvh(
            clip_path, art, ref, q, hz, out / "motion_source.bvh", cycle=tuple(pb.cycle), cycle_frames=pb.frames,
            once=pb.once), log)
    else:
        res["motion_source"] = {"skipped": "the clip is not a BVH file"}
    res["wall_seconds"] = sum(v.get("wall_seconds", 0.0) for v in res.values() if isinstance(v, dict))
    res["glb_video_wall_seconds"] = sum(res[k].get("wall_seconds", 0.0) for k in ("glb", "video") if k in res)
    return res
