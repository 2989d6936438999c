"""DeepMimic motion files (``humanoid3d_*.txt``) on DeepMimic's humanoid3d skeleton.

A motion file is JSON: ``{"Loop": "wrap", "Frames": [[...], ...]}``.  Each row is the frame's
duration ``dt`` [s] (0 on the last row), the root position (3) [m], the root rotation
quaternion (w, x, y, z), then, per joint in the character's joint order, a quaternion
(w, x, y, z) for a spherical joint, one angle [rad] about the joint's z axis for a revolute
joint (knees, elbows) and nothing for a fixed joint (wrists): 44 values.  DeepMimic's frame
is Y up, X forward, Z to the character's right (see :mod:`diffwalk.motion.axes`).

The skeleton is embedded below: the ``Skeleton`` of DeepMimic's character file
``data/characters/humanoid3d.txt`` (MIT licence; a copy ships in ``mocap/deepmimic/``), plus
End Sites on the leaf bodies, derived from the character's ``BodyDefs`` shapes so that the head
top, the toe tips on the sole and the hands can be tracked.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..textfiles import ParseFailure, brief, decode, load_json
from .axes import file_to_world
from .clip import Clip, end_site_name
from .errors import MotionError
from .rotations import quat_change_basis, quat_from_axis_angle, quat_normalize

HUMANOID3D_JOINTS = (
    # name, parent, type, attachment to the parent (x, y, z) [m] in DeepMimic's frame
    ("root", -1, "none", (0.0, 0.0, 0.0)),
    ("chest", 0, "spherical", (0.0, 0.236151, 0.0)),
    ("neck", 1, "spherical", (0.0, 0.223894, 0.0)),
    ("right_hip", 0, "spherical", (0.0, 0.0, 0.084887)),
    ("right_knee", 3, "revolute", (0.0, -0.421546, 0.0)),
    ("right_ankle", 4, "spherical", (0.0, -0.409870, 0.0)),
    ("right_shoulder", 1, "spherical", (-0.02405, 0.24350, 0.18311)),
    ("right_elbow", 6, "revolute", (0.0, -0.274788, 0.0)),
    ("right_wrist", 7, "fixed", (0.0, -0.258947, 0.0)),
    ("left_hip", 0, "spherical", (0.0, 0.0, -0.084887)),
    ("left_knee", 9, "revolute", (0.0, -0.421546, 0.0)),
    ("left_ankle", 10, "spherical", (0.0, -0.409870, 0.0)),
    ("left_shoulder", 1, "spherical", (-0.02405, 0.24350, -0.18311)),
    ("left_elbow", 12, "revolute", (0.0, -0.274788, 0.0)),
    ("left_wrist", 13, "fixed", (0.0, -0.258947, 0.0)),
)
"""humanoid3d's joints in its joint order, which is also the order of a motion row"""

HUMANOID3D_END_SITES = (
    # parent joint, offset (x, y, z) [m] in DeepMimic's frame, from the parent's body shape
    ("neck", (0.0, 0.2775, 0.0)),            # head top: sphere at y 0.175, diameter 0.205
    ("right_ankle", (0.1335, -0.05, 0.0)),   # toe tip on the sole: box at (0.045, -0.0225, 0),
    ("left_ankle", (0.1335, -0.05, 0.0)),    # size 0.177 x 0.055 x 0.09
    ("right_wrist", (0.0, -0.04, 0.0)),      # hand: sphere at the wrist, diameter 0.08
    ("left_wrist", (0.0, -0.04, 0.0)),
)
"""End Sites added to humanoid3d, derived from its BodyDefs"""

_DOFS = {"none": 7, "spherical": 4, "revolute": 1, "fixed": 0}  # values per joint in a row
ROW_LENGTH = 1 + sum(_DOFS[kind] for _, _, kind, _ in HUMANOID3D_JOINTS)
"""values in a motion row: dt and the pose"""


def _row_lines(text: str) -> list[int]:
    """1-based line of the ``[`` opening each row of the top-level ``"Frames"`` array."""
    lines, line, depth = [], 1, 0
    key, last_string, in_string, escaped, start = None, None, False, False, 0
    for i, ch in enumerate(text):
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
                last_string = text[start:i]
        elif ch == '"':
            in_string, start = True, i + 1
        elif ch == ":" and depth == 1:
            key = last_string
        elif ch in "[{":
            if ch == "[" and depth == 2 and key == "Frames":
                lines.append(line)
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "\n":
            line += 1
    return lines


