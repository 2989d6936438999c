"""Reference motions: a clip expressed in a character's generalized coordinates.

A Reference is what retargeting (``diffwalk retarget``) and trajectory optimization
(``diffwalk trajopt``) produce and what ``diffwalk imitate`` tracks. Saved as ``.npz``
(numpy arrays only, loaded with ``allow_pickle=False``).
"""

from __future__ import annotations

import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..textfiles import ParseFailure, load_json, one_line
from .errors import MotionError

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class Reference:
    """A character's reference motion sampled at ``fps`` (all arrays read-only)."""

    character: str
    """name of the character (Articulation.name) the coordinates belong to"""
    q: np.ndarray
    """generalized coordinates per frame (root pos, root quat xyzw, hinges), shape (T, nq)"""
    qd: np.ndarray
    """generalized velocities per frame, consistent with q by differences, shape (T, nv)"""
    body_pos: np.ndarray
    """world positions of the body frame origins [m], shape (T, nb, 3)"""
    contacts: np.ndarray
    """foot contact labels per frame, shape (T, nfeet), bool"""
    contact_bodies: tuple[str, ...]
    """the bodies the contact columns refer to"""
    fps: float
    """frames per second [1/s]"""
    phase: np.ndarray | None = None
    """phase in [0, 1) per frame, shape (T,); None: frame / T"""
    loop: bool = False
    """whether the motion is a cycle that may be played in a loop"""
    source: str = ""
    """where it came from (clip path, problem file)"""
    info: dict = field(default_factory=dict)
    """JSON-serialisable metadata (retarget errors, solver report, ...)"""

    def __post_init__(self):
        where = self.source or "reference"

        def array(name, value, dtype, ndim):
            try:
                a = np.array(value, dtype=dtype)
            except (TypeError, ValueError, OverflowError):
                raise MotionError(f"{where}: {name} is not an array of {np.dtype(dtype).name} values") from None
            if a.ndim != ndim:
                raise MotionError(f"{where}: {name} has {a.ndim} dimensions, expected {ndim}")
            if dtype is np.float64 and not np.all(np.isfinite(a)):
                raise MotionError(f"{where}: {name} has values that are not finite")
            a.flags.writeable = False
            return a

        q = array("q", self.q, np.float64, 2)
        T = len(q)
        if T < 2:
            raise MotionError(f"{where}: needs at least 2 frames, got {T}")
        if q.shape[1] < 8:
            raise MotionError(f"{where}: q has {q.shape[1]} coordinates per frame; a character has at least 8 "
                              f"(root position, root quaternion, a hinge)")
        arrays = {"q": q, "qd": array("qd", self.qd, np.float64, 2),
                  "body_pos": array("body_pos", self.body_pos, np.float64, 3),
                  "contacts": array("contacts", self.contacts, bool, 2),
                  "phase": array("phase", np.arange(T) / T if self.phase is None else self.phase, np.float64, 1)}
        names = tuple(self.contact_bodies)
        expected = {"qd": (T, q.shape[1] - 1), "body_pos": (T, arrays["body_pos"].shape[1], 3),
                    "contacts": (T, len(names)), "phase": (T,)}
        for name, shape in expected.items():
            if arrays[name].shape != shape:
                raise MotionError(f"{where}: {name} has shape {arrays[name].shape}, expected {shape}")
        if not all(isinstance(n, str) for n in names):
            raise MotionError(f"{where}: contact_bodies must be body names")
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            fps = math.nan
        if not (math.isfinite(fps) and fps > 0):
            raise MotionError(f"{where}: fps must be a positive number, got {self.fps}")
        if not isinstance(self.info, dict):
            raise MotionError(f"{where}: info must be a mapping, got {type(self.info).__name__}")
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        object.__setattr__(self, "contact_bodies", names)
        object.__setattr__(self, "fps", fps)

    @property
    def frame_count(self) -> int:
        return len(self.q)

    @property
    def duration(self) -> float:
        return self.frame_count / self.fps

    def save(self, path: str | os.PathLike) -> Path:
        """write atomically to ``path`` (.npz)"""
        from ..rundir import atomic_npz

        path = Path(path)
        atomic_npz(
            path, format_version=np.array(FORMAT_VERSION), character=np.array(self.character), q=self.q, qd=self.qd,
            body_pos=self.body_pos, contacts=self.contacts, contact_bodies=np.array(self.contact_bodies, dtype=str),
            fps=np.array(self.fps), phase=self.phase, loop=np.array(self.loop), source=np.array(self.source),
            info=np.array(json.dumps(self.info)))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Reference":
        """a saved reference; :class:`MotionError` for anything that is not one (a damaged zip,
        arrays of the wrong kind, a header that declares more data than the file holds)"""
        path = Path(path)
        try:
            arrays = _read_npz(path)
        except MotionError:
            raise
        except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, NotImplementedError) as e:
            raise MotionError(f"{path}: cannot read reference: {one_line(e)}") from None
        missing = sorted(NEEDED - set(arrays))
        if missing:
            raise MotionError(f"{path}: not a diffwalk reference (missing {', '.join(missing)})")

        def scalar(key, kind, default=None):
            if key not in arrays:
                return default
            a = arrays[key]
            if a.ndim != 0 or a.dtype.kind not in kind:
                raise MotionError(f"{path}: {key} must be a single {'text' if kind == 'U' else 'number'}, "
                                  f"got an array of shape {a.shape} and type {a.dtype}")
            return a.item()

        version = scalar("format_version", "iu")
        if version > FORMAT_VERSION:
            raise MotionError(f"{path}: reference format {version} is newer than this diffwalk ({FORMAT_VERSION})")
        info = {}
        if "info" in arrays:
            try:
                info = load_json(scalar("info", "U"))
            except ParseFailure as e:
                raise MotionError(f"{path}: info is not valid JSON: {e.reason}") from None
        names = arrays["contact_bodies"]
        if names.ndim != 1 or names.dtype.kind != "U":
            raise MotionError(f"{path}: contact_bodies must be a list of body names")
        return cls(
            character=scalar("character", "U"), q=arrays["q"], qd=arrays["qd"], body_pos=arrays["body_pos"],
            contacts=arrays["contacts"], contact_bodies=tuple(str(s) for s in names),
            fps=scalar("fps", "fiu"), phase=arrays.get("phase"), loop=bool(scalar("loop", "biu", False)),
            source=scalar("source", "U", str(path)), info=info,
        )


