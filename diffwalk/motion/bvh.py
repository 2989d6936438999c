"""BVH (Biovision hierarchy) reading and writing.

Reading accepts what real files do: any rotation channel order per joint, 3 or 6 channels on
any joint (position channels replace the OFFSET components they name, on the root as on every
other joint), End Sites, any frame time, Windows line ends, braces anywhere on a line.
Lengths are converted to metres and axes to diffwalk's Z-up world (:mod:`diffwalk.motion.axes`).

Units (``units=``): ``"auto"`` (the default), a name in :data:`UNITS` or a number (metres per
file unit).  The guess: the skeleton height ``h`` in file units (the largest vertical extent of
the joints over all frames, End Sites included) is compared with an adult's 1.6 m, and the unit
in :data:`GUESSED_UNITS` that brings ``h`` nearest to it on a log scale wins.  That is: ``h`` <
6.7 metres; < 42.3 CMU units (0.0254/0.45 m, CMU's ASF-to-BVH scale); < 100.4 inches; < 506
centimetres; otherwise millimetres.  A guess that makes the skeleton shorter than 1.2 m or
taller than 2.2 m (:data:`PLAUSIBLE_HEIGHT_M`: a child, a crouching clip, an unusual unit) warns
(:class:`~diffwalk.motion.errors.MotionWarning`): pass the unit then.

Up axis (``up=``): ``"auto"`` (the default), ``"y"`` or ``"z"``.  The guess: the axis, Y or Z
of the file, along which the skeleton is taller in the median frame; Y when they tie.

Both guesses measure the skeleton without its root joint: some files (Bandai Namco's) keep
the root on the floor while the body walks away from it.

Broken files raise :class:`~diffwalk.motion.errors.MotionError` with ``path:line: what was
expected``.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .axes import file_to_world
from .clip import Clip, end_site_name, forward_kinematics
from .errors import MotionError, MotionWarning
from .rotations import euler_to_quat, quat_change_basis, quat_to_euler

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
"""named length units of motion files [metres per unit]"""
GUESSED_UNITS = ("m", "cmu", "inch", "cm", "mm")
"""units the ``"auto"`` guess chooses among"""
PLAUSIBLE_HEIGHT_M = (1.2, 2.2)
"""skeleton heights [m] a guessed unit may imply without a warning"""
TYPICAL_HEIGHT_M = 1.6
"""the skeleton height [m] the unit guess aims at"""

_CHANNELS = {"xposition": ("pos", 0), "yposition": ("pos", 1), "zposition": ("pos", 2),
             "xrotation": ("rot", "X"), "yrotation": ("rot", "Y"), "zrotation": ("rot", "Z")}
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_NAME = re.compile(r"[^\s{}]+")
_POSITION_TOLERANCE_M = 1e-9
_POSITION_RESOLUTION_M = 1e-8
_ANGLE_DECIMALS = 6


def _body(positions: np.ndarray) -> np.ndarray:
    """Joint positions (nf, nj, 3) without the root joint, if there are others."""
    return positions[:, 1:] if positions.shape[1] > 1 else positions


def skeleton_height(positions: np.ndarray, axis: int) -> float:
    """Largest extent over frames of joint positions (nf, nj, 3) along ``axis``, root left out."""
    coord = _body(positions)[..., axis]
    return float(np.max(coord.max(axis=1) - coord.min(axis=1)))


def guess_up(positions: np.ndarray) -> str:
    """``"z"`` if joint positions (nf, nj, 3) in file axes are taller along Z than along Y in
    the median frame (root left out), else ``"y"``."""
    body = _body(positions)
    extent = body.max(axis=1) - body.min(axis=1)  # (nf, 3)
    return "z" if np.median(extent[:, 2]) > np.median(extent[:, 1]) else "y"


def height_doubt(height_m: float) -> str | None:
    """``"the skeleton X m tall (outside 1.2-2.2 m)"`` when a skeleton height is implausible
    (:data:`PLAUSIBLE_HEIGHT_M`), else None"""
    lo, hi = PLAUSIBLE_HEIGHT_M
    return None if lo <= height_m <= hi else f"the skeleton {height_m:.2f} m tall (outside {lo}-{hi} m)"


def guess_units(height: float) -> str:
    """The unit in :data:`GUESSED_UNITS` that makes a skeleton ``height`` file units tall
    nearest to :data:`TYPICAL_HEIGHT_M` on a log scale; ``"cm"`` for a flat skeleton."""
    if not height > 0:
        return "cm"
    return min(GUESSED_UNITS, key=lambda u: abs(math.log(height * UNITS[u] / TYPICAL_HEIGHT_M)))


def _units_scale(units: str | float, where: str) -> float:
    """Metres per unit for a unit name or number (also a number written as text)."""
    if isinstance(units, str):
        if units in UNITS:
            return UNITS[units]
        try:
            value = float(units)
        except ValueError:
            value = float("nan")
    else:
        value = float(units)
    if not (math.isfinite(value) and value > 0):
        raise MotionError(f"{where}: units must be {', '.join(UNITS)} or a positive number "
                          f"(metres per file unit), got {units!r}")
    return value


# ---------------------------------------------------------------------------------- reading

@dataclass
class _Node:
    name: str | None  # None for an End Site until it is named
    parent: int
    line: int
    end_site: bool = False
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    channels: list[tuple[str, object]] = field(default_factory=list)


class _Tokens:
    """Whitespace- and brace-separated tokens of a text, each with its 1-based line number."""

    def __init__(self, lines: list[str], path: str):
        self.lines, self.path = lines, path
        self.next_line = 0  # index of the next line to tokenize
        self.pending: deque[tuple[str, int]] = deque()

    def error(self, line: int, message: str) -> MotionError:
        return MotionError(f"{self.path}:{line}: {message}")

    def next(self, expected: str) -> tuple[str, int]:
        while not self.pending:
            if self.next_line >= len(self.lines):
                raise self.error(max(len(self.lines), 1),
                                 f"unexpected end of file, expected {expected}")
            self.pending.extend((t, self.next_line + 1)
                                for t in _TOKEN.findall(self.lines[self.next_line]))
            self.next_line += 1
        return self.pending.popleft()

    def expect(self, word: str) -> int:
        t, line = self.next(repr(word))
        if t != word:
            raise self.error(line, f"expected {word!r}, found {t!r}")
        return line

    def number(self, what: str) -> tuple[float, int]:
        t, line = self.next(what)
        try:
            value = float(t)
        except ValueError:
            raise self.error(line, f"expected a number for {what}, found {t!r}") from None
        if not math.isfinite(value):
            raise self.error(line, f"{what} is {t!r}, expected a finite number")
        return value, line


MAX_DEPTH = 256
"""deepest chain of joints read (real skeletons: under 30)"""


def _count(text: str) -> int | None:
    """``text`` as a count, else None: ASCII digits only (``str.isdigit`` also takes ``²``), at
    most 18 of them (``int()`` refuses thousands of digits with a ValueError)"""
    return int(text) if text.isascii() and text.isdigit() and len(text) <= 18 else None


def _parse_joint(tok: _Tokens, nodes: list[_Node], parent: int, seen: dict[str, int], depth: int = 1) -> None:
    name, line = tok.next("a joint name")
    if depth > MAX_DEPTH:
        raise tok.error(line, f"joints nested more than {MAX_DEPTH} deep")
    if name in "{}":
        raise tok.error(line, f"expected a joint name, found {name!r}")
    if name in seen:
        raise tok.error(line, f"duplicate joint name {name!r} (first defined on line {seen[name]})")
    seen[name] = line
    tok.expect("{")
    node = _Node(name, parent, line)
    index = len(nodes)
    nodes.append(node)
    word, at = tok.next("OFFSET")
    if word != "OFFSET":
        raise tok.error(at, f"expected OFFSET of joint {name!r}, found {word!r}")
    node.offset = tuple(tok.number(f"OFFSET {c} of joint {name!r}")[0] for c in "xyz")
    word, at = tok.next("CHANNELS")
    if word != "CHANNELS":
        raise tok.error(at, f"expected CHANNELS of joint {name!r}, found {word!r}")
    count_text, at = tok.next("the channel count")
    channel_count = _count(count_text)
    if channel_count is None:
        raise tok.error(at, f"expected the channel count of joint {name!r}, found {count_text!r}")
    if channel_count > 6:
        raise tok.error(at, f"joint {name!r} declares {channel_count} channels; a joint has at most 6 "
                            f"(3 positions, 3 rotations)")
    for _ in range(channel_count):
        channel, at = tok.next(f"a channel name of joint {name!r}")
        kind_axis = _CHANNELS.get(channel.lower())
        if kind_axis is None:
            raise tok.error(at, f"unknown channel name {channel!r} of joint {name!r}; expected "
                                f"one of Xposition Yposition Zposition Xrotation Yrotation "
                                f"Zrotation")
        if kind_axis in node.channels:
            raise tok.error(at, f"channel {channel!r} appears twice in joint {name!r}")
        node.channels.append(kind_axis)
    while True:
        word, at = tok.next(f"JOINT, End Site or '}}' closing joint {name!r}")
        if word == "JOINT":
            _parse_joint(tok, nodes, index, seen, depth + 1)
        elif word == "End":
            tok.expect("Site")
            tok.expect("{")
            if tok.next("OFFSET")[0] != "OFFSET":
                raise tok.error(at, f"End Site of joint {name!r} must start with OFFSET")
            offset = tuple(tok.number(f"End Site OFFSET {c} of joint {name!r}")[0] for c in "xyz")
            tok.expect("}")
            nodes.append(_Node(None, index, at, end_site=True, offset=offset))
        elif word == "}":
            return
        else:
            raise tok.error(at, f"expected JOINT, End Site or '}}' in joint {name!r}, "
                                f"found {word!r}")


def _read_lines(path: Path) -> list[str]:
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    if "\0" in text:
        raise MotionError(f"{path}:1: not a text file")
    return text.splitlines()


def _parse_frames(tok: _Tokens, count: int, count_line: int, channel_count: int) -> np.ndarray:
    """The frame table (count, channel_count) from the lines after ``Frame Time``."""
    start = tok.next_line
    numbered = [(i + 1, line.split()) for i, line in enumerate(tok.lines[start:], start)
                if line.strip()]
    for k, (line, values) in enumerate(numbered):
        if k == count:
            raise tok.error(line, f"more frame lines than the {count} declared on line "
                                  f"{count_line}")
        if len(values) != channel_count:
            ends = k == len(numbered) - 1 and len(numbered) <= count
            hint = f"; the file ends in frame {k + 1} of {count} (truncated?)" if ends else ""
            raise tok.error(line, f"expected {channel_count} values (one per channel), found "
                                  f"{len(values)}{hint}")
    if len(numbered) < count:
        last = numbered[-1][0] if numbered else tok.next_line
        raise tok.error(last, f"the file ends after {len(numbered)} of the {count} frames "
                              f"declared on line {count_line} (truncated?)")
    try:
        data = np.array([values for _, values in numbered], dtype=float)
    except ValueError:
        for line, values in numbered:
            for k, text in enumerate(values):
                try:
                    float(text)
                except ValueError:
                    raise tok.error(line, f"value {k + 1} is {text!r}, expected a number") from None
        raise
    bad = np.argwhere(~np.isfinite(data))
    if len(bad):
        row, col = bad[0]
        line, values = numbered[row]
        raise tok.error(line, f"value {col + 1} is {values[col]!r}, expected a finite number")
    return data


def read_bvh(path: str | os.PathLike, *, units: str | float = "auto", up: str = "auto") -> Clip:
    """Read a BVH file into a :class:`Clip` in metres and diffwalk's Z-up world frame.

    ``units``: ``"auto"``, a name in :data:`UNITS` or metres per file unit; ``up``: ``"auto"``,
    ``"y"`` or ``"z"`` (see the module docstring for both guesses).
    """
    path = Path(path)
    where = str(path)
    if units != "auto":
        scale = _units_scale(units, where)
    if up not in ("auto", "y", "z"):
        raise MotionError(f"{where}: up must be auto, y or z, got {up!r}")
    tok = _Tokens(_read_lines(path), where)

    word, line = tok.next("HIERARCHY")
    if word != "HIERARCHY":
        raise tok.error(line, f"expected HIERARCHY (is this a BVH file?), found {word!r}")
    word, line = tok.next("ROOT")
    if word != "ROOT":
        raise tok.error(line, f"expected ROOT, found {word!r}")
    nodes: list[_Node] = []
    _parse_joint(tok, nodes, -1, {})
    word, line = tok.next("MOTION")
    if word == "ROOT":
        raise tok.error(line, "a second ROOT: only one skeleton per file is supported")
    if word != "MOTION":
        raise tok.error(line, f"expected MOTION after the hierarchy, found {word!r}")
    tok.expect("Frames:")
    count_text, count_line = tok.next("the frame count")
    count = _count(count_text)
    if count is None:
        raise tok.error(count_line, f"expected the frame count after 'Frames:', found "
                                    f"{count_text!r}")
    if count == 0:
        raise tok.error(count_line, "the file has zero frames; a clip needs at least one")
    tok.expect("Frame")
    tok.expect("Time:")
    frame_time, line = tok.number("the frame time")
    if frame_time <= 0:
        raise tok.error(line, f"the frame time must be positive, found {frame_time}")
    if tok.pending:
        raise tok.error(line, f"unexpected {tok.pending[0][0]!r} after the frame time")
    channel_count = sum(len(n.channels) for n in nodes)
    if channel_count == 0:
        raise tok.error(nodes[0].line, "the hierarchy declares no channels, so it has no motion")
    data = _parse_frames(tok, count, count_line, channel_count)

    used = {n.name for n in nodes if not n.end_site}
    for n in nodes:
        if n.end_site:
            n.name = end_site_name(nodes[n.parent].name, used)
            used.add(n.name)

    # the skeleton and motion in the file's own axes and units
    offsets = np.array([n.offset for n in nodes])
    local_pos = np.repeat(offsets[None], count, axis=0)
    local_rot = np.zeros((count, len(nodes), 4))
    local_rot[..., 3] = 1.0
    column = 0
    for j, n in enumerate(nodes):
        rot_axes, rot_columns = "", []
        for kind, axis in n.channels:
            if kind == "pos":
                local_pos[:, j, axis] = data[:, column]
            else:
                rot_axes += axis
                rot_columns.append(column)
            column += 1
        if rot_axes:
            local_rot[:, j] = euler_to_quat(np.radians(data[:, rot_columns]), rot_axes)
    parents = np.array([n.parent for n in nodes])
    world_pos = forward_kinematics(parents, local_rot, local_pos)[1]

    if up == "auto":
        up = guess_up(world_pos)
    if units == "auto":
        height = skeleton_height(world_pos, "xyz".index(up))
        unit = guess_units(height)
        scale = UNITS[unit]
        doubt = height_doubt(height * scale)
        if doubt:
            warnings.warn(f"{where}: units guessed as {unit} make {doubt}, {height:.4g} file units; if that is "
                          f"wrong, pass the unit (--units {'|'.join(UNITS)} or metres per file unit)",
                          MotionWarning, stacklevel=2)

    m = file_to_world(up)
    return Clip(joint_names=tuple(n.name for n in nodes), parents=parents,
                offsets=scale * offsets @ m.T, local_rot=quat_change_basis(local_rot, m),
                local_pos=scale * local_pos @ m.T, fps=1.0 / frame_time, source=where,
                units_scale=scale, up_axis=up, end_sites=np.array([n.end_site for n in nodes]))


# ---------------------------------------------------------------------------------- writing

def _write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it over ``path``."""
    from ..rundir import atomic_write_text

    atomic_write_text(path, text, newline="\n")