def read_deepmimic(path: str | os.PathLike) -> Clip:
    """Read a DeepMimic humanoid3d motion file into a :class:`Clip` (metres, Z-up world).

    The clip's joints are :data:`HUMANOID3D_JOINTS` followed by :data:`HUMANOID3D_END_SITES`
    (named ``<parent>_end``).  Frame durations must be equal (the last row's is ignored).
    """
    path = Path(path)
    where = str(path)
    data = path.read_bytes()
    try:
        text = decode(data)
    except ParseFailure:
        raise MotionError(f"{where}:1: not a text file") from None
    try:
        motion = load_json(text)
    except ParseFailure as e:
        raise MotionError(f"{where}:{e.line or 1}: not valid JSON: {e.reason}") from None
    if isinstance(motion, dict) and "Skeleton" in motion and "Frames" not in motion:
        raise MotionError(f"{where}:1: a DeepMimic character file (it has a Skeleton), not a "
                          f"motion file")
    if not isinstance(motion, dict) or not isinstance(motion.get("Frames"), list):
        raise MotionError(f"{where}:1: expected a DeepMimic motion: an object with a "
                          f"\"Frames\" list")
    frames = motion["Frames"]
    row_lines = _row_lines(text)
    frames_line = text[:max(text.find('"Frames"'), 0)].count("\n") + 1

    def line_of(k: int) -> int:
        return row_lines[k] if len(row_lines) == len(frames) else frames_line

    if not frames:
        raise MotionError(f"{where}:{frames_line}: \"Frames\" is empty; a clip needs at least "
                          f"one frame")
    rows = []
    for k, row in enumerate(frames):
        line = line_of(k)
        if not isinstance(row, list) or len(row) != ROW_LENGTH:
            found = f"{len(row)} values" if isinstance(row, list) else type(row).__name__
            raise MotionError(f"{where}:{line}: frame {k + 1}: expected {ROW_LENGTH} values "
                              f"(dt, root position, root quaternion, joint rotations of "
                              f"humanoid3d), found {found}")
        for i, v in enumerate(row):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise MotionError(f"{where}:{line}: frame {k + 1}, value {i + 1} is {brief(v)}, "
                                  f"expected a number")
            if not (math.isfinite(v) if isinstance(v, float) else abs(v) < 1e308):  # an int of 400 digits too
                raise MotionError(f"{where}:{line}: frame {k + 1}, value {i + 1} is {brief(v)}, "
                                  f"expected a finite number")
        rows.append(row)
    table = np.array(rows, dtype=float)

    dts = table[:-1, 0] if len(table) > 1 else table[:, 0]
    if np.any(dts <= 0) or np.ptp(dts) > 1e-6 * dts.max():
        bad = int(np.argmax((dts <= 0) | (np.abs(dts - dts[0]) > 1e-6 * dts.max())))
        raise MotionError(f"{where}:{line_of(bad)}: frame {bad + 1} lasts {dts[bad]} s; frame "
                          f"durations must be positive and equal (only the last may differ)")

    names = [name for name, _, _, _ in HUMANOID3D_JOINTS]
    parents = [parent for _, parent, _, _ in HUMANOID3D_JOINTS]
    offsets = [attach for _, _, _, attach in HUMANOID3D_JOINTS]
    for parent, offset in HUMANOID3D_END_SITES:
        names.append(end_site_name(parent, set(names)))
        parents.append(names.index(parent))
        offsets.append(offset)
    end_sites = np.arange(len(names)) >= len(HUMANOID3D_JOINTS)

    nf = len(table)
    rot = np.zeros((nf, len(names), 4))
    rot[..., 3] = 1.0
    pos = np.repeat(np.array(offsets)[None], nf, axis=0)
    column = 1
    for j, (name, _, kind, _) in enumerate(HUMANOID3D_JOINTS):
        values = table[:, column:column + _DOFS[kind]]
        column += _DOFS[kind]
        if kind == "revolute":
            rot[:, j] = quat_from_axis_angle("Z", values[:, 0])
        elif kind in ("none", "spherical"):
            if kind == "none":
                pos[:, j], values = values[:, :3], values[:, 3:]
            norm = np.linalg.norm(values, axis=-1)
            if np.any(norm < 1e-6):
                bad = int(np.argmax(norm < 1e-6))
                raise MotionError(f"{where}:{line_of(bad)}: frame {bad + 1}: the quaternion of "
                                  f"joint {name!r} is zero")
            rot[:, j] = quat_normalize(values[:, [1, 2, 3, 0]])  # (w, x, y, z) -> (x, y, z, w)

    loop = motion.get("Loop")
    if loop is not None and loop not in ("wrap", "none", "clamp"):
        raise MotionError(f"{where}:1: \"Loop\" is {brief(loop)}; expected \"wrap\", \"none\" or \"clamp\"")
    m = file_to_world("deepmimic")
    return Clip(loop=None if loop is None else loop == "wrap",
                joint_names=tuple(names), parents=np.array(parents),
                offsets=np.array(offsets) @ m.T, local_rot=quat_change_basis(rot, m),
                local_pos=pos @ m.T, fps=1.0 / float(dts[0]), source=where, units_scale=1.0,
                up_axis="y", end_sites=end_sites)