NEEDED = {"format_version", "character", "q", "qd", "body_pos", "contacts", "contact_bodies", "fps"}
"""the arrays every reference file has"""
MAX_BYTES = 1 << 30
"""the most array data a reference file may hold (an hour at 120 fps is about 0.4 GB)"""


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """the arrays of an ``.npz``, each header checked before its data is read: no pickles
    (object arrays), no array that declares more data than its zip member holds, at most
    :data:`MAX_BYTES` in all"""
    from numpy.lib import format as npy

    out, total = {}, 0
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if not info.filename.endswith(".npy"):
                continue
            key = info.filename[:-4]
            with z.open(info) as f:
                version = npy.read_magic(f)
                if version not in ((1, 0), (2, 0)):  # what numpy writes for arrays of numbers and text
                    raise MotionError(f"{path}: cannot read reference: {key!r}: .npy format version {version}, "
                                      f"expected 1.0 or 2.0")
                header = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
                shape, fortran, dtype = header(f)
                if dtype.hasobject:
                    raise MotionError(f"{path}: cannot read reference: {key!r} holds Python objects (a pickle), "
                                      f"which diffwalk does not load; a reference holds numbers and text only")
                nbytes = math.prod(shape) * dtype.itemsize
                total += nbytes
                if nbytes > info.file_size or total > MAX_BYTES:
                    raise MotionError(f"{path}: cannot read reference: {key!r} declares {nbytes} bytes of data, "
                                      + ("more than the file holds" if nbytes > info.file_size else
                                         f"over the {MAX_BYTES >> 20} MiB a reference may hold"))
                count = math.prod(shape)
                data = f.read(nbytes)
                if len(data) != nbytes:
                    raise MotionError(f"{path}: cannot read reference: {key!r} is truncated")
                a = np.frombuffer(data, dtype=dtype, count=count) if count else np.zeros(0, dtype)
                out[key] = a.reshape(shape[::-1]).T if fortran else a.reshape(shape)
    return out
