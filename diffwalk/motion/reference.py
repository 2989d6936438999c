"""Reference motions: a clip expressed in a character's generalized coordinates.

A Reference is what retargeting (``diffwalk retarget``) and trajectory optimization
(``diffwalk trajopt``) produce and what ``diffwalk imitate`` tracks. Saved as ``.npz``
(numpy arrays only, loaded with ``allow_pickle=False``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MotionError

FORMAT_VERSION = 1


def _ro(a, dtype=np.float64):
    a = np.array(a, dtype=dtype)
    a.flags.writeable = False
    return a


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
        T = len(self.q)
        if T < 2:
            raise MotionError(f"{self.source or 'reference'}: needs at least 2 frames, got {T}")
        for name, shape in (("qd", (T, self.q.shape[1] - 1)), ("body_pos", (T,) + tuple(self.body_pos.shape[1:]))):
            if getattr(self, name).shape != shape:
                raise MotionError(f"{self.source or 'reference'}: {name} has shape {getattr(self, name).shape}, "
                                  f"expected {shape}")
        if self.contacts.shape != (T, len(self.contact_bodies)):
            raise MotionError(f"{self.source or 'reference'}: contacts has shape {self.contacts.shape}, expected "
                              f"({T}, {len(self.contact_bodies)})")
        phase = np.arange(T) / T if self.phase is None else self.phase
        for name, value, dtype in (("q", self.q, np.float64), ("qd", self.qd, np.float64),
                                   ("body_pos", self.body_pos, np.float64), ("contacts", self.contacts, bool),
                                   ("phase", phase, np.float64)):
            arr = _ro(value, dtype)
            if dtype is np.float64 and not np.all(np.isfinite(arr)):
                raise MotionError(f"{self.source or 'reference'}: {name} has values that are not finite")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "contact_bodies", tuple(self.contact_bodies))
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def frame_count(self) -> int:
        return len(self.q)

    @property
    def duration(self) -> float:
        return self.frame_count / self.fps

    def save(self, path: str | os.PathLike) -> Path:
        """write atomically to ``path`` (.npz)"""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        np.savez_compressed(
            tmp, format_version=np.array(FORMAT_VERSION), character=np.array(self.character), q=self.q, qd=self.qd,
            body_pos=self.body_pos, contacts=self.contacts, contact_bodies=np.array(self.contact_bodies, dtype=str),
            fps=np.array(self.fps), phase=self.phase, loop=np.array(self.loop), source=np.array(self.source),
            info=np.array(json.dumps(self.info)))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Reference":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                keys = set(z.files)
                need = {"format_version", "character", "q", "qd", "body_pos", "contacts", "contact_bodies", "fps"}
                missing = sorted(need - keys)
                if missing:
                    raise MotionError(f"{path}: not a diffwalk reference (missing {', '.join(missing)})")
                if int(z["format_version"]) > FORMAT_VERSION:
                    raise MotionError(f"{path}: reference format {int(z['format_version'])} is newer than this "
                                      f"diffwalk ({FORMAT_VERSION})")
                return cls(
                    character=str(z["character"]), q=z["q"], qd=z["qd"], body_pos=z["body_pos"],
                    contacts=z["contacts"], contact_bodies=tuple(str(s) for s in z["contact_bodies"]),
                    fps=float(z["fps"]), phase=z["phase"] if "phase" in keys else None,
                    loop=bool(z["loop"]) if "loop" in keys else False,
                    source=str(z["source"]) if "source" in keys else str(path),
                    info=json.loads(str(z["info"])) if "info" in keys else {},
                )
        except (OSError, ValueError, KeyError) as e:
            if isinstance(e, MotionError):
                raise
            raise MotionError(f"{path}: cannot read reference: {e}") from None
