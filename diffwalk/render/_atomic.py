"""``atomic_path``: a temporary name beside a file for writers that want a file name
(:func:`diffwalk.rundir.atomic_path`; a local equivalent where that module has none)."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

try:
    from ..rundir import atomic_path
except ImportError:  # pragma: no cover - older rundir without the primitive
    @contextlib.contextmanager
    def atomic_path(path: str | os.PathLike):
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            yield tmp
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise

__all__ = ["atomic_path"]
