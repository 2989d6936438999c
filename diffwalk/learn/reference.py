"""The reference a run tracks: a clip retargeted to the character, or a saved reference."""

from __future__ import annotations

import importlib
from pathlib import Path

from ..character import Articulation
from ..motion.errors import MotionError
from ..motion.reference import Reference


def load_reference(clip_path, art: Articulation) -> tuple[Reference, str]:
    """The reference of a clip (or a saved reference ``.npz``) for ``art`` and which
    retargeter made it: ``diffwalk.motion.retarget`` when present, else the stand-in
    :mod:`diffwalk.learn.interim_retarget`."""
    from ..motion import read

    path = Path(clip_path)
    if path.suffix.lower() == ".npz":
        ref = Reference.load(path)
        if ref.character != art.name:
            raise MotionError(f"{path}: reference of character {ref.character!r}, not {art.name!r}")
        return ref, "file"
    clip = read(path)
    try:
        mod = importlib.import_module("diffwalk.motion.retarget")
        fn = getattr(mod, "retarget")
    except (ImportError, AttributeError):
        from .interim_retarget import retarget_clip

        return retarget_clip(clip, art, source=str(path)), "diffwalk.learn.interim_retarget"
    out = fn(clip, art)
    ref = getattr(out, "reference", out)  # retarget() returns a RetargetResult holding the Reference
    return ref, "diffwalk.motion.retarget"
