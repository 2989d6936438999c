"""Images of the character by ray casting its shapes in one Warp kernel: colour, depth, part id.

Every pixel casts one ray (through the pixel's centre, no antialiasing: depth and id are
one sample) from a pinhole camera against the character's shapes -- capsules, spheres and
boxes, each intersected exactly in the shape's own frame in float64 -- and the ground plane
``z = 0`` (diffwalk's world: Z up). The nearest hit gives

- ``rgb``: linear colour, float16 -- the part's colour with Lambert shading under one
  directional light plus ambient; the ground a checkerboard of 0.5 m squares (the travel is
  visible), fading into the sky colour with depth; the sky a constant colour;
- ``srgb``: the same colour sRGB-encoded to 8 bits (a 16384-entry table), for PNG;
- ``z``: depth in metres, float32, along the camera's viewing axis (Z-depth, as Nuke and
  Blender expect: the distance from the camera's image plane, not along the ray);
  ``+inf`` where the ray hits nothing (sky);
- ``id``: the hit shape's body index into ``Articulation.body_names`` (0, 1, ...), float32;
  :data:`SKY_ID` (-1) for the sky and :data:`GROUND_ID` (-2) for the ground.

Camera (:class:`Camera`): OpenCV's convention -- camera axes x right, y down, z forward (the
viewing axis); ``rotation`` maps camera axes to the world (its columns are right, down and
forward in world coordinates); pixel ``(u, v)``'s centre is at ``(u + 0.5, v + 0.5)``, and its
ray runs along ``rotation @ ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)``.

Speed: one launch renders a batch of frames (``dim = frames x height x width``; a Warp CPU
launch runs on one thread and releases the GIL, so file writing proceeds beside it). Per frame
and shape a conservative screen rectangle (the exact projection of the shape's bounding
sphere) is computed in numpy; a pixel tests only the shapes whose rectangle holds it, and a
pixel outside every rectangle only the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..character import Articulation
from ..character.articulation import GEOM_BOX, GEOM_CAPSULE, GEOM_SPHERE, quat_to_matrix

SKY_ID = -1
"""id of pixels whose ray hits nothing"""
GROUND_ID = -2
"""id of pixels whose ray hits the ground plane"""
CHECKER_M = 0.5
"""side of the ground's checkerboard squares [m]"""
SKY_RGB = (0.62, 0.74, 0.88)
"""linear colour of the sky"""
GROUND_RGB = ((0.50, 0.50, 0.48), (0.34, 0.34, 0.33))
"""linear colours of the ground's two kinds of squares"""
LIGHT_DIR = (0.35, -0.55, 0.76)
"""towards the light, world frame (from above, on the default camera's side)"""
AMBIENT = 0.30
FOG_M = 40.0
"""the ground's colour c at depth z is ``w c + (1 - w) sky`` with ``w = 1 / (1 + z / FOG_M)``"""
PALETTE = ((0.90, 0.35, 0.05), (0.10, 0.35, 0.75), (0.15, 0.60, 0.20), (0.80, 0.10, 0.12),
           (0.50, 0.25, 0.70), (0.55, 0.30, 0.15), (0.85, 0.40, 0.65), (0.45, 0.45, 0.45),
           (0.65, 0.65, 0.10), (0.05, 0.65, 0.70), (1.00, 0.62, 0.25), (0.45, 0.65, 0.95))
"""per part (body index modulo its length) a linear colour"""
LUT_SIZE = 16384

_INF = float("inf")


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """sRGB transfer of linear values in [0, 1] (clipped): float in [0, 1]"""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def _srgb_lut() -> np.ndarray:
    return np.round(255.0 * srgb_encode(np.arange(LUT_SIZE) / (LUT_SIZE - 1))).astype(np.uint8)


# ------------------------------------------------------------------------------------ shapes


