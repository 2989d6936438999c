"""The immutable motion clip that every reader returns and every consumer reads.

A :class:`Clip` is a skeleton (joint names, parents, rest offsets) and, per frame, the local
rotation and local translation of every joint, at the clip's own frame rate.  Everything is in
diffwalk's world conventions (see :mod:`diffwalk.motion.axes`): metres, Z up, X forward,
quaternions (x, y, z, w).  A joint's world transform is

    world[j] = world[parent[j]] * Translate(local_pos[j]) * Rotate(local_rot[j])

so ``local_pos`` is where the joint sits in its parent's frame (the rest offset, unless the
file animates it: the root's translation, or position channels of other joints), and
``local_rot`` rotates the joint's children.  End sites (BVH ``End Site``) are joints too,
flagged in ``end_sites``; they never rotate and have no children.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import MotionError
from .rotations import quat_mul, quat_rotate, quat_slerp


MAX_COORDINATE_M = 1e6
"""largest |coordinate| [m] of a clip's offsets and translations: a thousand kilometres is no
motion capture, and beyond it sums of positions start to lose everything but their size"""


def forward_kinematics(parents: np.ndarray, local_rot: np.ndarray,
                       local_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (nf, nj, 4) and positions (nf, nj, 3) of a skeleton.

    ``parents`` (nj,) lists every parent before its children (-1 for a root);
    ``local_rot`` (nf, nj, 4) and ``local_pos`` (nf, nj, 3) as in :class:`Clip`.
    """
    world_rot = np.empty(local_rot.shape)
    world_pos = np.empty(local_pos.shape)
    for j, p in enumerate(parents):
        if p < 0:
            world_rot[:, j] = local_rot[:, j]
            world_pos[:, j] = local_pos[:, j]
        else:
            world_rot[:, j] = quat_mul(world_rot[:, p], local_rot[:, j])
            world_pos[:, j] = world_pos[:, p] + quat_rotate(world_rot[:, p], local_pos[:, j])
    return world_rot, world_pos


def end_site_name(parent: str, used: set[str]) -> str:
    """The name of an end site of joint ``parent``: ``<parent>_end``, made unique in ``used``.

    BVH End Sites have no names; every reader names them by this rule, so that a clip written
    to BVH and read back keeps its joint names.
    """
    base = name = f"{parent}_end"
    k = 2
    while name in used:
        name, k = f"{base}{k}", k + 1
    return name


