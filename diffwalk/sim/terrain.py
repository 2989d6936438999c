"""Terrain: a heightfield on a regular grid in metres, for the simulator's ground contact.

A :class:`Terrain` is ``heights[j, i]``, the ground height [m] at ``x = x0 + i dx``,
``y = y0 + j dy`` (rows along +y, columns along +x; Z up). Between the samples the height is
interpolated by the bicubic Catmull-Rom spline: it passes through every sample, reproduces
planes exactly, and its height and slope (the ground normal) are continuous, so contact
forces are continuous in the position and their gradients finite. Edges: a ring of ghost
samples extrapolated linearly from the edge keeps the slope inside the grid; *outside the grid
the coordinates are clamped to its edge*: the ground goes on level at the edge's heights (a
slope that reaches the edge has a kink there; keep the character on the grid).

Sources:

- :meth:`Terrain.flat` (the plane z = 0, for tests: the simulator then runs its terrain code),
- :meth:`Terrain.generate`: ``slope`` (a constant incline), ``hills`` (random slopes of up to
  an angle), ``steps`` (a random staircase of rises), ``rough`` (smooth noise of an amplitude),
  summed; a flat patch around the start,
- :meth:`Terrain.from_exr` / :meth:`Terrain.to_exr`: OpenEXR, one float channel of heights
  [m] (image row 0 is the grid's *last* row, the largest y: a map seen from above with +x to
  the right and +y up), the pixel size and origin as the attributes ``diffwalk_pixel_size``
  (dx, dy) and ``diffwalk_origin`` (x0, y0: the centre of the bottom-left pixel) or given by
  the caller.

:class:`TerrainSet` holds several terrains (one per world, picked by an index per world: the
training worlds' randomised terrain) as the flat arrays the kernels read
(``diffwalk.sim.terrain_kernels``), with the same height evaluation in numpy and torch.

Errors in a terrain's data or file are :class:`TerrainError` (one line, exit status 2).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import UsageError

MAX_CELLS = 16_000_000
"""largest grid read or generated (samples), 128 MB of float64"""
EXR_CHANNELS = ("Y", "Z", "R", "height")
"""channels an EXR file's heights are taken from, the first present (or its only channel)"""


class TerrainError(UsageError):
    """a terrain that cannot be used: a missing or bad EXR file, bad grid parameters"""


# --------------------------------------------------------------------------------- interpolation
def catmull_rom(t):
    """Catmull-Rom weights of the samples p-1, p0, p1, p2 at t in [0, 1] and their derivatives
    d/dt: two arrays (..., 4)"""
    t = np.asarray(t, dtype=float)
    t2, t3 = t * t, t * t * t
    w = np.stack([(-t + 2 * t2 - t3), (2 - 5 * t2 + 3 * t3), (t + 4 * t2 - 3 * t3), (-t2 + t3)], -1) * 0.5
    dw = np.stack([(-1 + 4 * t - 3 * t2), (-10 * t + 9 * t2), (1 + 8 * t - 9 * t2), (-2 * t + 3 * t2)], -1) * 0.5
    return w, dw


def pad_ghosts(h: np.ndarray) -> np.ndarray:
    """(ny + 2, nx + 2): the heights with a ring of ghost samples extrapolated linearly"""
    p = np.empty((h.shape[0] + 2, h.shape[1] + 2))
    p[1:-1, 1:-1] = h
    p[1:-1, 0] = 2 * h[:, 0] - h[:, 1]
    p[1:-1, -1] = 2 * h[:, -1] - h[:, -2]
    p[0] = 2 * p[1] - p[2]
    p[-1] = 2 * p[-2] - p[-3]
    return p


def _axis(u, n: int):
    """cell index (int), local coordinate in [0, 1] and inside mask of grid coordinates u"""
    inside = (u >= 0) & (u <= n - 1)
    uc = np.clip(u, 0.0, n - 1.0)
    i = np.clip(np.floor(uc).astype(np.int64), 0, n - 2)
    return i, uc - i, inside


