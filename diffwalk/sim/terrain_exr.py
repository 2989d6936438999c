"""OpenEXR reading and writing of terrains (``Terrain.from_exr``, ``Terrain.to_exr``).

The file's layout: one float channel of heights [m] (HALF, FLOAT or UINT; the first of
``Y``, ``Z``, ``R``, ``height`` present, its only channel, or the one named); image row 0 is the
grid's last row (largest y), column 0 its first (smallest x). Attributes (all optional):

- ``diffwalk_pixel_size``: (dx, dy) [m] (a V2f/V2d, or one float for both);
- ``diffwalk_origin``: (x0, y0) [m], the centre of the bottom-left pixel;
- ``pixelAspectRatio`` (standard): with a single pixel size dx, dy = dx / aspect.

What the caller gives (``pixel_size``, ``origin``) overrides the attributes; without an origin
the grid is centred on the world origin.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .terrain import EXR_CHANNELS, MAX_CELLS, TerrainError

PIXEL_SIZE_ATTR = "diffwalk_pixel_size"
ORIGIN_ATTR = "diffwalk_origin"


def _pair(where: str, name: str, v) -> tuple[float, float] | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=float).ravel() if not isinstance(v, str) else np.array([np.nan])
    if a.size == 1:
        a = np.r_[a, a] if name != "origin" else np.array([np.nan])
    if a.size != 2 or not np.all(np.isfinite(a)):
        raise TerrainError(f"{where}: {name}: expected two finite numbers [m], got {v!r}")
    return float(a[0]), float(a[1])


def read_exr(cls, path: str | os.PathLike, pixel_size=None, origin=None, channel: str | None = None):
    """the Terrain of an EXR file (see the module docstring)"""
    import OpenEXR

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise TerrainError(f"{where}: no such EXR file" if not path.exists() else f"{where}: not a file")
    try:
        ok = OpenEXR.isOpenExrFile(str(path))
    except Exception:  # noqa: BLE001 - unreadable: said below
        ok = False
    if not ok:
        raise TerrainError(f"{where}: not an OpenEXR file")
    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            header = dict(f.header())
        lo, hi = header["dataWindow"]
        w, h = int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)
        if w * h > MAX_CELLS:
            raise TerrainError(f"{where}: {h} x {w} pixels, more than {MAX_CELLS}")
        with OpenEXR.File(str(path)) as f:
            channels = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    except TerrainError:
        raise
    except Exception as e:  # noqa: BLE001 - OpenEXR raises RuntimeError/OSError for broken files
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise TerrainError(f"{where}: cannot read the EXR file: {why}") from None
    name = _choose_channel(where, channels, channel)
    data = channels[name]
    if data.ndim != 2:
        raise TerrainError(f"{where}: channel {name!r} is not one value per pixel (shape {data.shape})")
    heights = np.asarray(data, dtype=np.float64)[::-1].copy()  # image row 0 is the largest y
    bad = int(np.count_nonzero(~np.isfinite(heights)))
    if bad:
        raise TerrainError(f"{where}: channel {name!r} has {bad} height(s) that are not finite (NaN or inf)")
    dxdy = _pixel_size(where, header, pixel_size)
    o = _pair(where, "origin", origin) if origin is not None else _pair(where, ORIGIN_ATTR, header.get(ORIGIN_ATTR))
    ny, nx = heights.shape
    if o is None:
        o = (-0.5 * (nx - 1) * dxdy[0], -0.5 * (ny - 1) * dxdy[1])
    return cls(heights, dxdy[0], dxdy[1], o[0], o[1], source=f"{where} ({name})")


def _choose_channel(where: str, channels: dict, channel: str | None) -> str:
    if channel is not None:
        if channel not in channels:
            raise TerrainError(f"{where}: no channel {channel!r}; channels: {', '.join(sorted(channels))}")
        return channel
    if len(channels) == 1:
        return next(iter(channels))
    for c in EXR_CHANNELS:
        if c in channels:
            return c
    raise TerrainError(f"{where}: {len(channels)} channels ({', '.join(sorted(channels))}) and none of "
                       f"{', '.join(EXR_CHANNELS)}: say which holds the heights (channel:)")


def _pixel_size(where: str, header: dict, pixel_size) -> tuple[float, float]:
    v = pixel_size if pixel_size is not None else header.get(PIXEL_SIZE_ATTR)
    what = "pixel_size" if pixel_size is not None else PIXEL_SIZE_ATTR
    if v is None:
        raise TerrainError(f"{where}: no pixel size: give pixel_size_m or write the {PIXEL_SIZE_ATTR} attribute")
    a = np.asarray(v, dtype=float).ravel() if not isinstance(v, str) else np.array([np.nan])
    if a.size == 1:
        aspect = float(header.get("pixelAspectRatio", 1.0) or 1.0)
        a = np.array([a[0], a[0] / aspect])
    if a.size != 2 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise TerrainError(f"{where}: {what}: the pixel size must be positive metres, got {v!r}")
    return float(a[0]), float(a[1])


def write_exr(terrain, path: str | os.PathLike) -> Path:
    """the terrain as a float32 channel ``Y`` with the diffwalk attributes, atomically"""
    import OpenEXR

    from ..rundir import atomic_path

    path = Path(path)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              PIXEL_SIZE_ATTR: np.array([terrain.dx, terrain.dy], dtype=np.float64),
              ORIGIN_ATTR: np.array([terrain.x0, terrain.y0], dtype=np.float64)}
    data = np.ascontiguousarray(terrain.heights[::-1], dtype=np.float32)
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {"Y": data}) as f:
            f.write(str(tmp))
    return path
