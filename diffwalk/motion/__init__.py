"""Motion clips: the immutable :class:`Clip`, BVH reading and writing, DeepMimic motion files,
skeleton conventions and a motion summary.

Conventions (DESIGN.md): metres, Z up, X forward, Y left, quaternions (x, y, z, w); file axes
are converted on reading and back on writing (:mod:`diffwalk.motion.axes`).  Broken input
raises :class:`MotionError` naming the file and line.
"""

from .axes import FILE_FRAMES, file_to_world
from .bvh import UNITS, guess_units, read_bvh, write_bvh
from .clip import Clip, forward_kinematics
from .convention import (CANONICAL_JOINTS, CONVENTIONS, canonical_joints, convention_map,
                         detect_convention)
from .deepmimic import read_deepmimic
from .errors import MotionError, MotionWarning
from .load import read
from .summary import motion_summary

__all__ = [
    "CANONICAL_JOINTS", "CONVENTIONS", "Clip", "FILE_FRAMES", "MotionError", "MotionWarning", "UNITS",
    "canonical_joints", "convention_map", "detect_convention", "file_to_world",
    "forward_kinematics", "guess_units", "motion_summary", "read", "read_bvh", "read_deepmimic",
    "write_bvh",
]