def _frozen(a, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype)  # a private copy: the caller's array stays the caller's
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Clip:
    """A skeleton and its motion; all arrays are read-only copies."""

    joint_names: tuple[str, ...]
    """joint names, unique; end sites included"""
    parents: np.ndarray
    """parent index per joint, -1 for the root (joint 0, the only root); shape (nj,), int"""
    offsets: np.ndarray
    """rest offset of each joint from its parent, in the parent's frame [m], shape (nj, 3)"""
    local_rot: np.ndarray
    """local rotation per frame and joint, unit quaternion (x, y, z, w), shape (nf, nj, 4)"""
    local_pos: np.ndarray
    """local translation per frame and joint [m], shape (nf, nj, 3); root: its world position"""
    fps: float
    """frames per second [1/s]"""
    source: str = ""
    """where the clip came from (a file path), used in messages"""
    units_scale: float = 1.0
    """metres per length unit of the source file"""
    up_axis: str = "z"
    """up axis of the source file: ``"y"`` or ``"z"`` (diffwalk itself is always Z-up)"""
    end_sites: np.ndarray | None = None
    """whether each joint is an end site, shape (nj,), bool; None: no end sites"""
    loop: bool | None = None
    """whether the file says the motion is a cycle (DeepMimic's ``"Loop": "wrap"``: True,
    ``"none"``: False); None: the file does not say (retargeting detects it)"""

    def __post_init__(self):
        def fail(what: str):
            raise MotionError(f"{self.source or 'clip'}: {what}")

        names = tuple(str(n) for n in self.joint_names)
        nj = len(names)
        if nj == 0:
            fail("a clip needs at least one joint")
        if len(set(names)) != nj:
            dup = sorted({n for n in names if names.count(n) > 1})
            fail(f"duplicate joint names {dup}")
        parents = _frozen(self.parents, np.int64)
        offsets = _frozen(self.offsets, np.float64)
        local_rot = np.array(self.local_rot, dtype=np.float64)
        local_pos = _frozen(self.local_pos, np.float64)
        end_sites = _frozen(np.zeros(nj, bool) if self.end_sites is None else self.end_sites, bool)
        if parents.shape != (nj,) or offsets.shape != (nj, 3) or end_sites.shape != (nj,):
            fail(f"parents, offsets and end_sites must have shapes ({nj},), ({nj}, 3), ({nj},)")
        if local_rot.ndim != 3 or local_rot.shape[1:] != (nj, 4) or local_pos.shape != \
                local_rot.shape[:2] + (3,):
            fail(f"local_rot and local_pos must have shapes (nf, {nj}, 4) and (nf, {nj}, 3)")
        if local_rot.shape[0] == 0:
            fail("a clip needs at least one frame")
        if parents[0] != -1 or np.any(parents[1:] < 0) or \
                np.any(parents[1:] >= np.arange(1, nj)):
            fail("joint 0 must be the only root and every parent must come before its children")
        if end_sites[0] or np.any(end_sites[parents[1:]]):
            fail("the root cannot be an end site and end sites cannot have children")
        for name, a in (("offsets", offsets), ("local_rot", local_rot), ("local_pos", local_pos)):
            if not np.all(np.isfinite(a)):
                fail(f"{name} has values that are not finite")
        for name, a in (("offsets", offsets), ("local_pos", local_pos)):
            if a.size and np.max(np.abs(a)) > MAX_COORDINATE_M:
                fail(f"{name} has a coordinate of {np.max(np.abs(a)):.3g} m, beyond the {MAX_COORDINATE_M:g} m a "
                     f"motion may span (wrong units?)")
        norm = np.linalg.norm(local_rot, axis=-1, keepdims=True)
        if np.any(norm < 1e-6):
            fail("local_rot has zero quaternions")
        if not (math.isfinite(self.fps) and self.fps > 0):
            fail(f"fps must be a positive number, got {self.fps}")
        if not (math.isfinite(self.units_scale) and self.units_scale > 0):
            fail(f"units_scale must be a positive number, got {self.units_scale}")
        if self.up_axis not in ("y", "z"):
            fail(f"up_axis must be 'y' or 'z', got {self.up_axis!r}")
        for field, value in (("joint_names", names), ("parents", parents), ("offsets", offsets),
                             ("local_rot", _frozen(local_rot / norm, np.float64)),
                             ("local_pos", local_pos), ("end_sites", end_sites),
                             ("fps", float(self.fps)), ("units_scale", float(self.units_scale))):
            object.__setattr__(self, field, value)

    @property
    def frame_count(self) -> int:
        """number of frames"""
        return self.local_rot.shape[0]

    @property
    def joint_count(self) -> int:
        """number of joints, end sites included"""
        return len(self.joint_names)

    @property
    def duration(self) -> float:
        """time from the first to the last frame [s]: ``(frame_count - 1) / fps``"""
        return (self.frame_count - 1) / self.fps

    def joint_index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise MotionError(f"{self.source or 'clip'}: no joint {name!r}; joints are "
                              f"{', '.join(self.joint_names)}") from None

    def world_rotations(self) -> np.ndarray:
        """World rotation of every joint, unit quaternions (x, y, z, w), shape (nf, nj, 4)."""
        return forward_kinematics(self.parents, self.local_rot, self.local_pos)[0]

    def world_positions(self) -> np.ndarray:
        """World position of every joint [m], shape (nf, nj, 3)."""
        return forward_kinematics(self.parents, self.local_rot, self.local_pos)[1]

    def subclip(self, start: int, stop: int | None = None) -> "Clip":
        """The frames ``start:stop`` (Python slice rules) as a new clip."""
        frames = range(self.frame_count)[start:stop]
        if len(frames) == 0:
            raise MotionError(f"{self.source or 'clip'}: subclip({start}, {stop}) of "
                              f"{self.frame_count} frames is empty")
        sl = slice(frames.start, frames.stop)
        whole = len(frames) == self.frame_count
        return dataclasses.replace(self, local_rot=self.local_rot[sl], local_pos=self.local_pos[sl],
                                   loop=self.loop if whole else None)

    def resample(self, fps: float) -> "Clip":
        """The clip at another frame rate: rotations by slerp, translations linearly.

        The new frames are at times ``k / fps`` for ``k = 0, 1, ...`` up to the clip's duration.
        """
        if not (math.isfinite(fps) and fps > 0):
            raise MotionError(f"{self.source or 'clip'}: resample fps must be positive, got {fps}")
        count = int(math.floor(self.duration * fps + 1e-9)) + 1
        s = np.arange(count) * (self.fps / fps)  # fractional source frame of each new frame
        i0 = np.minimum(np.floor(s).astype(int), max(self.frame_count - 2, 0))
        i1 = np.minimum(i0 + 1, self.frame_count - 1)
        t = (s - i0)[:, None]
        rot = quat_slerp(self.local_rot[i0], self.local_rot[i1], t)
        pos = (1.0 - t[..., None]) * self.local_pos[i0] + t[..., None] * self.local_pos[i1]
        return dataclasses.replace(self, local_rot=rot, local_pos=pos, fps=float(fps))