@dataclass(frozen=True)
class Shapes:
    """the character's shapes in their bodies' frames"""

    kind: np.ndarray
    """(S,) GEOM_CAPSULE, GEOM_SPHERE or GEOM_BOX"""
    body: np.ndarray
    """(S,) body index (the part id)"""
    size: np.ndarray
    """(S, 3): capsule (radius, half length of the segment along local z, -), sphere (radius,
    -, -), box half extents"""
    local_pos: np.ndarray
    """(S, 3) centre in the body frame"""
    local_rot: np.ndarray
    """(S, 3, 3) shape frame to body frame"""
    color: np.ndarray
    """(S, 3) linear colour"""
    part_names: tuple[str, ...]
    """the character's body names: id -> name"""

    @classmethod
    def of(cls, art: Articulation) -> "Shapes":
        S = art.geom_count
        body = np.asarray(art.geom_body[:S], dtype=np.int32)
        return cls(kind=np.asarray(art.geom_type[:S], dtype=np.int32), body=body,
                   size=np.asarray(art.geom_size[:S], dtype=np.float64).reshape(S, 3),
                   local_pos=np.asarray(art.geom_pos[:S], dtype=np.float64).reshape(S, 3),
                   local_rot=np.array([quat_to_matrix(art.geom_quat[g]) for g in range(S)]).reshape(S, 3, 3),
                   color=np.array([PALETTE[b % len(PALETTE)] for b in body], dtype=np.float32).reshape(S, 3),
                   part_names=tuple(art.body_names))

    @property
    def bounding_radius(self) -> np.ndarray:
        """(S,) radius of a sphere about each shape's centre that holds the shape"""
        r = np.where(self.kind == GEOM_CAPSULE, self.size[:, 0] + self.size[:, 1], self.size[:, 0])
        return np.where(self.kind == GEOM_BOX, np.linalg.norm(self.size, axis=1), r)

    def world(self, body_pos: np.ndarray, body_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """per frame the shapes' centres (F, S, 3) and rotations (F, S, 3, 3) in the world from
        the body frames (F, nb, 3), (F, nb, 3, 3)"""
        Rb = body_rot[:, self.body]
        centre = body_pos[:, self.body] + np.einsum("fsij,sj->fsi", Rb, self.local_pos)
        return centre, np.einsum("fsij,sjk->fsik", Rb, self.local_rot)


# ------------------------------------------------------------------------------------ camera


@dataclass(frozen=True)
class Camera:
    """a pinhole camera per frame (one orientation and intrinsics, a position per frame)"""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    rotation: np.ndarray
    """(3, 3) camera axes (x right, y down, z forward) to world: columns right, down, forward"""
    positions: np.ndarray
    """(F, 3) camera centre per frame [m]"""

    @property
    def fov_y_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.fy))

    def world_to_camera(self, frame: int) -> np.ndarray:
        """4x4 matrix (column vectors, OpenCV axes): ``p_cam = M @ [p_world, 1]``"""
        M = np.eye(4)
        M[:3, :3] = self.rotation.T
        M[:3, 3] = -self.rotation.T @ self.positions[frame]
        return M

    def exr_world_to_camera(self, frame: int) -> np.ndarray:
        """OpenEXR's standard ``worldToCamera`` (Imath row vectors ``p_cam = p_world * M``;
        camera space x right, y up, z along the view)"""
        flip = np.diag([1.0, -1.0, 1.0, 1.0])  # OpenCV's y down -> up
        return (flip @ self.world_to_camera(frame)).T.astype(np.float32)

    def take(self, frames) -> "Camera":
        return Camera(self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.rotation,
                      self.positions[frames])


