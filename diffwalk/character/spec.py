"""Character files (YAML): parsing with errors that name the file and the key.

Format (see ``builtin/walker.yaml`` for a complete one)::

    name: walker
    defaults:                      # optional, apply to every part
      drive: {stiffness: 40000, damping: 5000, max_force: 20000}
      armature: 0.01               # [kg m^2] per hinge axis
      damping: 0.5                 # passive joint damping [N m s/rad]
    parts:
      - name: hips
        parent: null               # exactly one root (free joint)
        mass: 15                   # [kg]
        pos: [0, 0, 0.98]          # joint anchor in the parent frame [m] (root: in the world)
        quat: [0, 0, 0, 1]         # optional frame rotation in the parent frame (x, y, z, w)
        shape: {type: capsule, radius: 0.1, from: [0, -0.07, 0], to: [0, 0.07, 0]}
      - name: thigh_l
        parent: hips
        ...
        joint: {y: [-90, 60], -z: [-40, 40]}   # free axes in order, limits in degrees
        drive: {max_force: 15000}              # optional per-part override; drive: null = passive
        fall_contact: false                    # optional: true if its ground contact is a fall
    control_hz: 30                 # optional: the character's control rate (default SPEC's 15)
    strength:                      # optional named presets of drive gains and torque limits
      human:
        description: human-scale torque limits
        defaults: {stiffness: 1200, damping: 120, max_force: 480}   # every driven part
        parts: {head: {max_force: 120}}                             # per-part overrides

``max_force`` bounds the norm of a joint's drive torques (all its axes together) [N m].

A joint axis is one of ``x y z -x -y -z`` (the part's frame) or a list
``[{axis: [ax, ay, az], range: [lo, hi], name: ..., anchor: [...]}]``.  A part without
``joint`` is welded to its parent.  Shapes: ``capsule`` (``radius`` and ``from``/``to``, or
``radius``, ``half_length``, ``center`` and ``axis``), ``sphere`` (``radius``, ``center``),
``box`` (``size`` full extents, ``center``).  ``shapes:`` takes a list.  Optional ``com`` and
``inertia`` (3 or 3x3 values) override the mass properties computed from the shapes.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..textfiles import ParseFailure, brief, decode, load_yaml
from .articulation import (
    SHAPES,
    Articulation,
    AxisSpec,
    CharacterError,
    DriveSpec,
    GeomSpec,
    PartSpec,
    compile_parts,
    quat_from_matrix,
)

BUILTIN_DIR = Path(__file__).parent / "builtin"

_TOP_KEYS = {"name", "description", "defaults", "parts", "strength", "control_hz"}
_PRESET_KEYS = {"description", "defaults", "parts"}
_DEFAULT_KEYS = {"drive", "armature", "damping"}
_PART_KEYS = {"name", "parent", "mass", "pos", "quat", "joint", "shape", "shapes", "com", "inertia",
              "drive", "armature", "damping", "contact", "fall_contact"}
_DRIVE_KEYS = {"stiffness", "damping", "max_force"}
_AXIS_KEYS = {"axis", "range", "name", "anchor", "armature", "damping"}
_SHAPE_KEYS = {
    "capsule": {"type", "radius", "from", "to", "half_length", "center", "axis", "contact"},
    "sphere": {"type", "radius", "center", "contact"},
    "box": {"type", "size", "center", "quat", "contact"},
}
_LETTERS = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}


def _check_keys(d, allowed, where):
    if not isinstance(d, dict):
        raise CharacterError(f"{where}: expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - set(allowed), key=str)  # YAML keys may be numbers too
    if unknown:
        raise CharacterError(
            f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(brief, unknown))}; "
            f"expected one of {', '.join(sorted(allowed))}"
        )


def _num(v, where, positive=False, nonneg=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CharacterError(f"{where}: expected a number, got {brief(v)}")
    try:
        v = float(v)
    except OverflowError:  # an integer of hundreds of digits
        v = math.inf
    if not math.isfinite(v):
        raise CharacterError(f"{where}: expected a finite number, got {brief(v)}")
    if positive and v <= 0:
        raise CharacterError(f"{where}: must be positive, got {v:g}")
    if nonneg and v < 0:
        raise CharacterError(f"{where}: must not be negative, got {v:g}")
    return v


def _vec(v, n, where) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise CharacterError(f"{where}: expected a list of {n} numbers, got {brief(v)}")
    return tuple(_num(x, f"{where}[{i}]") for i, x in enumerate(v))


def _drive(d, base: DriveSpec | None, where) -> DriveSpec | None:
    if d is None:
        return None
    _check_keys(d, _DRIVE_KEYS, where)
    base = base or DriveSpec()
    return DriveSpec(
        stiffness=_num(d.get("stiffness", base.stiffness), f"{where}.stiffness", nonneg=True),
        damping=_num(d.get("damping", base.damping), f"{where}.damping", nonneg=True),
        max_force=_num(d.get("max_force", base.max_force), f"{where}.max_force", nonneg=True),
    )


def _geom(s, where, contact_default=True) -> GeomSpec:
    if not isinstance(s, dict):
        raise CharacterError(f"{where}: expected a mapping with 'type', got {brief(s)}")
    t = s.get("type")
    if t not in SHAPES:
        raise CharacterError(f"{where}.type: unknown shape {brief(t)}; expected one of {', '.join(SHAPES)}")
    _check_keys(s, _SHAPE_KEYS[t], where)
    contact = s.get("contact", contact_default)
    if not isinstance(contact, bool):
        raise CharacterError(f"{where}.contact: expected true or false, got {brief(contact)}")
    if t == "sphere":
        return GeomSpec("sphere", radius=_num(s.get("radius"), f"{where}.radius", positive=True),
                        pos=_vec(s.get("center", [0, 0, 0]), 3, f"{where}.center"), contact=contact)
    if t == "box":
        size = _vec(s.get("size"), 3, f"{where}.size")
        if min(size) <= 0:
            raise CharacterError(f"{where}.size: every extent must be positive, got {list(size)}")
        quat = _vec(s.get("quat", [0, 0, 0, 1]), 4, f"{where}.quat")
        return GeomSpec("box", half_extents=tuple(0.5 * x for x in size),
                        pos=_vec(s.get("center", [0, 0, 0]), 3, f"{where}.center"), quat=quat,
                        contact=contact)
    r = _num(s.get("radius"), f"{where}.radius", positive=True)
    if "from" in s or "to" in s:
        for k in ("half_length", "center", "axis"):
            if k in s:
                raise CharacterError(f"{where}: give either from/to or half_length/center/axis, not {brief(k)} too")
        a = np.array(_vec(s.get("from"), 3, f"{where}.from"))
        b = np.array(_vec(s.get("to"), 3, f"{where}.to"))
        return _capsule_between(a, b, r, contact, where)
    h = _num(s.get("half_length"), f"{where}.half_length", nonneg=True)
    c = np.array(_vec(s.get("center", [0, 0, 0]), 3, f"{where}.center"))
    ax = np.array(_vec(s.get("axis", [0, 0, 1]), 3, f"{where}.axis"))
    if not np.linalg.norm(ax) > 1e-9:
        raise CharacterError(f"{where}.axis: zero axis")
    return _capsule_between(c - h * ax / np.linalg.norm(ax), c + h * ax / np.linalg.norm(ax), r, contact, where)


def _capsule_between(a, b, r, contact, where) -> GeomSpec:
    d = b - a
    L = float(np.linalg.norm(d))
    if L < 1e-9:
        return GeomSpec("sphere", radius=r, pos=tuple(0.5 * (a + b)), contact=contact)
    z = d / L
    # a rotation taking local z to d
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    quat = quat_from_matrix(np.stack([x, y, z], axis=1))
    return GeomSpec("capsule", radius=r, half_length=0.5 * L, pos=tuple(0.5 * (a + b)),
                    quat=tuple(quat), contact=contact)


def _axes(j, part, where) -> tuple[AxisSpec, ...]:
    if j is None:
        return ()
    out = []
    if isinstance(j, dict):
        for k, (letter, rng) in enumerate(j.items()):
            w = f"{where}.{letter}"
            if letter not in _LETTERS:
                raise CharacterError(f"{w}: unknown axis {brief(letter)}; expected one of {', '.join(_LETTERS)}")
            lo, hi = _vec(rng, 2, w)
            if lo > hi:
                raise CharacterError(f"{w}: lower limit {lo:g} > upper limit {hi:g}")
            out.append(AxisSpec(_LETTERS[letter], math.radians(lo), math.radians(hi), name=str(letter)))
    elif isinstance(j, list):
        for k, a in enumerate(j):
            w = f"{where}[{k}]"
            _check_keys(a, _AXIS_KEYS, w)
            if "axis" not in a or "range" not in a:
                raise CharacterError(f"{w}: needs 'axis' and 'range'")
            ax = a["axis"]
            if isinstance(ax, str):
                if ax not in _LETTERS:
                    raise CharacterError(f"{w}.axis: unknown axis {brief(ax)}; expected one of {', '.join(_LETTERS)} or 3 numbers")
                vec = _LETTERS[ax]
            else:
                vec = _vec(ax, 3, f"{w}.axis")
                if np.linalg.norm(vec) < 1e-9:
                    raise CharacterError(f"{w}.axis: zero axis")
            lo, hi = _vec(a["range"], 2, f"{w}.range")
            if lo > hi:
                raise CharacterError(f"{w}.range: lower limit {lo:g} > upper limit {hi:g}")
            out.append(AxisSpec(
                tuple(vec), math.radians(lo), math.radians(hi), name=str(a.get("name", ax if isinstance(ax, str) else k)),
                anchor=_vec(a.get("anchor", [0, 0, 0]), 3, f"{w}.anchor"),
                armature=None if "armature" not in a else _num(a["armature"], f"{w}.armature", nonneg=True),
                damping=None if "damping" not in a else _num(a["damping"], f"{w}.damping", nonneg=True),
            ))
    else:
        raise CharacterError(f"{where}: expected a mapping of axes to [low, high] or a list of axes, got {brief(j)}")
    if len(out) > 3:
        raise CharacterError(f"{where}: at most 3 axes per joint, got {len(out)}")
    return tuple(out)


def parse_character(data, source: str = "<character>") -> Articulation:
    """Build an Articulation from the parsed YAML mapping ``data``."""
    _check_keys(data, _TOP_KEYS, source)
    if "parts" not in data:
        raise CharacterError(f"{source}: missing key 'parts'")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise CharacterError(f"{source}: name: expected a string, got {brief(name)}")
    defaults = data.get("defaults") or {}
    _check_keys(defaults, _DEFAULT_KEYS, f"{source}: defaults")
    d_drive = _drive(defaults.get("drive", {}), None, f"{source}: defaults.drive") or DriveSpec()
    d_arm = _num(defaults.get("armature", 0.0), f"{source}: defaults.armature", nonneg=True)
    d_damp = _num(defaults.get("damping", 0.0), f"{source}: defaults.damping", nonneg=True)
    parts_in = data["parts"]
    if not isinstance(parts_in, list) or not parts_in:
        raise CharacterError(f"{source}: parts: expected a non-empty list of parts")
    parts = []
    for i, p in enumerate(parts_in):
        if not isinstance(p, dict):
            raise CharacterError(f"{source}: parts[{i}]: expected a mapping, got {brief(p)}")
        pname = p.get("name")
        if not isinstance(pname, str) or not pname:
            raise CharacterError(f"{source}: parts[{i}].name: expected a non-empty string, got {brief(pname)}")
        where = f"{source}: parts.{pname}"
        _check_keys(p, _PART_KEYS, where)
        if "mass" not in p:
            raise CharacterError(f"{where}: missing key 'mass'")
        mass = _num(p["mass"], f"{where}.mass")
        if mass <= 0:
            raise CharacterError(f"{where}.mass: must be positive, got {mass:g}")
        parent = p.get("parent")
        if parent is not None and not isinstance(parent, str):
            raise CharacterError(f"{where}.parent: expected a part name or null, got {brief(parent)}")
        if "shape" in p and "shapes" in p:
            raise CharacterError(f"{where}: give 'shape' or 'shapes', not both")
        shapes = p.get("shapes", [p["shape"]] if "shape" in p else [])
        if not isinstance(shapes, list):
            raise CharacterError(f"{where}.shapes: expected a list")
        contact = p.get("contact", True)
        geoms = tuple(_geom(s, f"{where}.shape" + (f"[{k}]" if "shapes" in p else ""), contact)
                      for k, s in enumerate(shapes))
        axes = _axes(p.get("joint"), pname, f"{where}.joint")
        if parent is None and axes:
            raise CharacterError(f"{where}.joint: the root has a free joint; give no axes")
        drive = d_drive
        if "drive" in p:
            drive = _drive(p["drive"], d_drive, f"{where}.drive")
        inertia = None
        if "inertia" in p:
            v = p["inertia"]
            if isinstance(v, list) and len(v) == 3 and not isinstance(v[0], list):
                dv = _vec(v, 3, f"{where}.inertia")
                inertia = tuple(tuple(float(dv[r]) if r == c else 0.0 for c in range(3)) for r in range(3))
            elif isinstance(v, list) and len(v) == 3:
                inertia = tuple(_vec(row, 3, f"{where}.inertia[{r}]") for r, row in enumerate(v))
            else:
                raise CharacterError(f"{where}.inertia: expected 3 diagonal values or a 3x3 list")
            if np.any(np.linalg.eigvalsh(np.array(inertia)) <= 0):
                raise CharacterError(f"{where}.inertia: must be positive definite")
        fall = p.get("fall_contact")
        if fall is not None and not isinstance(fall, bool):
            raise CharacterError(f"{where}.fall_contact: expected true or false, got {brief(fall)}")
        parts.append(PartSpec(
            name=pname, parent=parent, mass=mass, fall_contact=fall,
            pos=_vec(p.get("pos", [0, 0, 0]), 3, f"{where}.pos"),
            quat=_vec(p.get("quat", [0, 0, 0, 1]), 4, f"{where}.quat"),
            geoms=geoms, axes=axes,
            com=None if "com" not in p else _vec(p["com"], 3, f"{where}.com"),
            inertia=inertia,
            drive=drive if (axes and parent is not None) else None,
            armature=_num(p.get("armature", d_arm), f"{where}.armature", nonneg=True),
            damping=_num(p.get("damping", d_damp), f"{where}.damping", nonneg=True),
        ))
    presets = _presets(data.get("strength"), {p.name: p for p in parts}, source)
    control_hz = None
    if data.get("control_hz") is not None:
        control_hz = _num(data["control_hz"], f"{source}: control_hz", positive=True)
    return compile_parts(name, parts, source, presets=presets, control_hz=control_hz)


def _presets(d, parts: dict[str, PartSpec], source: str) -> dict:
    """strength presets: name -> (description, drive per driven part)"""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise CharacterError(f"{source}: strength: expected a mapping of preset names to presets")
    out = {}
    for name, preset in d.items():
        where = f"{source}: strength.{name}"
        if not isinstance(name, str) or name in ("file", "auto"):
            raise CharacterError(f"{where}: 'file' and 'auto' are reserved names")
        _check_keys(preset, _PRESET_KEYS, where)
        desc = preset.get("description", "")
        if not isinstance(desc, str):
            raise CharacterError(f"{where}.description: expected a string")
        defaults = preset.get("defaults") or {}
        _check_keys(defaults, _DRIVE_KEYS, f"{where}.defaults")
        per_part = preset.get("parts") or {}
        if not isinstance(per_part, dict):
            raise CharacterError(f"{where}.parts: expected a mapping of part names to drives")
        for pn in per_part:
            if pn not in parts:
                raise CharacterError(f"{where}.parts: unknown part {brief(pn)}; known parts: {', '.join(parts)}")
        drives = {}
        for pn, p in parts.items():
            if p.drive is None or not p.axes or p.parent is None:
                if pn in per_part:
                    raise CharacterError(f"{where}.parts.{pn}: the part has no drive")
                continue
            drv = _drive(defaults, p.drive, f"{where}.defaults")
            if pn in per_part:
                drv = _drive(per_part[pn], drv, f"{where}.parts.{pn}")
            drives[pn] = drv
        out[name] = (desc, drives)
    return out


def load_character(name_or_path: str | os.PathLike) -> Articulation:
    """A built-in character by name (``walker``, ``ybot``, ``humanoid3d``), a YAML file, an MJCF
    file or a DeepMimic character file (with its ``NAME_ctrl.txt`` controller beside it)."""
    s = str(name_or_path)
    p = Path(s)
    if not p.suffix:
        for ext in (".yaml", ".txt"):
            if (BUILTIN_DIR / f"{s}{ext}").exists():
                p = BUILTIN_DIR / f"{s}{ext}"
                break
    if not p.exists():
        raise CharacterError(f"{s}: no such character file, and not a built-in character "
                             f"({', '.join(builtin_names())})")
    if p.suffix.lower() == ".xml":
        from .mjcf import load_mjcf

        return load_mjcf(p)
    try:
        text = decode(p.read_bytes())
    except OSError as e:
        raise CharacterError(f"{p}: cannot read: {e.strerror or e}") from None
    except ParseFailure as e:
        raise CharacterError(f"{p}: line {e.line}: {e.reason}") from None
    from .deepmimic import is_deepmimic_character, load_deepmimic_character

    if is_deepmimic_character(text):
        return load_deepmimic_character(p)
    try:
        data = load_yaml(text, unique_keys=True)
    except ParseFailure as e:
        where = f"line {e.line}: " if e.line is not None else ""
        raise CharacterError(f"{p}: {where}not valid YAML: {e.reason}") from None
    return parse_character(data, str(p))


def builtin_names() -> list[str]:
    names = {x.stem for x in BUILTIN_DIR.glob("*.yaml")}
    names |= {x.stem for x in BUILTIN_DIR.glob("*.txt") if not x.stem.endswith("_ctrl")}
    return sorted(names)
