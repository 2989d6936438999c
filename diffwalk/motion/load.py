"""Reading any supported motion file by its extension."""

from __future__ import annotations

import os
from pathlib import Path

from .bvh import read_bvh
from .clip import Clip
from .deepmimic import read_deepmimic
from .errors import MotionError

FORMATS = {".bvh": "bvh", ".txt": "deepmimic", ".json": "deepmimic"}
"""file extension -> format"""


def file_format(path: str | os.PathLike) -> str:
    """``"bvh"`` or ``"deepmimic"``, from the extension of ``path``."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise MotionError(f"{path}: unknown motion file type {suffix or '(no extension)'!r}; "
                          f"expected .bvh or a DeepMimic motion file (.txt, .json)")
    return FORMATS[suffix]


def read(path: str | os.PathLike, *, units: str | float = "auto", up: str = "auto") -> Clip:
    """Read a BVH or DeepMimic motion file into a :class:`Clip`.

    ``units`` and ``up`` apply to BVH (see :func:`read_bvh`); DeepMimic files are always metres
    and Y-up, so they must stay ``"auto"`` there.
    """
    path = Path(path)
    fmt = file_format(path)
    if not path.is_file():
        raise MotionError(f"{path}: {'is a directory' if path.is_dir() else 'no such file'}")
    try:
        if fmt == "bvh":
            return read_bvh(path, units=units, up=up)
        if units != "auto" or up != "auto":
            raise MotionError(f"{path}: units and up are fixed for DeepMimic files (metres, "
                              f"Y-up); leave them auto")
        return read_deepmimic(path)
    except OSError as e:
        raise MotionError(f"{path}: cannot read: {e.strerror}") from None
