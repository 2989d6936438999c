"""Run directories: never overwrite another run silently; write files atomically.

Every file of a run directory is written to a temporary file beside it and renamed over it
(:func:`atomic_open` and the helpers built on it), so that a run killed at any moment leaves
each file either as its previous complete version or as the new one, never half written (the
data is flushed and fsynced before the rename, so this holds across a crash of the machine
too, up to the directory entry). The temporary files are named ``.<name>.tmp-<pid>-<n>``
(:func:`is_temp`): hidden, never a name a reader looks for, and removed by
:func:`remove_stale_temps` when a killed run is resumed or overwritten.

TensorBoard's event files are the exception: append-only logs written by TensorBoard's own
writer. A kill can leave the record being written torn at the end of a file; TensorBoard's
reader stops there (every whole record before it reads), and a resumed run starts a new event
file whose first record purges the steps logged after its checkpoint
(``SummaryWriter(purge_step=...)``), so TensorBoard shows each step once, with the values of an
uninterrupted run.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import re
import threading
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
    error unless ``overwrite`` (then the temporary files a killed run left there are removed)."""
    if out is None:
        out = Path("runs") / f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}"
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{p}: exists and is not a directory")
    if p.exists() and any(p.iterdir()):
        if not overwrite:
            raise UsageError(f"{p}: directory exists and is not empty (use --overwrite to replace its files)")
        remove_stale_temps(p)
    p.mkdir(parents=True, exist_ok=True)
    return p


def resume_run_dir(out: str | os.PathLike | None) -> Path:
    """the run directory of ``--resume``: ``out`` must be given and be a directory (else a
    one-line :class:`UsageError`); the temporary files a killed run left in it are removed"""
    if out is None:
        raise UsageError("--resume needs --out (the run directory to continue)")
    p = Path(out)
    if not p.is_dir():
        raise UsageError(f"{p}: no such run directory to resume" if not p.exists()
                         else f"{p}: exists and is not a directory")
    remove_stale_temps(p)
    return p


# ------------------------------------------------------------------------------ atomic writes

TEMP_RE = re.compile(r"^\..+\.tmp(-\d+(-\d+)?|\.[A-Za-z0-9]+)?$")
"""names of temporary files: ``.<name>.tmp-<pid>-<n>`` (and the ``.<name>.tmp``,
``.<stem>.tmp.<ext>`` and ``.<name>.<random>.tmp`` of earlier versions)"""

_count = itertools.count()
_count_lock = threading.Lock()


def temp_path(path: str | os.PathLike) -> Path:
    """a fresh temporary name beside ``path``: ``.<name>.tmp-<pid>-<n>``"""
    path = Path(path)
    with _count_lock:
        n = next(_count)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{n}")


def is_temp(path: str | os.PathLike) -> bool:
    """whether ``path`` names the temporary file of an atomic write (never an output)"""
    return bool(TEMP_RE.match(Path(path).name))


def remove_stale_temps(root: str | os.PathLike) -> list[Path]:
    """delete the temporary files of atomic writes under ``root`` (those a killed run left);
    returns their paths"""
    gone = []
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            if TEMP_RE.match(name):
                p = Path(dirpath) / name
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
                    gone.append(p)
    return gone


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """yield a temporary path beside ``path`` for a writer that wants a file name; when the
    block ends normally the file written there replaces ``path``, otherwise it is deleted"""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", fsync: bool = True, **kw):
    """``open(temporary, mode)`` beside ``path``; when the block ends normally the data is
    flushed (and fsynced) and the file renamed over ``path``, otherwise it is deleted. ``mode``:
    "w" (text, UTF-8 unless ``encoding=`` says otherwise) or "wb"."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    if mode == "w":
        kw.setdefault("encoding", "utf-8")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kw) as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, 0o644)


def atomic_write_text(path: str | os.PathLike, text: str, **kw) -> Path:
    """write ``text`` to ``path`` atomically (``kw``: of :func:`atomic_open`, e.g. newline=)"""
    with atomic_open(path, "w", **kw) as f:
        f.write(text)
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """write ``data`` to ``path`` atomically"""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_torch_save(obj, path: str | os.PathLike) -> Path:
    """``torch.save(obj, path)``, atomically"""
    import torch

    with atomic_open(path, "wb") as f:
        torch.save(obj, f)
    return Path(path)


def atomic_savefig(fig, path: str | os.PathLike, **kw) -> Path:
    """``fig.savefig(path, **kw)``, atomically (the format from ``path``'s suffix unless given)"""
    path = Path(path)
    kw.setdefault("format", path.suffix.lstrip(".").lower() or "png")
    with atomic_open(path, "wb") as f:
        fig.savefig(f, **kw)
    return path


def atomic_npz(path: str | os.PathLike, compressed: bool = True, **arrays) -> Path:
    """``np.savez_compressed(path, **arrays)`` (``np.savez`` when not ``compressed``),
    atomically; ``path`` is used as it is (no ``.npz`` appended)"""
    with atomic_open(path, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    return Path(path)


def write_json(path: str | os.PathLike, obj) -> Path:
    """write JSON to ``path`` atomically"""
    return atomic_write_text(path, json.dumps(obj, indent=1) + "\n")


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
