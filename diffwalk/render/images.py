"""Per-frame images of a run's motion: EXR (colour, depth, part id) and PNG, and ``render.json``.

Each stream (:class:`diffwalk.render.rundata.Stream`: the simulated motion, the reference) is
sampled at ``fps`` (frame k shows the stream's frame ``round(k * stream_fps / fps)``, as the
video does), cast by :class:`diffwalk.render.raycast.Raycaster` in batches of frames, and each
frame written by a pool of threads (EXR and PNG encoding release the GIL, and so does the Warp
launch that renders the next batch meanwhile). File names: ``frame_00000.exr`` / ``.png`` for
the motion, ``reference_00000.exr`` / ``.png`` for the reference, numbered by the frame index
at ``fps`` (``--frames 100:200`` writes ``frame_00100`` to ``frame_00199``).

Cameras (one orientation for the whole stream, the video's view: azimuth -75 degrees,
elevation 10 degrees, a vertical field of view of 35 degrees):

- ``follow``: aimed at the root's ground position at half the character's height, at the
  distance where the character's height fills about three quarters of the image;
- ``fixed``: aimed at the middle of the root's whole path (the whole stream, whatever
  ``--frames`` selects), far enough back that every root position, from the ground to the
  character's height, is in view; at least the follow camera's distance.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..character import Articulation, forward_kinematics
from .raycast import GROUND_ID, SKY_ID, Camera, Raycaster, Shapes, fit_distance, look_camera, view_axes

CAMERAS = ("follow", "fixed")
AZIMUTH_DEG, ELEVATION_DEG, FOV_Y_DEG = -75.0, 10.0, 35.0
FILL = 0.75
"""the share of the image's height the character's height fills (follow camera)"""
BATCH = 8
"""frames per launch"""
PREFIX = {"motion": "frame", "reference": "reference"}


def character_height(art: Articulation, shapes: Shapes) -> float:
    """the rest pose's height from its lowest to its highest shape point [m]"""
    pos, rot = forward_kinematics(art, art.rest_q()[None])
    centre, _ = shapes.world(pos, rot)
    r = shapes.bounding_radius
    return float((centre[0, :, 2] + r).max() - (centre[0, :, 2] - r).min())


def stream_camera(mode: str, roots: np.ndarray, height_m: float, size: tuple[int, int]) -> tuple[Camera, dict]:
    """the camera (one position per root (T, 3)) and its description for render.json"""
    if mode not in CAMERAS:
        raise ValueError(f"camera must be one of {', '.join(CAMERAS)}, got {mode!r}")
    aim_z = 0.5 * height_m
    base = (0.5 * height_m / FILL) / math.tan(math.radians(FOV_Y_DEG) / 2)
    if mode == "follow":
        targets = np.c_[roots[:, 0], roots[:, 1], np.full(len(roots), aim_z)]
        distance = base
    else:
        lo, hi = roots[:, :2].min(axis=0), roots[:, :2].max(axis=0)
        target = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), aim_z])
        pts = np.concatenate([np.c_[roots[:, :2], np.zeros(len(roots))],
                              np.c_[roots[:, :2], np.full(len(roots), height_m)]])
        R = view_axes(AZIMUTH_DEG, ELEVATION_DEG)
        distance = max(base, fit_distance(pts, target, size, fov_y_deg=FOV_Y_DEG, rotation=R))
        targets = np.tile(target, (len(roots), 1))
    cam = look_camera(targets, size, distance=distance, fov_y_deg=FOV_Y_DEG, azim_deg=AZIMUTH_DEG,
                      elev_deg=ELEVATION_DEG)
    info = {"mode": mode, "model": "pinhole",
            "convention": "OpenCV: camera x right, y down, z forward (the viewing axis); rotation maps camera "
                          "axes to the world (columns right, down, forward); pixel (u, v)'s centre is at "
                          "(u + 0.5, v + 0.5); world: Z up, metres",
            "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
            "fov_y_deg": FOV_Y_DEG, "azimuth_deg": AZIMUTH_DEG, "elevation_deg": ELEVATION_DEG,
            "distance_m": float(distance), "aim_height_m": aim_z, "rotation": cam.rotation.tolist()}
    return cam, info


def frame_picks(frame_count: int, stream_fps: float, fps: float) -> np.ndarray:
    """the stream frame shown at each output frame at ``fps``"""
    duration = (frame_count - 1) / stream_fps
    n = int(math.floor(duration * fps + 1e-9)) + 1
    return np.minimum(np.round(np.arange(n) * stream_fps / fps).astype(int), frame_count - 1)