def view_axes(azim_deg: float, elev_deg: float) -> np.ndarray:
    """the camera rotation (columns right, down, forward) of a camera looking at its target
    from azimuth/elevation (degrees; the video's view: -75, 10)"""
    a, e = math.radians(azim_deg), math.radians(elev_deg)
    to_camera = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    forward = -to_camera
    right = np.array([-math.sin(a), math.cos(a), 0.0])
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def look_camera(targets: np.ndarray, size: tuple[int, int], *, distance: float, fov_y_deg: float = 35.0,
                azim_deg: float = -75.0, elev_deg: float = 10.0) -> Camera:
    """cameras ``distance`` from each target (F, 3) along the view direction"""
    w, h = (int(v) for v in size)
    R = view_axes(azim_deg, elev_deg)
    f = 0.5 * h / math.tan(math.radians(fov_y_deg) / 2)
    pos = np.atleast_2d(np.asarray(targets, dtype=float)) - distance * R[:, 2][None]
    return Camera(w, h, f, f, 0.5 * w, 0.5 * h, R, pos)


def fit_distance(points: np.ndarray, target: np.ndarray, size: tuple[int, int], *, fov_y_deg: float,
                 rotation: np.ndarray, margin: float = 0.9) -> float:
    """the least distance from ``target`` at which a camera of ``rotation`` sees every point
    (n, 3) within ``margin`` of the image's half width and height"""
    w, h = size
    ty = margin * math.tan(math.radians(fov_y_deg) / 2)
    tx = ty * w / h
    p = (np.atleast_2d(points) - target) @ rotation  # camera-axes coordinates, camera at the target
    need = np.maximum(np.abs(p[:, 0]) / tx, np.abs(p[:, 1]) / ty) - p[:, 2]
    return float(need.max(initial=0.0))


# ----------------------------------------------------------------------------------- culling


