"""Axis conventions of motion files, and their conversion to diffwalk's world frame.

This module is the one place where file axes meet diffwalk's axes.

diffwalk's world frame: Z up, X forward, Y left, right-handed; lengths in metres.

Every supported file frame is a proper rotation away from the world frame (determinant +1, no
mirroring), so a vector converts as ``v_world = M @ v_file`` and a rotation as
``R_world = M @ R_file @ M.T``:

``"y"``: Y-up BVH (the common case: Blender, MotionBuilder, CMU, Mixamo exports). BVH fixes
    no forward direction; most files face +Z, which then makes +X the character's left.
    ``(x, y, z)_world = (z, x, y)_file``: file +Z (forward) becomes world +X, file +Y (up)
    becomes world +Z, file +X (left) becomes world +Y.  A cyclic permutation of the axes.
``"z"``: Z-up BVH.  ``(x, y, z)_world = (x, y, z)_file`` (identity; the file's own forward).
``"deepmimic"``: DeepMimic's frame: Y up, X forward, Z to the character's right.
    ``(x, y, z)_world = (x, -z, y)_file``: a rotation of +90 degrees about X.
"""

from __future__ import annotations

import numpy as np

_FILE_TO_WORLD = {
    "y": ((0.0, 0.0, 1.0),
          (1.0, 0.0, 0.0),
          (0.0, 1.0, 0.0)),
    "z": ((1.0, 0.0, 0.0),
          (0.0, 1.0, 0.0),
          (0.0, 0.0, 1.0)),
    "deepmimic": ((1.0, 0.0, 0.0),
                  (0.0, 0.0, -1.0),
                  (0.0, 1.0, 0.0)),
}

FILE_FRAMES = tuple(_FILE_TO_WORLD)
"""names of the supported file frames"""


def file_to_world(frame: str) -> np.ndarray:
    """Rotation matrix ``M`` (3, 3) with ``v_world = M @ v_file`` for a file frame name."""
    try:
        return np.array(_FILE_TO_WORLD[frame])
    except KeyError:
        raise ValueError(f"unknown file frame {frame!r}; expected one of "
                         f"{', '.join(FILE_FRAMES)}") from None