# ------------------------------------------------------------------------------------- terrain
@dataclass(frozen=True, eq=False)
class Terrain:
    """A heightfield (see the module docstring)."""

    heights: np.ndarray
    """ground height per sample [m], (ny, nx); row j at y = y0 + j dy, column i at x = x0 + i dx"""
    dx: float
    """sample spacing along x [m]"""
    dy: float
    """sample spacing along y [m]"""
    x0: float = 0.0
    """x of column 0 [m]"""
    y0: float = 0.0
    """y of row 0 [m]"""
    source: str = "terrain"
    """where it came from (a file, a generator's parameters), for messages and metrics"""
    _padded: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        h = np.array(self.heights, dtype=np.float64)
        where = self.source
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise TerrainError(f"{where}: heights must be a grid of at least 2 x 2 samples, got shape {h.shape}")
        if h.size > MAX_CELLS:
            raise TerrainError(f"{where}: {h.shape[0]} x {h.shape[1]} samples, more than {MAX_CELLS}")
        bad = int(np.count_nonzero(~np.isfinite(h)))
        if bad:
            raise TerrainError(f"{where}: {bad} height(s) are not finite (NaN or inf)")
        for name in ("dx", "dy"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or v <= 0:
                raise TerrainError(f"{where}: the pixel size {name} must be a positive number of metres, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("x0", "y0"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise TerrainError(f"{where}: the origin {name} must be a finite number of metres, got {v!r}")
            object.__setattr__(self, name, float(v))
        h.setflags(write=False)
        object.__setattr__(self, "heights", h)
        p = pad_ghosts(h)
        p.setflags(write=False)
        object.__setattr__(self, "_padded", p)

    # ---------------------------------------------------------------------------------------
    @property
    def nx(self) -> int:
        return self.heights.shape[1]

    @property
    def ny(self) -> int:
        return self.heights.shape[0]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid [m]"""
        return (self.x0, self.x0 + (self.nx - 1) * self.dx, self.y0, self.y0 + (self.ny - 1) * self.dy)

    @property
    def padded(self) -> np.ndarray:
        """the heights with their ghost ring, (ny + 2, nx + 2) (what the kernels read)"""
        return self._padded

    @property
    def top(self) -> float:
        """an upper bound of the interpolated height [m]: Catmull-Rom overshoots its samples by at
        most 9/32 of their range (its negative weights sum to at least -9/32 in 2-D)"""
        hi, lo = float(self._padded.max()), float(self._padded.min())
        return hi + 0.28125 * (hi - lo)

    def height_and_gradient(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """interpolated height [m] and its slopes dh/dx, dh/dy at points (x, y) (any shape)"""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        i, tx, inx = _axis((x - self.x0) / self.dx, self.nx)
        j, ty, iny = _axis((y - self.y0) / self.dy, self.ny)
        wx, dwx = catmull_rom(tx)
        wy, dwy = catmull_rom(ty)
        P = self._padded
        patch = P[j[..., None, None] + np.arange(4)[:, None], i[..., None, None] + np.arange(4)[None, :]]
        h = np.einsum("...b,...a,...ba->...", wy, wx, patch)
        hx = np.einsum("...b,...a,...ba->...", wy, dwx, patch) / self.dx * inx
        hy = np.einsum("...b,...a,...ba->...", dwy, wx, patch) / self.dy * iny
        return h, hx, hy

    def height(self, x, y) -> np.ndarray:
        return self.height_and_gradient(x, y)[0]

    def height_and_normal(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """interpolated height [m] and the unit upward normal (..., 3) at points (x, y)"""
        h, hx, hy = self.height_and_gradient(x, y)
        n = np.stack([-hx, -hy, np.ones_like(h)], -1)
        return h, n / np.linalg.norm(n, axis=-1, keepdims=True)

    # ---------------------------------------------------------------------------------------
    @classmethod
    def flat(cls, extent: float = 1.0) -> "Terrain":
        """the plane z = 0 as a 2 x 2 grid (the simulator runs its terrain code on it)"""
        return cls(np.zeros((2, 2)), float(extent), float(extent), -0.5 * extent, -0.5 * extent, source="flat")

    @classmethod
    def generate(cls, *, slope_deg: float = 0.0, direction_deg: float = 0.0, hills_deg: float = 0.0,
                 hill_length_m: float = 4.0, steps_m: float = 0.0, step_length_m: float = 1.0,
                 step_edge_m: float = 0.1, rough_m: float = 0.0, feature_m: float = 0.5, seed: int = 0,
                 size_m: tuple[float, float] = (50.0, 10.0), origin_m: tuple[float, float] = (-5.0, -5.0),
                 pixel_m: float = 0.05, flat_start_m: float = 2.0) -> "Terrain":
        """A generated terrain, the sum of its parts (each off at 0):

        - ``slope_deg``: a constant incline rising along ``direction_deg`` (0: +x), 0 at the origin;
        - ``hills_deg``: along that direction, a profile whose slope changes every
          ``hill_length_m`` to a random value in [-hills_deg, hills_deg] (smoothly: the slope
          never exceeds it);
        - ``steps_m``: along that direction, a rise or fall of ``steps_m`` (random sign, the
          level kept >= 0) every ``step_length_m``, each edge a smooth ramp of ``step_edge_m``;
        - ``rough_m``: smooth 2-D noise of amplitude +-rough_m (its largest |height|) with
          features of about ``feature_m``;

        on a grid of ``size_m`` (x, y) from ``origin_m`` at ``pixel_m``. Hills, steps and
        roughness begin ``flat_start_m`` along the direction from the origin (behind it and up to
        there the ground is level, for the start), faded in over a metre. ``seed`` makes the
        random parts (the same seed: the same terrain)."""
        where = "Terrain.generate"
        for name, v in (("pixel_m", pixel_m), ("hill_length_m", hill_length_m), ("step_length_m", step_length_m),
                        ("step_edge_m", step_edge_m), ("feature_m", feature_m)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TerrainError(f"{where}: {name} must be > 0, got {v!r}")
        if not -80.0 < slope_deg < 80.0 or not 0.0 <= hills_deg < 80.0:
            raise TerrainError(f"{where}: slope_deg must be in (-80, 80) and hills_deg in [0, 80), got "
                               f"{slope_deg!r}, {hills_deg!r}")
        if steps_m < 0 or rough_m < 0:
            raise TerrainError(f"{where}: steps_m and rough_m must be >= 0, got {steps_m!r}, {rough_m!r}")
        nx = int(round(size_m[0] / pixel_m)) + 1
        ny = int(round(size_m[1] / pixel_m)) + 1
        if nx < 2 or ny < 2 or nx * ny > MAX_CELLS:
            raise TerrainError(f"{where}: a grid of {nx} x {ny} samples (size_m / pixel_m): need 2 x 2 to "
                               f"{MAX_CELLS} samples")
        rng = np.random.default_rng(int(seed))
        x = origin_m[0] + np.arange(nx) * pixel_m
        y = origin_m[1] + np.arange(ny) * pixel_m
        X, Y = np.meshgrid(x, y)
        phi = math.radians(direction_deg)
        s = X * math.cos(phi) + Y * math.sin(phi)  # distance along the direction
        h = math.tan(math.radians(slope_deg)) * s
        fade = _smoothstep((s - flat_start_m) / 1.0)
        s_lo = float(s.min())
        if hills_deg > 0:
            h = h + _hills(s, s_lo, float(s.max()), hills_deg, hill_length_m, flat_start_m, rng)
        if steps_m > 0:
            h = h + _steps(s, float(s.max()), steps_m, step_length_m, step_edge_m, flat_start_m, rng)
        if rough_m > 0:
            h = h + fade * _rough((ny, nx), rough_m, feature_m / pixel_m, rng)
        parts = [f"{k}={v:g}" for k, v in (("slope_deg", slope_deg), ("hills_deg", hills_deg), ("steps_m", steps_m),
                                              ("rough_m", rough_m)) if v]
        return cls(h, pixel_m, pixel_m, float(origin_m[0]), float(origin_m[1]),
                   source=f"generated({', '.join(parts) or 'flat'}, seed={int(seed)})")

    # ---------------------------------------------------------------------------------------
    @classmethod
    def from_exr(cls, path: str | os.PathLike, pixel_size: float | tuple[float, float] | None = None,
                 origin: tuple[float, float] | None = None, channel: str | None = None) -> "Terrain":
        """Heights [m] from one float channel of an OpenEXR file (see the module docstring).
        ``pixel_size`` (dx or (dx, dy)) and ``origin`` (x0, y0) override the file's
        attributes; without either, the grid is centred on the world origin."""
        from .terrain_exr import read_exr

        return read_exr(cls, path, pixel_size, origin, channel)

    def to_exr(self, path: str | os.PathLike) -> Path:
        """Write the heights as a float32 channel ``Y`` with the diffwalk attributes (atomically)."""
        from .terrain_exr import write_exr

        return write_exr(self, path)

    # ---------------------------------------------------------------------------------------
    def mesh(self, max_vertices: int = 60_000, bounds: tuple[float, float, float, float] | None = None):
        """a trimesh.Trimesh of the interpolated surface (diffwalk's world, Z up) at the grid's
        samples, or at a stride of them so that it has at most about ``max_vertices``; ``bounds``
        (x_min, x_max, y_min, y_max) [m]: only the grid's part that covers them"""
        import trimesh

        i_lo, j_lo, i_hi, j_hi = 0, 0, self.nx - 1, self.ny - 1
        if bounds is not None:
            x_lo, x_hi, y_lo, y_hi = bounds
            i_lo, i_hi = (int(np.clip(np.floor((x_lo - self.x0) / self.dx), 0, self.nx - 2)),
                          int(np.clip(np.ceil((x_hi - self.x0) / self.dx), 1, self.nx - 1)))
            j_lo, j_hi = (int(np.clip(np.floor((y_lo - self.y0) / self.dy), 0, self.ny - 2)),
                          int(np.clip(np.ceil((y_hi - self.y0) / self.dy), 1, self.ny - 1)))
            i_hi, j_hi = max(i_hi, i_lo + 1), max(j_hi, j_lo + 1)
        m, n = i_hi - i_lo + 1, j_hi - j_lo + 1
        stride = max(1, int(math.ceil(math.sqrt(m * n / max_vertices))))
        xs = np.unique(np.r_[np.arange(i_lo, i_hi + 1, stride), i_hi]) * self.dx + self.x0
        ys = np.unique(np.r_[np.arange(j_lo, j_hi + 1, stride), j_hi]) * self.dy + self.y0
        X, Y = np.meshgrid(xs, ys)
        v = np.stack([X.ravel(), Y.ravel(), self.height(X, Y).ravel()], -1)
        n, m = len(ys), len(xs)
        k = (np.arange(n - 1)[:, None] * m + np.arange(m - 1)[None]).ravel()
        faces = np.concatenate([np.stack([k, k + 1, k + m + 1], -1), np.stack([k, k + m + 1, k + m], -1)])
        return trimesh.Trimesh(v, faces, process=False)

    def describe(self) -> dict:
        """what metrics.json keeps of a terrain"""
        x_lo, x_hi, y_lo, y_hi = self.extent
        return {"source": self.source, "samples": [self.ny, self.nx], "pixel_m": [self.dx, self.dy],
                "extent_m": [x_lo, x_hi, y_lo, y_hi],
                "height_m": [float(self.heights.min()), float(self.heights.max())]}


def _smoothstep(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _hills(s, s_lo: float, s_hi: float, deg: float, length: float, start: float, rng) -> np.ndarray:
    """a profile along s whose slope moves smoothly between random values in [-deg, deg]"""
    n = int(math.ceil((s_hi - start) / length)) + 2
    slopes = np.tan(np.radians(rng.uniform(-deg, deg, size=n)))
    # slope(s): 0 before start, then a smooth blend between the knots' slopes (a convex blend:
    # never steeper than the steepest knot); the height is its integral, tabulated finely
    grid = np.linspace(min(s_lo, start), s_hi, max(2, int((s_hi - min(s_lo, start)) / 0.005) + 1))
    u = (grid - start) / length
    k = np.clip(np.floor(u).astype(int), 0, n - 2)
    b = _smoothstep(u - k)
    sl = np.where(u < 0, 0.0, (1 - b) * slopes[k] + b * slopes[k + 1]) * _smoothstep(u * length)
    prof = np.concatenate([[0.0], np.cumsum(0.5 * (sl[1:] + sl[:-1]) * np.diff(grid))])
    return np.interp(s, grid, prof)


def _steps(s, s_hi: float, rise: float, length: float, edge: float, start: float, rng) -> np.ndarray:
    """a staircase along s: every ``length`` the level moves by +-rise (kept >= 0)"""
    n = max(0, int(math.ceil((s_hi - start) / length)))
    level, h = 0, np.zeros_like(s)  # in rises
    for k in range(n):
        d = 1 if (level <= 0 or rng.random() < 0.5) else -1
        level += d
        h = h + d * rise * _smoothstep((s - (start + k * length)) / edge + 0.5)
    return h


def _rough(shape, amplitude: float, feature_px: float, rng) -> np.ndarray:
    """smooth noise with features of about feature_px samples, its largest |value| amplitude"""
    from scipy.ndimage import gaussian_filter

    z = gaussian_filter(rng.standard_normal(shape), sigma=max(0.5 * feature_px, 0.5), mode="wrap")
    z -= z.mean()
    return z * (amplitude / max(float(np.abs(z).max()), 1e-12))


def place_on(terrain: "Terrain", art, q: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """a copy of the coordinates q (nq,) moved vertically so that the character's lowest contact
    point (sphere bottom, box corner) is ``clearance`` [m] above the terrain under it"""
    from ..character.articulation import contact_points, forward_kinematics

    b, local, r = contact_points(art)
    pos, rot = forward_kinematics(art, q)
    pts = pos[b] + np.einsum("nij,nj->ni", rot[b], local)
    gap = pts[:, 2] - r - terrain.height(pts[:, 0], pts[:, 1])
    out = np.array(q, dtype=float)
    out[2] += clearance - float(gap.min())
    return out


# ---------------------------------------------------------------------------------- terrain set
class TerrainSet:
    """Terrains indexed per world, as the kernels read them: ``heights`` (every terrain's padded
    grid, flattened), per terrain ``start`` (offset), ``nx``, ``ny``, ``geo`` (x0, y0, 1/dx,
    1/dy) and ``top`` (an upper bound of its height)."""

    def __init__(self, terrains: "Terrain | Sequence[Terrain]"):
        ts = [terrains] if isinstance(terrains, Terrain) else list(terrains)
        if not ts or not all(isinstance(t, Terrain) for t in ts):
            raise TerrainError("TerrainSet: expected one or more Terrain objects")
        self.terrains = ts
        sizes = [t.padded.size for t in ts]
        self.start = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32)
        self.heights = np.concatenate([t.padded.ravel() for t in ts])
        self.nx = np.array([t.nx for t in ts], dtype=np.int32)
        self.ny = np.array([t.ny for t in ts], dtype=np.int32)
        self.geo = np.array([[t.x0, t.y0, 1.0 / t.dx, 1.0 / t.dy] for t in ts])
        self.top = np.array([t.top for t in ts])
        self._torch: dict = {}

    def __len__(self) -> int:
        return len(self.terrains)

    def height(self, index, x, y) -> np.ndarray:
        """height [m] at (x, y) of terrain ``index`` (arrays of one shape, or index a scalar)"""
        index, x, y = np.broadcast_arrays(np.asarray(index), np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        out = np.zeros(x.shape)
        for t in np.unique(index):
            m = index == t
            out[m] = self.terrains[int(t)].height(x[m], y[m])
        return out

    def torch_height(self, index, x, y):
        """the same in torch, differentiable in x and y; ``index`` an int tensor of x's shape"""
        import torch

        index = torch.as_tensor(index).expand_as(x).clamp(0, len(self.terrains) - 1)  # as the kernels do
        if len(self.terrains) == 1:
            return _torch_height(self.terrains[0], self._grid(0, x.dtype), x, y)
        # every terrain at once: each point reads its terrain's geometry and its 4 x 4 patch of
        # the flattened padded grids (one gather, whatever the number of terrains)
        H, geo, n, start = self._flat(x.dtype)
        g, nn, st = geo[index], n[index], start[index]
        i, wx = _torch_axis((x - g[..., 0]) * g[..., 2], nn[..., 0])
        j, wy = _torch_axis((y - g[..., 1]) * g[..., 3], nn[..., 1])
        ar = torch.arange(4)
        rows = (j[..., None] + ar)[..., :, None]
        cols = (i[..., None] + ar)[..., None, :]
        patch = H[st[..., None, None] + rows * (nn[..., 0, None, None] + 2) + cols]
        return torch.einsum("...b,...a,...ba->...", wy, wx, patch)

    def _flat(self, dtype):
        """(every padded grid flattened, (T, 4) x0, y0, 1/dx, 1/dy, (T, 2) nx, ny, (T,) starts)
        as torch tensors (made once per dtype)"""
        import torch

        key = ("flat", dtype)
        if key not in self._torch:
            self._torch[key] = (torch.tensor(self.heights, dtype=dtype), torch.tensor(self.geo, dtype=dtype),
                                torch.tensor(np.stack([self.nx, self.ny], 1), dtype=torch.long),
                                torch.tensor(self.start, dtype=torch.long))
        return self._torch[key]

    def _grid(self, t: int, dtype):
        """terrain t's padded grid as a torch tensor of ``dtype`` (made once)"""
        import torch

        key = (t, dtype)
        if key not in self._torch:
            self._torch[key] = torch.tensor(np.array(self.terrains[t].padded), dtype=dtype)
        return self._torch[key]


def _torch_axis(u, n):
    """Catmull-Rom cells and weights along one axis at grid coordinates u, per point n samples"""
    import torch

    top = (n - 1).to(u.dtype)
    uc = torch.minimum(u.clamp(min=0.0), top)
    i = torch.minimum(uc.detach().floor().long(), n - 2).clamp(min=0)
    tt = uc - i.to(u.dtype)
    t2, t3 = tt * tt, tt * tt * tt
    w = torch.stack([(-tt + 2 * t2 - t3), (2 - 5 * t2 + 3 * t3), (tt + 4 * t2 - 3 * t3), (-t2 + t3)], -1) * 0.5
    return i, w


def _torch_height(t: Terrain, P, x, y):
    """Catmull-Rom height of one terrain (its padded grid P as a tensor) at torch points
    (differentiable in x, y)"""
    import torch

    i, wx = _torch_axis((x - t.x0) / t.dx, torch.tensor(t.nx))
    j, wy = _torch_axis((y - t.y0) / t.dy, torch.tensor(t.ny))
    ar = torch.arange(4)
    rows = (j[..., None] + ar)[..., :, None]
    cols = (i[..., None] + ar)[..., None, :]
    patch = P[rows, cols]
    return torch.einsum("...b,...a,...ba->...", wy, wx, patch)