def screen_rects(camera: Camera, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(F, S, 4) int32 pixel rectangles (u0, v0, u1, v1, inclusive) that hold the projection of
    spheres (F, S, 3) of ``radius`` (S,); empty (u0 > u1) for spheres behind the camera, the
    whole image for spheres about the camera"""
    rel = centre - camera.positions[:, None]
    pc = rel @ camera.rotation  # (F, S, 3) in camera axes
    d_x = np.hypot(pc[..., 0], pc[..., 2])
    d_y = np.hypot(pc[..., 1], pc[..., 2])
    r = np.broadcast_to(radius, pc.shape[:2]) * 1.0001 + 1e-9
    out = np.empty(pc.shape[:2] + (4,), dtype=np.int64)
    W, H = camera.width, camera.height
    for k, (axis, dist, f, c, n) in enumerate(((0, d_x, camera.fx, camera.cx, W), (1, d_y, camera.fy, camera.cy, H))):
        theta = np.arctan2(pc[..., axis], pc[..., 2])
        alpha = np.arcsin(np.clip(r / np.maximum(dist, 1e-300), 0.0, 1.0))
        lo_a, hi_a = theta - alpha, theta + alpha
        big = np.pi / 2 - 1e-9
        lo = np.where(lo_a <= -big, -np.inf, np.tan(np.clip(lo_a, -big, big)))
        hi = np.where(hi_a >= big, np.inf, np.tan(np.clip(hi_a, -big, big)))
        lo_px = np.floor(np.clip(f * lo + c - 0.5, -1.0, n + 1.0)) - 1
        hi_px = np.ceil(np.clip(f * hi + c - 0.5, -2.0, n + 1.0)) + 1
        inside = r >= np.sqrt(pc[..., 0] ** 2 + pc[..., 1] ** 2 + pc[..., 2] ** 2)
        behind = (hi_a <= -big) | (lo_a >= big) | (np.abs(theta) > np.pi / 2 + alpha)
        lo_px = np.where(inside, 0, lo_px)
        hi_px = np.where(inside, n - 1, hi_px)
        lo_px, hi_px = np.where(behind & ~inside, n, lo_px), np.where(behind & ~inside, -1, hi_px)
        out[..., k] = np.clip(lo_px, 0, n)
        out[..., k + 2] = np.clip(hi_px, -1, n - 1)
    return out.astype(np.int32)


def union_rects(rects: np.ndarray) -> np.ndarray:
    """(F, 4) the rectangle around every non-empty rectangle of a frame (F, S, 4)"""
    empty = (rects[..., 0] > rects[..., 2]) | (rects[..., 1] > rects[..., 3])
    big = np.iinfo(np.int32).max
    lo = np.where(empty[..., None], big, rects[..., :2]).min(axis=1)
    hi = np.where(empty[..., None], -1, rects[..., 2:]).max(axis=1)
    return np.concatenate([lo, hi], axis=1).astype(np.int32)


# ----------------------------------------------------------------------------------- kernel

wp.set_module_options({"enable_backward": False})

_F64_ZERO = wp.constant(wp.float64(0.0))
_F64_ONE = wp.constant(wp.float64(1.0))
_F64_HALF = wp.constant(wp.float64(0.5))
_F64_NO_HIT = wp.constant(wp.float64(-1.0))
_SKY = wp.constant(wp.vec3(*SKY_RGB))
_GROUND_A = wp.constant(wp.vec3(*GROUND_RGB[0]))
_GROUND_B = wp.constant(wp.vec3(*GROUND_RGB[1]))


@wp.func
def _hit_sphere(o: wp.vec3d, d: wp.vec3d, r: wp.float64) -> wp.float64:
    """distance along the unit ray o + t d (o relative to the centre) to a sphere's surface
    where the ray enters it; -1 for a miss, a sphere behind or around the origin"""
    b = wp.dot(o, d)
    c = wp.dot(o, o) - r * r
    if c <= _F64_ZERO or b >= _F64_ZERO:
        return _F64_NO_HIT
    f = o - b * d  # the ray's closest point to the centre (no cancellation at grazing rays)
    disc = r * r - wp.dot(f, f)
    if disc < _F64_ZERO:
        return _F64_NO_HIT
    return c / (-b + wp.sqrt(disc))  # = -b - sqrt(disc), stably


@wp.func
def _hit_capsule(o: wp.vec3d, d: wp.vec3d, r: wp.float64, h: wp.float64) -> wp.float64:
    """the same for a capsule: the segment z in [-h, h] on the local z axis, radius r (the
    nearest entry into the cylinder's side within the segment or either end's sphere)"""
    best = _F64_NO_HIT
    a = d[0] * d[0] + d[1] * d[1]
    if a > wp.float64(1e-14):
        b = o[0] * d[0] + o[1] * d[1]
        c = o[0] * o[0] + o[1] * o[1] - r * r
        if c > _F64_ZERO and b < _F64_ZERO:
            disc = b * b - a * c
            if disc >= _F64_ZERO:
                t = c / (-b + wp.sqrt(disc))
                z = o[2] + t * d[2]
                if z >= -h and z <= h:
                    best = t
    for k in range(2):
        s = wp.float64(2 * k - 1) * h
        t = _hit_sphere(wp.vec3d(o[0], o[1], o[2] - s), d, r)
        if t > _F64_ZERO and (best < _F64_ZERO or t < best):
            best = t
    return best


@wp.func
def _hit_box(o: wp.vec3d, d: wp.vec3d, e: wp.vec3d) -> wp.float64:
    """the same for a box of half extents e about the origin (slabs)"""
    t_near = wp.float64(-1e300)
    t_far = wp.float64(1e300)
    for i in range(3):
        if wp.abs(d[i]) < wp.float64(1e-15):
            if wp.abs(o[i]) > e[i]:
                return _F64_NO_HIT
        else:
            t1 = (-e[i] - o[i]) / d[i]
            t2 = (e[i] - o[i]) / d[i]
            t_near = wp.max(t_near, wp.min(t1, t2))
            t_far = wp.min(t_far, wp.max(t1, t2))
    if t_near > t_far or t_near <= _F64_ZERO:
        return _F64_NO_HIT
    return t_near


@wp.func
def _hit(kind: int, o: wp.vec3d, d: wp.vec3d, size: wp.vec3d) -> wp.float64:
    if kind == GEOM_CAPSULE:
        return _hit_capsule(o, d, size[0], size[1])
    if kind == GEOM_SPHERE:
        return _hit_sphere(o, d, size[0])
    return _hit_box(o, d, size)


@wp.func
def _normal(kind: int, p: wp.vec3d, size: wp.vec3d) -> wp.vec3d:
    """outward unit normal at the surface point p (shape frame)"""
    if kind == GEOM_CAPSULE:
        z = wp.clamp(p[2], -size[1], size[1])
        return wp.normalize(wp.vec3d(p[0], p[1], p[2] - z))
    if kind == GEOM_SPHERE:
        return wp.normalize(p)
    ax = 0
    best = wp.abs(p[0]) / size[0]
    for i in range(1, 3):
        v = wp.abs(p[i]) / size[i]
        if v > best:
            best = v
            ax = i
    n = wp.vec3d(_F64_ZERO, _F64_ZERO, _F64_ZERO)
    n[ax] = wp.sign(p[ax])
    return n


@wp.func
def _shade(c: wp.vec3, n: wp.vec3d, light: wp.vec3d) -> wp.vec3:
    lam = wp.float32(wp.max(wp.dot(n, light), _F64_ZERO))
    return c * (AMBIENT + (1.0 - AMBIENT) * lam)


@wp.func
def _nearest_shape(f: int, u: int, v: int, d: wp.vec3d, kinds: wp.array(dtype=int),
                   sizes: wp.array(dtype=wp.vec3d), origins: wp.array2d(dtype=wp.vec3d),
                   rots: wp.array2d(dtype=wp.mat33d), rects: wp.array2d(dtype=wp.vec4i)) -> wp.vec2d:
    """(distance, shape index) of the nearest shape along the ray whose rectangle holds the
    pixel (u, v); (1e300, -1) for none"""
    best = wp.float64(1e300)
    hit = int(-1)
    for s in range(kinds.shape[0]):
        r = rects[f, s]
        if u >= r[0] and u <= r[2] and v >= r[1] and v <= r[3]:
            t = _hit(kinds[s], origins[f, s], wp.transpose(rots[f, s]) * d, sizes[s])
            if t > _F64_ZERO and t < best:
                best = t
                hit = s
    return wp.vec2d(best, wp.float64(hit))


@wp.func
def _ground_color(p: wp.vec3d, dist: wp.float64, lit_a: wp.vec3, lit_b: wp.vec3) -> wp.vec3:
    """the checkerboard (its two lit colours) at the ground point p at depth dist, fading into
    the sky"""
    odd = (int(wp.floor(p[0] / wp.float64(CHECKER_M))) + int(wp.floor(p[1] / wp.float64(CHECKER_M)))) & 1
    lit = lit_a
    if odd == 1:
        lit = lit_b
    fog = wp.float32(_F64_ONE / (_F64_ONE + dist / wp.float64(FOG_M)))
    return fog * lit + (1.0 - fog) * _SKY


@wp.func
def _shape_color(t: wp.float64, d: wp.vec3d, kind: int, size: wp.vec3d, origin: wp.vec3d, R: wp.mat33d,
                 c: wp.vec3, light: wp.vec3d) -> wp.vec3:
    """the shape's colour, lit, at the point t d from the camera (d: world; origin: the camera
    in the shape's frame)"""
    p = origin + t * (wp.transpose(R) * d)  # in the shape's frame
    return _shade(c, R * _normal(kind, p, size), light)


@wp.func
def _write(tid: int, col: wp.vec3, z: wp.float32, pid: wp.float32, lut: wp.array(dtype=wp.uint8),
           rgb: wp.array(dtype=wp.vec3h), srgb: wp.array2d(dtype=wp.uint8), depth: wp.array(dtype=wp.float32),
           ids: wp.array(dtype=wp.float32)):
    depth[tid] = z
    ids[tid] = pid
    rgb[tid] = wp.vec3h(wp.float16(col[0]), wp.float16(col[1]), wp.float16(col[2]))
    top = float(LUT_SIZE - 1)
    for k in range(3):
        srgb[tid, k] = lut[int(wp.clamp(col[k], 0.0, 1.0) * top + 0.5)]


@wp.kernel
def raycast_kernel(width: int, height: int, cam_pos: wp.array(dtype=wp.vec3d), cam_rot: wp.mat33d,
                   intr: wp.vec4d, kinds: wp.array(dtype=int), parts: wp.array(dtype=int),
                   sizes: wp.array(dtype=wp.vec3d), colors: wp.array(dtype=wp.vec3),
                   origins: wp.array2d(dtype=wp.vec3d), rots: wp.array2d(dtype=wp.mat33d),
                   rects: wp.array2d(dtype=wp.vec4i), frame_rects: wp.array(dtype=wp.vec4i),
                   light: wp.vec3d, ground: int, lit_a: wp.vec3, lit_b: wp.vec3, lut: wp.array(dtype=wp.uint8),
                   rgb: wp.array(dtype=wp.vec3h), srgb: wp.array2d(dtype=wp.uint8),
                   depth: wp.array(dtype=wp.float32), ids: wp.array(dtype=wp.float32)):
    """one image row of one frame per thread (frame = row // height): per pixel the nearest of
    the shapes whose screen rectangle holds it and the ground; its colour, depth and id"""
    row = wp.tid()  # one image row per thread: a CPU launch's per-thread costs count once per row
    f = row // height
    v = row - f * height
    o = cam_pos[f]
    fr = frame_rects[f]
    rows_ok = v >= fr[1] and v <= fr[3]
    # the ray through pixel (u, v): e = cam_rot ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1); its
    # component along the viewing axis is 1, so o + z e is the point at depth z
    right = wp.vec3d(cam_rot[0, 0], cam_rot[1, 0], cam_rot[2, 0]) / intr[0]
    e0 = cam_rot * wp.vec3d((_F64_HALF - intr[2]) / intr[0], (wp.float64(v) + _F64_HALF - intr[3]) / intr[1], _F64_ONE)
    for u in range(width):
        tid = row * width + u
        e = e0 + wp.float64(u) * right
        z = wp.float64(1e300)  # depth of the nearest hit
        hit = int(-1)
        if rows_ok and u >= fr[0] and u <= fr[2]:
            n = wp.length(e)
            th = _nearest_shape(f, u, v, e / n, kinds, sizes, origins, rots, rects)
            z = th[0] / n  # ray distance / |e|
            hit = int(th[1])
        if ground != 0 and e[2] < _F64_ZERO and o[2] > _F64_ZERO:
            zg = -o[2] / e[2]
            if zg < z:
                z = zg
                hit = -2
        if hit == -1:
            _write(tid, _SKY, wp.float32(wp.inf), wp.float32(SKY_ID), lut, rgb, srgb, depth, ids)
        elif hit == -2:
            _write(tid, _ground_color(o + z * e, z, lit_a, lit_b), wp.float32(z), wp.float32(GROUND_ID), lut, rgb,
                   srgb, depth, ids)
        else:
            col = _shape_color(z, e, kinds[hit], sizes[hit], origins[f, hit], rots[f, hit], colors[hit], light)
            _write(tid, col, wp.float32(z), wp.float32(parts[hit]), lut, rgb, srgb, depth, ids)


# ---------------------------------------------------------------------------------- frames


@dataclass
class Frames:
    """a batch of rendered frames (F, H, W, ...) as numpy arrays"""

    rgb: np.ndarray
    """(F, H, W, 3) float16, linear"""
    srgb: np.ndarray
    """(F, H, W, 3) uint8, sRGB"""
    z: np.ndarray
    """(F, H, W) float32 [m], +inf: sky"""
    id: np.ndarray
    """(F, H, W) float32: body index, SKY_ID, GROUND_ID"""

    @classmethod
    def empty(cls, frames: int, width: int, height: int) -> "Frames":
        """buffers to render into (reusing them spares the operating system's page faults of
        fresh memory at every batch)"""
        shape = (frames, height, width)
        return cls(rgb=np.empty(shape + (3,), np.float16), srgb=np.empty(shape + (3,), np.uint8),
                   z=np.empty(shape, np.float32), id=np.empty(shape, np.float32))

    def matches(self, frames: int, width: int, height: int) -> bool:
        return self.z.shape == (frames, height, width)


class Raycaster:
    """renders a character's shapes (:class:`Shapes`) and the ground for batches of frames"""

    def __init__(self, shapes: Shapes, *, ground: bool = True):
        self.shapes = shapes
        self.ground = bool(ground)
        self.device = device = "cpu"  # the output buffers are numpy arrays that Warp writes in place
        self._kinds = wp.array(shapes.kind, dtype=int, device=device)
        self._parts = wp.array(shapes.body, dtype=int, device=device)
        self._sizes = wp.array(shapes.size, dtype=wp.vec3d, device=device)
        self._colors = wp.array(shapes.color, dtype=wp.vec3, device=device)
        self._lut = wp.array(_srgb_lut(), dtype=wp.uint8, device=device)
        self._radius = shapes.bounding_radius
        light = np.asarray(LIGHT_DIR, dtype=float)
        light = light / np.linalg.norm(light)
        self._light = wp.vec3d(*light)
        lit = AMBIENT + (1.0 - AMBIENT) * max(light[2], 0.0)  # the ground's normal is +z
        self._ground_lit = [wp.vec3(*(lit * np.asarray(c))) for c in GROUND_RGB]

    def render(self, camera: Camera, body_pos: np.ndarray, body_rot: np.ndarray, out: Frames | None = None) -> Frames:
        """frames of the character at body frames (F, nb, 3), (F, nb, 3, 3) seen by ``camera``
        (F positions), in one launch; into ``out`` (:meth:`Frames.empty`) where it fits"""
        F = len(camera.positions)
        W, H = camera.width, camera.height
        centre, rot = self.shapes.world(np.asarray(body_pos, dtype=float), np.asarray(body_rot, dtype=float))
        rects = screen_rects(camera, centre, self._radius)
        dev = self.device
        S = centre.shape[1]
        if S == 0:  # a launch needs arrays of a non-zero size
            centre, rot = np.zeros((F, 1, 3)), np.tile(np.eye(3), (F, 1, 1, 1))
            rects = np.tile(np.array([1, 1, 0, 0], dtype=np.int32), (F, 1, 1))
        # the camera centre in each shape's frame, per frame: R^T (o - c)
        origin = np.einsum("fsji,fsj->fsi", rot, camera.positions[:, None] - centre)
        n = F * H * W
        if out is None or not out.matches(F, W, H):
            out = Frames.empty(F, W, H)
        # the numpy buffers themselves, seen by Warp (no copies on the CPU)
        rgb = wp.array(out.rgb.reshape(n, 3), dtype=wp.vec3h, device=dev, copy=False)
        srgb = wp.array(out.srgb.reshape(n, 3), dtype=wp.uint8, device=dev, copy=False)
        z = wp.array(out.z.reshape(n), dtype=wp.float32, device=dev, copy=False)
        ids = wp.array(out.id.reshape(n), dtype=wp.float32, device=dev, copy=False)
        wp.launch(raycast_kernel, dim=F * H, device=dev, inputs=[
            W, H, wp.array(camera.positions, dtype=wp.vec3d, device=dev), wp.mat33d(*camera.rotation.reshape(-1)),
            wp.vec4d(camera.fx, camera.fy, camera.cx, camera.cy), self._kinds, self._parts, self._sizes,
            self._colors, wp.array(origin, dtype=wp.vec3d, device=dev), wp.array(rot, dtype=wp.mat33d, device=dev),
            wp.array(rects, dtype=wp.vec4i, device=dev), wp.array(union_rects(rects), dtype=wp.vec4i, device=dev),
            self._light, int(self.ground), *self._ground_lit, self._lut, rgb, srgb, z, ids])
        wp.synchronize_device(dev)
        return out