class _Writer:
    """writes one frame's files (called from the pool's threads)"""

    def __init__(self, out: Path, art: Articulation, exr: bool, png: bool, compression: str):
        self.out, self.exr, self.png, self.compression = out, exr, png, compression
        self.parts = list(art.body_names)
        self.character = art.name
        self.seconds = 0.0
        self._lock = threading.Lock()

    def __call__(self, stream: str, index: int, time_s: float, cam: Camera, k: int, rgb, srgb, z, ids) -> None:
        from .exr import DEPTH_NOTE, write_exr, write_png

        t0 = time.perf_counter()
        name = f"{PREFIX[stream]}_{index:05d}"
        if self.exr:
            attrs = {"worldToCamera": cam.exr_world_to_camera(k), "diffwalk:partNames": self.parts,
                     "diffwalk:skyId": SKY_ID, "diffwalk:groundId": GROUND_ID, "diffwalk:frame": int(index),
                     "diffwalk:time": float(time_s), "diffwalk:stream": stream, "diffwalk:character": self.character,
                     "diffwalk:cameraK": np.array([cam.fx, cam.fy, cam.cx, cam.cy], dtype=np.float32),
                     "diffwalk:depth": DEPTH_NOTE}
            write_exr(self.out / f"{name}.exr", rgb, z, ids, attributes=attrs, compression=self.compression)
        if self.png:
            write_png(self.out / f"{name}.png", srgb)
        with self._lock:
            self.seconds += time.perf_counter() - t0


def render_streams(art: Articulation, streams, out: str | os.PathLike, *, size=(640, 360), camera: str = "follow",
                   fps: float | None = None, frames: tuple[int | None, int | None] = (None, None), exr: bool = True,
                   png: bool = True, compression: str = "zip", threads: int | None = None,
                   progress: bool = True) -> dict:
    """Render every stream's frames ``frames`` (a slice of the frames at ``fps``; default the
    motion's frame rate) into ``out`` (which must exist). Returns render.json's content (the
    caller writes it)."""
    from tqdm import tqdm

    out = Path(out)
    size = (int(size[0]), int(size[1]))
    shapes = Shapes.of(art)
    caster = Raycaster(shapes)
    height_m = character_height(art, shapes)
    fps = float(fps or streams[0].fps)
    threads = max(1, int(threads or os.cpu_count() or 1))
    writer = _Writer(out, art, exr, png, compression)
    plans = []
    for st in streams:
        picks = frame_picks(st.frame_count, st.fps, fps)
        cam, cam_info = stream_camera(camera, st.body_pos[:, 0], height_m, size)
        keep = np.arange(len(picks))[slice(*frames)]
        plans.append((st, picks, cam.take(picks), cam_info, keep))
    total = sum(len(p[4]) for p in plans)
    t_start, cast_s = time.perf_counter(), 0.0
    info_streams = []
    bar = tqdm(total=total, desc="rendering", unit="frame", leave=False, disable=not progress)
    with ThreadPoolExecutor(threads) as pool:
        slots: deque = deque()  # (buffers, their frames' writes), oldest first; reused when written

        def finish(slot) -> None:
            for fut in slot[1]:
                fut.result()
                bar.update(1)

        for st, picks, cam, cam_info, keep in plans:
            for b in range(0, len(keep), BATCH):
                ks = keep[b:b + BATCH]
                buf = None
                if len(slots) > 2 * threads:
                    buf = slots.popleft()
                    finish(buf)
                    buf = buf[0]
                sub = cam.take(ks)
                t0 = time.perf_counter()
                fr = caster.render(sub, st.body_pos[picks[ks]], st.body_rot[picks[ks]], out=buf)
                cast_s += time.perf_counter() - t0
                slots.append((fr, [pool.submit(writer, st.name, int(k), float(k / fps), sub, j, fr.rgb[j], fr.srgb[j],
                                               fr.z[j], fr.id[j]) for j, k in enumerate(ks)]))
            info_streams.append({
                "name": st.name, "source": st.source.name, "source_fps": st.fps, "source_frames": st.frame_count,
                "files": [f"{PREFIX[st.name]}_%05d.{ext}" for ext, on in (("exr", exr), ("png", png)) if on],
                "camera": cam_info, "frame_count": int(len(keep)),
                "frames": [{"index": int(k), "source_frame": int(picks[k]), "time_s": float(k / fps),
                            "camera_position": [float(v) for v in cam.positions[k]]} for k in keep]})
        while slots:
            finish(slots.popleft())
    bar.close()
    wall = time.perf_counter() - t_start
    return {"character": art.name, "size": list(size), "fps": fps, "camera": camera,
            "exr": {"compression": compression} if exr else None, "png": bool(png),
            "channels": {"R, G, B": "linear colour, half float (the PNG: the same colour sRGB-encoded, 8 bits)",
                         "Z": "depth [m] along the camera's viewing axis (distance from the image plane), float; "
                              "+inf: no surface (sky)",
                         "id": f"part (body) index into ids.parts, float; {SKY_ID}: sky, {GROUND_ID}: ground"},
            "ids": {"parts": list(art.body_names), "sky": SKY_ID, "ground": GROUND_ID},
            "streams": info_streams,
            "timings": {"frames": int(total), "wall_s": wall, "raycast_s": cast_s, "write_thread_s": writer.seconds,
                        "threads": threads, "frames_per_s": total / wall if wall > 0 else None}}
