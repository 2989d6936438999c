"""Rendered frames as files: OpenEXR (colour, depth, part id) and PNG (colour), each written
atomically (a temporary file beside it, renamed into place: :func:`diffwalk.rundir.atomic_path`).

EXR channels (one part, scanlines, lossless compression, ZIP by default):

- ``R``, ``G``, ``B``: linear colour, HALF;
- ``Z``: depth [m] along the camera's viewing axis, FLOAT; ``+inf`` where nothing is hit;
- ``id``: the part (body) index, FLOAT (an integer value); -1 sky, -2 ground.

Header attributes beside OpenEXR's own: ``worldToCamera`` (OpenEXR's standard attribute, Imath
row-vector convention, camera x right, y up, z along the view), ``diffwalk:partNames`` (the
``id`` -> name table as a list of strings), ``diffwalk:skyId``, ``diffwalk:groundId``,
``diffwalk:frame``, ``diffwalk:time`` [s], ``diffwalk:stream`` (motion or reference),
``diffwalk:cameraK`` (fx, fy, cx, cy [px]), ``diffwalk:depth`` (what Z holds, in words).
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

COMPRESSIONS = ("zip", "zips", "piz", "rle", "none")
"""lossless compressions offered (PXR24, B44 and DWA are lossy: not for depth and ids)"""
DEPTH_NOTE = "Z: distance [m] from the camera's image plane along its viewing axis; +inf: no surface"


def _compression(name: str):
    import OpenEXR

    key = {"zip": "ZIP_COMPRESSION", "zips": "ZIPS_COMPRESSION", "piz": "PIZ_COMPRESSION",
           "rle": "RLE_COMPRESSION", "none": "NO_COMPRESSION"}.get(name)
    if key is None:
        raise ValueError(f"EXR compression must be one of {', '.join(COMPRESSIONS)}, got {name!r}")
    return getattr(OpenEXR, key)


def write_exr(path: str | os.PathLike, rgb: np.ndarray, z: np.ndarray, ids: np.ndarray, *,
              attributes: dict | None = None, compression: str = "zip") -> Path:
    """Write one frame: ``rgb`` (H, W, 3) float16, ``z`` and ``ids`` (H, W) float32, the header
    ``attributes`` (str, int, float, list of str, float32 arrays); atomically."""
    import OpenEXR

    from ..rundir import atomic_path

    path = Path(path)
    header = {"compression": _compression(compression), "type": OpenEXR.scanlineimage}
    header.update(attributes or {})
    channels = {"R": np.ascontiguousarray(rgb[..., 0]), "G": np.ascontiguousarray(rgb[..., 1]),
                "B": np.ascontiguousarray(rgb[..., 2]), "Z": np.ascontiguousarray(z, dtype=np.float32),
                "id": np.ascontiguousarray(ids, dtype=np.float32)}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels, num_threads=1) as f:
            f.write(str(tmp))
    return path


def png_bytes(srgb: np.ndarray, level: int = 1) -> bytes:
    """An (H, W, 3) uint8 image as a PNG file: 8-bit RGB, not interlaced, every row with PNG's
    Sub filter (each byte minus the one a pixel to its left), zlib at ``level``, one IDAT
    chunk, an sRGB chunk. (Pillow's encoder tries five filters per row: 2.5x the time.)"""
    img = np.ascontiguousarray(srgb, dtype=np.uint8)
    h, w, c = img.shape
    if c != 3 or h < 1 or w < 1:
        raise ValueError(f"png: expected an (H, W, 3) image, got {img.shape}")
    rows = img.reshape(h, 3 * w)
    raw = np.empty((h, 1 + 3 * w), dtype=np.uint8)
    raw[:, 0] = 1  # filter type Sub
    raw[:, 1:4] = rows[:, :3]
    np.subtract(rows[:, 3:], rows[:, :-3], out=raw[:, 4:])  # modulo 256

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return b"".join((b"\x89PNG\r\n\x1a\n", chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)),
                     chunk(b"sRGB", b"\x00"), chunk(b"IDAT", zlib.compress(raw.tobytes(), level)),
                     chunk(b"IEND", b"")))


def write_png(path: str | os.PathLike, srgb: np.ndarray, level: int = 1) -> Path:
    """Write an (H, W, 3) uint8 sRGB image as PNG (:func:`png_bytes`), atomically"""
    from ..rundir import atomic_path

    path = Path(path)
    data = png_bytes(srgb, level)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return path


def read_exr(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """(channels by name as (H, W) arrays, header) of an EXR file"""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        channels = {name: np.array(c.pixels) for name, c in f.channels().items()}
        header = dict(f.header())
    return channels, header
