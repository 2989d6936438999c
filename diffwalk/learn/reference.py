"""The reference a run tracks: a clip retargeted to the character, or a saved reference."""

from __future__ import annotations

from pathlib import Path

from ..character import Articulation
from ..motion.errors import MotionError
from ..motion.reference import Reference


def load_reference(clip_path, art: Articulation) -> tuple[Reference, str]:
    """The reference of a clip on ``art``: converted directly when the clip is on the character's
    own skeleton (:func:`diffwalk.motion.native.native_reference`: DeepMimic's motions on
    ``humanoid3d``), else retargeted by :func:`diffwalk.motion.retarget.retarget`; or a saved
    reference ``.npz`` (e.g. the output of ``diffwalk trajopt``); and where it came from."""
    from ..motion import read
    from ..motion.retarget import retarget

    path = Path(clip_path)
    if path.suffix.lower() == ".npz":
        ref = Reference.load(path)
        if ref.character != art.name:
            raise MotionError(f"{path}: reference of character {ref.character!r}, not {art.name!r}")
        return ref, "file"
    from ..motion.native import native_reference

    clip = read(path)
    ref = native_reference(clip, art)
    if ref is not None:
        lift = ref.info.get("floor_lift_m", 0.0)
        return ref, ("native (the clip is on the character's own skeleton"
                     + (f"; lifted {lift * 100:.1f} cm: it stood in the floor" if lift > 0 else "") + ")")
    return retarget(clip, art).reference, "diffwalk.motion.retarget"
