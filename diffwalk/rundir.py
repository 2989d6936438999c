"""Run directories: never overwrite another run silently; write files atomically."""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .errors import UsageError


def error_line(e: BaseException, most: int = 200) -> str:
    """an exception's first line (its type's name when it has no text), at most ``most`` characters"""
    text = str(e).strip()
    return (text.splitlines()[0] if text else type(e).__name__)[:most]


def load_weights(path: str | os.PathLike, what: str):
    """``torch.load(path, weights_only=True)``: tensors and plain data only, a pickle's code is
    never run; an unreadable, foreign or hostile file is a :class:`UsageError` ``path: what (why)``"""
    import torch

    try:
        return torch.load(path, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
        raise UsageError(f"{path}: {what} ({error_line(e)})") from None


def make_run_dir(out: str | os.PathLike | None, prefix: str, overwrite: bool = False) -> Path:
    """``out``, or ``runs/<prefix>-<time>`` when None. An existing non-empty directory is an
    error unless ``overwrite``."""
    if out is None:
        out = Path("runs") / f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}"
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{p}: exists and is not a directory")
    if p.exists() and any(p.iterdir()) and not overwrite:
        raise UsageError(f"{p}: directory exists and is not empty (use --overwrite to replace its files)")
    p.mkdir(parents=True, exist_ok=True)
    return p


def write_json(path: str | os.PathLike, obj) -> Path:
    """write JSON to a temporary name and rename it into place"""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=1) + "\n")
    os.replace(tmp, path)
    return path


def jsonable(x):
    """``x`` with numpy scalars and arrays as Python values, tuples as lists, dict keys as
    strings and non-finite floats as None (valid JSON)"""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
