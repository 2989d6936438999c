"""DeepMimic character files (``humanoid3d.txt``) and controller files (``humanoid3d_ctrl.txt``).

A DeepMimic character file is JSON with a ``Skeleton`` (joints: type, parent, attachment to
the parent joint's frame, per-axis limits, ``TorqueLim``) and ``BodyDefs`` (per joint its
body: shape, mass, the shape's attachment, ``EnableFallContact``). A controller file holds
``PDControllers`` (``Kp``, ``Kd`` per joint) and the control rate ``UpdateRate``. DeepMimic's
frame is Y up, X forward, Z to the character's right; diffwalk's is Z up, X forward, Y left
(:mod:`diffwalk.motion.axes`): ``(x, y, z) -> (x, -z, y)``.

How the joints map to diffwalk's hinge chains (every body frame is aligned with its parent's
at rest, as DeepMimic's are):

- ``none``: the root's free joint (joint 0, parent -1);
- ``spherical``: three hinges through the joint in the order DeepMimic z, y, x -- ours ``-y``
  (flexion), ``z`` (twist), ``x`` (abduction) -- with the per-axis limits ``LimLow2/High2``,
  ``LimLow1/High1``, ``LimLow0/High0``. The chain's singular configuration (the middle, twist
  angle at +-90 degrees) lies outside DeepMimic's twist limits of humanoid3d (1 and 1.5 rad);
- ``revolute``: one hinge about DeepMimic's z axis (ours ``-y``) with ``LimLow0/High0``;
- ``fixed``: welded to the parent (humanoid3d's wrists).

Bodies: ``sphere`` (``Param0`` the diameter), ``capsule`` (``Param0`` the diameter, ``Param1``
the length of the cylinder between the caps, along DeepMimic's y axis: ours z), ``box``
(``Param0..2`` the full extents along DeepMimic's x, y, z). The inertia follows from the shape
and the mass at uniform density. ``TorqueLim`` is the joint's torque limit (the norm of its
drive torques); ``Kp``/``Kd`` from the controller file are the drive's spring and damper (a
stable-PD drive, as diffwalk's implicit drive is); ``UpdateRate`` is the control rate. A
character file without a controller beside it gets ``Kp = 5 TorqueLim`` per radian and
``Kd = Kp / 10`` (humanoid3d's own ratio is 2-5 and 1/10) and a warning.

Not supported (clear errors): nonzero ``AttachTheta`` of a joint or a body, joint types other
than the four above, cylinder shapes.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from pathlib import Path

import numpy as np

from ..textfiles import ParseFailure, brief, decode, load_json
from .articulation import Articulation, AxisSpec, CharacterError, DriveSpec, GeomSpec, PartSpec, compile_parts

_M = np.array(((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)))
"""DeepMimic's frame to diffwalk's: v_ours = _M @ v_deepmimic"""

SPHERICAL_ORDER = ((2, (0.0, -1.0, 0.0), "z"), (1, (0.0, 0.0, 1.0), "y"), (0, (1.0, 0.0, 0.0), "x"))
"""a spherical joint's hinges: (DeepMimic's limit index, our axis, name), in chain order"""

JOINT_KEYS = {"ID", "Name", "Type", "Parent", "AttachX", "AttachY", "AttachZ", "AttachThetaX", "AttachThetaY",
              "AttachThetaZ", "LimLow0", "LimHigh0", "LimLow1", "LimHigh1", "LimLow2", "LimHigh2", "TorqueLim",
              "IsEndEffector", "DiffWeight"}
BODY_KEYS = {"ID", "Name", "Shape", "Mass", "ColGroup", "EnableFallContact", "AttachX", "AttachY", "AttachZ",
             "AttachThetaX", "AttachThetaY", "AttachThetaZ", "Param0", "Param1", "Param2", "ColorR", "ColorG",
             "ColorB", "ColorA"}
DEFAULT_ARMATURE = 0.01
"""[kg m^2] per hinge, as the built-in characters (DeepMimic's Bullet bodies have none; it keeps
the light hands and feet well conditioned at the drives' gains)"""
DEFAULT_DAMPING = 0.0
"""passive joint damping [N m s/rad] (DeepMimic: none)"""


def is_deepmimic_character(text: str) -> bool:
    """whether ``text`` looks like a DeepMimic character file (JSON with Skeleton and BodyDefs)"""
    head = text.lstrip()[:1]
    if head != "{":
        return False
    try:
        d = load_json(text)
    except ParseFailure:
        return False
    return isinstance(d, dict) and "Skeleton" in d and "BodyDefs" in d


def controller_beside(path: Path) -> Path | None:
    """``NAME_ctrl.txt`` beside ``NAME.txt`` (DeepMimic's naming), if it exists"""
    for cand in (path.with_name(f"{path.stem}_ctrl{path.suffix}"), path.with_name(f"{path.stem}_ctrl.txt")):
        if cand.is_file():
            return cand
    return None


def _finite(v) -> bool:
    """whether ``v`` is a JSON number that is a finite float (an integer of 400 digits is not)"""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _num(v, where: str, nonneg: bool = False) -> float:
    if not _finite(v):
        raise CharacterError(f"{where}: expected a finite number, got {brief(v)}")
    if nonneg and v < 0:
        raise CharacterError(f"{where}: must not be negative, got {v:g}")
    return float(v)


def _load_json(path: Path, what: str) -> dict:
    try:
        d = load_json(decode(path.read_bytes()))
    except OSError as e:
        raise CharacterError(f"{path}: cannot read: {e.strerror or e}") from None
    except ParseFailure as e:
        where = f"line {e.line}: " if e.line is not None else ""
        raise CharacterError(f"{path}: {where}not valid JSON: {e.reason}") from None
    if not isinstance(d, dict):
        raise CharacterError(f"{path}: expected a JSON object ({what})")
    return d


def _vec(d: dict, prefix: str, where: str) -> np.ndarray:
    return np.array([_num(d.get(prefix + c, 0.0), f"{where}.{prefix}{c}") for c in "XYZ"])


def _no_theta(d: dict, where: str) -> None:
    th = _vec(d, "AttachTheta", where)
    if np.any(th != 0):
        raise CharacterError(f"{where}: AttachTheta {th.tolist()} is not supported (frames aligned with the "
                             f"parent's, as in humanoid3d, are)")


def read_controller(path: str | os.PathLike) -> tuple[dict[str, tuple[float, float]], float | None]:
    """(Kp, Kd) per joint name and the control rate [1/s] of a DeepMimic controller file"""
    path = Path(path)
    d = _load_json(path, "a DeepMimic controller with PDControllers")
    pds = d.get("PDControllers")
    if not isinstance(pds, list):
        raise CharacterError(f"{path}: PDControllers: expected a list of controllers")
    gains = {}
    for i, c in enumerate(pds):
        where = f"{path}: PDControllers[{i}]"
        if not isinstance(c, dict) or not isinstance(c.get("Name"), str):
            raise CharacterError(f"{where}: expected an object with a Name")
        for key in ("TargetTheta0", "UseWorldCoord"):
            if key in c and _num(c[key], f"{where}.{key}") != 0:
                raise CharacterError(f"{where}.{key}: nonzero values are not supported")
        gains[c["Name"]] = (_num(c.get("Kp", 0.0), f"{where}.Kp", nonneg=True),
                            _num(c.get("Kd", 0.0), f"{where}.Kd", nonneg=True))
    rate = None
    if "UpdateRate" in d:
        rate = _num(d["UpdateRate"], f"{path}: UpdateRate")
        if rate <= 0:
            raise CharacterError(f"{path}: UpdateRate: must be positive, got {rate:g}")
    return gains, rate


def load_deepmimic_character(path: str | os.PathLike, controller: str | os.PathLike | None = None, *,
                             name: str | None = None) -> Articulation:
    """An Articulation from a DeepMimic character file and its controller file (default: the
    ``NAME_ctrl.txt`` beside it; none: gains from the torque limits, with a warning)."""
    path = Path(path)
    d = _load_json(path, "a DeepMimic character with Skeleton and BodyDefs")
    skel = d.get("Skeleton")
    if not isinstance(skel, dict) or not isinstance(skel.get("Joints"), list) or not skel["Joints"]:
        raise CharacterError(f"{path}: Skeleton.Joints: expected a non-empty list of joints")
    bodies = d.get("BodyDefs")
    if not isinstance(bodies, list):
        raise CharacterError(f"{path}: BodyDefs: expected a list of bodies")
    joints = skel["Joints"]
    if len(bodies) != len(joints):
        raise CharacterError(f"{path}: BodyDefs has {len(bodies)} bodies for {len(joints)} joints; expected one "
                             f"body per joint")
    ctrl_path = Path(controller) if controller is not None else controller_beside(path)
    gains, rate = ({}, None)
    if ctrl_path is not None:
        gains, rate = read_controller(ctrl_path)
    else:
        warnings.warn(f"{path}: no controller file ({path.stem}_ctrl{path.suffix}) beside it: drive gains "
                      f"Kp = 5 TorqueLim per rad, Kd = Kp / 10", stacklevel=2)

    names: list[str] = []
    for i, j in enumerate(joints):
        where = f"{path}: Skeleton.Joints[{i}]"
        if not isinstance(j, dict):
            raise CharacterError(f"{where}: expected an object")
        unknown = sorted(set(j) - JOINT_KEYS)
        if unknown:
            raise CharacterError(f"{where}: unknown key {brief(unknown[0])}; expected one of {', '.join(sorted(JOINT_KEYS))}")
        if j.get("ID", i) != i:
            raise CharacterError(f"{where}.ID: expected {i} (joints in ID order), got {brief(j.get('ID'))}")
        n = j.get("Name")
        if not isinstance(n, str) or not n or n in names:
            raise CharacterError(f"{where}.Name: expected a new non-empty name, got {brief(n)}")
        names.append(n)
    parts = []
    for i, (j, b) in enumerate(zip(joints, bodies)):
        jn = names[i]
        where = f"{path}: Skeleton.Joints[{i}] ({jn})"
        bwhere = f"{path}: BodyDefs[{i}]"
        if not isinstance(b, dict):
            raise CharacterError(f"{bwhere}: expected an object")
        unknown = sorted(set(b) - BODY_KEYS)
        if unknown:
            raise CharacterError(f"{bwhere}: unknown key {brief(unknown[0])}; expected one of {', '.join(sorted(BODY_KEYS))}")
        if b.get("ID", i) != i or b.get("Name", jn) != jn:
            raise CharacterError(f"{bwhere}: expected the body of joint {i} ({jn}), got ID {brief(b.get('ID'))} "
                                 f"Name {brief(b.get('Name'))}")
        kind = j.get("Type")
        parent = j.get("Parent")
        if isinstance(parent, bool) or not isinstance(parent, int) or not -1 <= parent < i:
            raise CharacterError(f"{where}.Parent: expected -1 or an earlier joint's ID, got {brief(parent)}")
        if (parent == -1) != (i == 0) or (i == 0) != (kind == "none"):
            raise CharacterError(f"{where}: joint 0 and only joint 0 is the root (Type none, Parent -1)")
        if kind not in ("none", "spherical", "revolute", "fixed"):
            raise CharacterError(f"{where}.Type: {brief(kind)} is not supported (none, spherical, revolute, fixed are)")
        _no_theta(j, where)
        _no_theta(b, bwhere)

        def lim(k):
            lo = _num(j.get(f"LimLow{k}", -math.pi), f"{where}.LimLow{k}")
            hi = _num(j.get(f"LimHigh{k}", math.pi), f"{where}.LimHigh{k}")
            if lo > hi:
                raise CharacterError(f"{where}: LimLow{k} {lo:g} > LimHigh{k} {hi:g}")
            return lo, hi

        axes: tuple[AxisSpec, ...] = ()
        if kind == "spherical":
            axes = tuple(AxisSpec(ax, *lim(k), name=label) for k, ax, label in SPHERICAL_ORDER)
        elif kind == "revolute":
            axes = (AxisSpec((0.0, -1.0, 0.0), *lim(0), name="z"),)
        torque = _num(j.get("TorqueLim", 0.0), f"{where}.TorqueLim", nonneg=True)
        drive = None
        if axes:
            kp, kd = gains.get(jn, (None, None)) if gains else (5.0 * torque, 0.5 * torque)
            if kp is None:
                raise CharacterError(f"{ctrl_path}: no PD controller for joint {brief(jn)}")
            if torque > 0 and (kp > 0 or kd > 0):
                drive = DriveSpec(stiffness=kp, damping=kd, max_force=torque)
        geoms = (_shape(b, bwhere),)
        mass = _num(b.get("Mass"), f"{bwhere}.Mass")
        if mass <= 0:
            raise CharacterError(f"{bwhere}.Mass: must be positive, got {mass:g}")
        fall = b.get("EnableFallContact", 0)
        if fall not in (0, 1) or isinstance(fall, bool):
            raise CharacterError(f"{bwhere}.EnableFallContact: expected 0 or 1, got {brief(fall)}")
        pos = _M @ _vec(j, "Attach", where)
        parts.append(PartSpec(
            name=jn, parent=None if parent < 0 else names[parent], mass=mass, pos=tuple(pos), geoms=geoms,
            axes=axes, drive=drive, armature=DEFAULT_ARMATURE if axes else 0.0,
            damping=DEFAULT_DAMPING, fall_contact=bool(fall)))
    root = parts[0]
    # the root's initial position: standing on the ground (the lowest point of the rest pose at 0)
    art = compile_parts(name or path.stem, parts, str(path), control_hz=rate)
    from .articulation import contact_points, forward_kinematics

    X, R = forward_kinematics(art, art.rest_q())
    cb, cl, cr = contact_points(art)
    lowest = float(np.min(X[cb, 2] + np.einsum("nij,nj->ni", R[cb], cl)[:, 2] - cr))
    parts[0] = dataclasses.replace(root, pos=(root.pos[0], root.pos[1], root.pos[2] - lowest))
    # DeepMimic's torque limits are human-scale: they are this character's "human" preset too
    human = {p.name: p.drive for p in parts if p.drive is not None}
    presets = {"human": ("the character file's torque limits with its controller's gains", human)} if gains else {}
    return compile_parts(name or path.stem, parts, str(path), control_hz=rate, presets=presets)


def _shape(b: dict, where: str) -> GeomSpec:
    kind = b.get("Shape")
    c = tuple(_M @ _vec(b, "Attach", where))
    p = [_num(b.get(f"Param{k}", 0.0), f"{where}.Param{k}", nonneg=True) for k in range(3)]
    if kind == "sphere":
        if p[0] <= 0:
            raise CharacterError(f"{where}.Param0: a sphere's diameter must be positive")
        return GeomSpec("sphere", radius=0.5 * p[0], pos=c)
    if kind == "capsule":
        if p[0] <= 0:
            raise CharacterError(f"{where}.Param0: a capsule's diameter must be positive")
        if p[1] <= 0:
            return GeomSpec("sphere", radius=0.5 * p[0], pos=c)
        return GeomSpec("capsule", radius=0.5 * p[0], half_length=0.5 * p[1], pos=c)
    if kind == "box":
        if min(p) <= 0:
            raise CharacterError(f"{where}: a box needs three positive extents Param0..2, got {p}")
        ext = np.abs(_M @ np.array(p))  # DeepMimic's (x, y, z) extents in our axes
        return GeomSpec("box", half_extents=tuple(0.5 * ext), pos=c)
    raise CharacterError(f"{where}.Shape: {brief(kind)} is not supported (sphere, capsule, box are)")