def write_bvh(clip: Clip, path: str | os.PathLike, *, units: str | float = "cm",
              rotation_order: str = "ZXY", up: str = "y") -> None:
    """Write ``clip`` as a BVH file (atomically: a temporary file renamed into place).

    ``units``: a name in :data:`UNITS` or metres per file unit; ``rotation_order``: the three
    axes of every joint's rotation channels, e.g. ``"ZXY"``; ``up``: ``"y"`` or ``"z"``.
    The root gets position and rotation channels; another joint gets position channels only
    if its translation ever differs from its offset.  Joints are written depth-first (children
    in index order), End Sites as ``End Site`` (reading names them ``<parent>_end``), leaf
    joints that are not end sites without an End Site.  Positions are written to 1e-8 m,
    angles to 1e-6 degree, so that reading the file back gives the clip to 1e-6.
    """
    path = Path(path)
    where = str(path)
    scale = _units_scale(units, where)
    order = rotation_order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise MotionError(f"{where}: rotation_order must be a permutation of XYZ, "
                          f"got {rotation_order!r}")
    if up not in ("y", "z"):
        raise MotionError(f"{where}: up must be y or z, got {up!r}")
    for name in clip.joint_names:
        if _NAME.fullmatch(name) is None:
            raise MotionError(f"{where}: joint name {name!r} cannot be written to BVH "
                              f"(it must be one word without braces)")
    m = file_to_world(up)
    offsets = clip.offsets @ m / scale  # world row vectors back to file axes and units
    local_pos = clip.local_pos @ m / scale
    angles = np.degrees(quat_to_euler(quat_change_basis(clip.local_rot, m.T), order))
    pos_decimals = max(0, math.ceil(math.log10(scale / _POSITION_RESOLUTION_M) - 1e-9))
    moves = np.max(np.abs(clip.local_pos - clip.offsets), axis=0).max(axis=-1) \
        > _POSITION_TOLERANCE_M
    children: list[list[int]] = [[] for _ in clip.joint_names]
    for j, p in enumerate(clip.parents[1:], 1):
        children[p].append(j)

    lines = ["HIERARCHY"]
    columns: list[np.ndarray] = []
    decimals: list[int] = []

    def fmt(v: float, d: int) -> str:
        return f"{round(float(v), d) + 0.0:.{d}f}"

    def joint(j: int, depth: int) -> None:
        pad = "  " * depth
        if clip.end_sites[j]:
            lines.extend([f"{pad}End Site", f"{pad}{{",
                          f"{pad}  OFFSET " + " ".join(fmt(v, pos_decimals) for v in offsets[j]),
                          f"{pad}}}"])
            return
        lines.extend([f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {clip.joint_names[j]}",
                      f"{pad}{{",
                      f"{pad}  OFFSET " + " ".join(fmt(v, pos_decimals) for v in offsets[j])])
        channels = []
        if j == 0 or moves[j]:
            channels += ["Xposition", "Yposition", "Zposition"]
            columns.extend(local_pos[:, j].T)
            decimals.extend([pos_decimals] * 3)
        channels += [f"{a}rotation" for a in order]
        columns.extend(angles[:, j].T)
        decimals.extend([_ANGLE_DECIMALS] * 3)
        lines.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
        for c in children[j]:
            joint(c, depth + 1)
        lines.append(f"{pad}}}")

    joint(0, 0)
    table = np.stack(columns, axis=1)
    for k, d in enumerate(decimals):
        table[:, k] = np.round(table[:, k], d) + 0.0  # + 0.0 turns -0.0 into 0.0
    formats = [f"{{:.{d}f}}" for d in decimals]
    lines.extend(["MOTION", f"Frames: {clip.frame_count}", f"Frame Time: {1.0 / clip.fps:.10g}"])
    lines.extend(" ".join(f.format(v) for f, v in zip(formats, row)) for row in table)
    _write_atomically(path, "\n".join(lines) + "\n")
