"""MJCF (MuJoCo XML) export and import of characters.

:func:`export_mjcf` writes an :class:`Articulation` as an MJCF model that MuJoCo simulates with
the same kinematics, masses and inertias (the tests compare MuJoCo's compiled model and its
``mj_kinematics`` with ours).  :func:`load_mjcf` (a file) and :func:`parse_mjcf` (a string)
import humanoids made of free, hinge and ball joints and capsule, sphere and box geoms.

Conventions of the mapping:

- Body names are part names; joint names are the dof names (``part:axis``; MuJoCo accepts
  ``:`` in names, so no renaming is needed).  The root's free joint is named after the root
  part.  Bodies are in the same depth-first order on both sides, so ``q`` is MuJoCo's
  ``qpos`` with the root quaternion reordered from (x, y, z, w) to (w, x, y, z), and ``qd``
  is MuJoCo's ``qvel``.
- Each body's mass, centre of mass and full inertia tensor are written as ``<inertial>``
  (``<compiler inertiafromgeom="false">``), so MuJoCo does not recompute them from the geoms.
- Body geoms collide with the floor only (body geoms ``contype=2 conaffinity=1``, floor
  ``contype=1 conaffinity=2``): there is no self-collision, as in diffwalk's simulator.
- Importing a ball joint gives three hinges about the x, y and z axes of the joint frame (the
  body frame), applied in that order (``R = Rx Ry Rz``), each limited to the ball's cone
  angle ``[-range[1], range[1]]``.  A ball's quaternion ``qx * qy * qz`` in MuJoCo is the same
  rotation.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
import xml.parsers.expat
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NoReturn

import numpy as np

from .articulation import (
    MAX_LENGTH_M,
    GEOM_BOX,
    GEOM_CAPSULE,
    GEOM_SPHERE,
    Articulation,
    AxisSpec,
    CharacterError,
    DriveSpec,
    GeomSpec,
    PartSpec,
    compile_parts,
    geom_inertia_local,
    geom_volume,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_mul,
    quat_to_matrix,
)

GRAVITY = 9.81
"""[m/s^2], written into exported models"""
DRIVE_DAMPING_PREFIX = "diffwalk:drive_damping:"
"""``<custom><numeric>`` name prefix (then a joint name) for the drive damper that an export
with ``drives="position"`` folded into that joint's damping; the import takes it out again"""
INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")
MAX_DEPTH = 256
"""deepest nesting of bodies (and of default classes) imported (real humanoids: under 30)"""


class MJCFWarning(UserWarning):
    """Something in an MJCF file was not imported because diffwalk has no counterpart."""


# --------------------------------------------------------------------------------------
# export


def _f(x: float) -> str:
    return repr(float(x))  # shortest text that parses back to the same float


def _v(xs) -> str:
    return " ".join(_f(x) for x in xs)


def _wxyz(q) -> str:
    return _v((q[3], q[0], q[1], q[2]))


def export_mjcf(
    art: Articulation,
    path: str | os.PathLike | None = None,
    *,
    timestep: float = 1.0 / 600.0,
    integrator: str = "Euler",
    floor: bool = True,
    drives: str = "none",
    gravity: bool = True,
    friction: float = 1.0,
    terrain=None,
) -> str:
    """The character as MJCF text; also written to ``path`` (atomically) when given.

    timestep [s] and integrator (``Euler``, ``RK4``, ``implicit``, ``implicitfast``) go into
    ``<option>``; ``floor`` adds a plane at z = 0; ``gravity`` is -9.81 m/s^2 along z or none;
    ``friction`` is the sliding friction coefficient of every geom and the floor.
    ``terrain`` (a :class:`diffwalk.sim.terrain.Terrain`): with ``floor``, the floor is an
    ``<hfield>`` of the terrain's grid instead of the plane (MuJoCo's heightfield is
    piecewise linear between the samples, diffwalk's bicubic: they agree at the samples, and
    between them to about ``h'' dx^2 / 8``; outside the grid MuJoCo has no ground).

    drives:
      ``"none"``: no actuators; joint damping is the passive ``dof_damping``.
      ``"position"``: a ``<position>`` actuator per driven dof (named like its joint) with
      ``kp = dof_stiffness``, ``ctrlrange`` = the joint range (the control is the target
      angle [rad]) and ``forcerange`` = +-the joint's maximum drive torque (strength 1).  The
      drive damper goes into the joint damping (``dof_damping + dof_drive_damping``), where
      MuJoCo's Euler integrator treats it implicitly, as diffwalk's drives are; the damper's
      share is recorded as ``<custom><numeric name="diffwalk:drive_damping:JOINT">`` so that
      :func:`load_mjcf` gives back the same Articulation.
    """
    if drives not in ("none", "position"):
        raise ValueError(f"drives must be 'none' or 'position', got {drives!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    position = drives == "position"
    for d in range(6, art.dof_count):
        if not art.dof_lower[d] < art.dof_upper[d]:
            raise CharacterError(
                f"{art.name}: dof {art.dof_names[d]!r}: MuJoCo needs lower < upper limit; leave a locked axis out"
            )
    if position and np.any(art.joint_max_force <= 0):
        j = int(np.argmin(art.joint_max_force))
        raise CharacterError(
            f"{art.name}: parts.{art.body_names[art.joint_body[j]]}.drive.max_force: MuJoCo needs a positive "
            "force limit; give the part no drive instead"
        )
    fric = _v((friction, 0.005, 0.0001))  # MuJoCo's default torsional and rolling friction

    root = ET.Element("mujoco", model=art.name)
    root.append(ET.Comment(
        f" character {art.name!r} written by diffwalk: {art.body_count} bodies, {art.dof_count} dofs, "
        f"{art.total_mass:g} kg; drives: {drives}"
        + (" (drive damper folded into joint damping)" if position else "") + " "
    ))
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    ET.SubElement(root, "option", timestep=_f(timestep), integrator=integrator,
                  gravity=_v((0.0, 0.0, -GRAVITY if gravity else 0.0)))
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="2", conaffinity="1", friction=fric, rgba="0.8 0.6 0.4 1")
    if floor and terrain is not None:
        hfield_pos = _export_hfield(root, terrain)
    world = ET.SubElement(root, "worldbody")
    if floor and terrain is not None:
        ET.SubElement(world, "geom", name="floor", type="hfield", hfield="terrain", pos=_v(hfield_pos),
                      contype="1", conaffinity="2", friction=fric, rgba="0.3 0.4 0.5 1")
    elif floor:
        ET.SubElement(world, "geom", name="floor", type="plane", size="0 0 1", contype="1",
                      conaffinity="2", friction=fric, rgba="0.3 0.4 0.5 1")

    elems: list[ET.Element] = []
    for b in range(art.body_count):
        parent = world if b == 0 else elems[art.body_parent[b]]
        attrs = {"name": art.body_names[b], "pos": _v(art.body_pos[b])}
        if tuple(art.body_quat[b]) != (0.0, 0.0, 0.0, 1.0):
            attrs["quat"] = _wxyz(art.body_quat[b])
        body = ET.SubElement(parent, "body", attrs)
        elems.append(body)
        if b == 0:
            ET.SubElement(body, "freejoint", name=art.body_names[0])
        I = art.body_inertia[b]
        ET.SubElement(body, "inertial", pos=_v(art.body_com[b]), mass=_f(art.body_mass[b]),
                      fullinertia=_v((I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])))
        if b > 0:
            for d in range(art.body_dof_start[b], art.body_dof_start[b] + art.body_dof_count[b]):
                damping = art.dof_damping[d] + (art.dof_drive_damping[d] if position else 0.0)
                j = {"name": art.dof_names[d], "type": "hinge", "pos": _v(art.dof_anchor[d]),
                     "axis": _v(art.dof_axis[d]), "armature": _f(art.dof_armature[d]),
                     "damping": _f(damping)}
                if np.isfinite(art.dof_lower[d]) and np.isfinite(art.dof_upper[d]):
                    j["range"] = _v((art.dof_lower[d], art.dof_upper[d]))
                else:
                    j["limited"] = "false"
                ET.SubElement(body, "joint", j)
        for g in np.nonzero(art.geom_body == b)[0]:
            _export_geom(art, int(g), body)

    driven = [d for d in range(art.dof_count) if art.dof_joint[d] >= 0] if position else []
    if driven:
        actuator = ET.SubElement(root, "actuator")
        custom = ET.SubElement(root, "custom")
        for d in driven:
            name = art.dof_names[d]
            fmax = art.joint_max_force[art.dof_joint[d]]
            a = {"name": name, "joint": name, "kp": _f(art.dof_stiffness[d]),
                 "forcerange": _v((-fmax, fmax))}
            if np.isfinite(art.dof_lower[d]) and np.isfinite(art.dof_upper[d]):
                a["ctrlrange"] = _v((art.dof_lower[d], art.dof_upper[d]))
            ET.SubElement(actuator, "position", a)
            ET.SubElement(custom, "numeric", name=DRIVE_DAMPING_PREFIX + name,
                          data=_f(art.dof_drive_damping[d]))

    ET.indent(root)
    text = ET.tostring(root, encoding="unicode") + "\n"
    if path is not None:
        _write_atomic(Path(path), text)
    return text


def _export_hfield(root: ET.Element, terrain) -> tuple[float, float, float]:
    """the terrain as ``<asset><hfield name="terrain">``; returns the floor geom's position.
    MuJoCo: the elevation's first row is the grid's last (largest y), the data is normalised to
    [0, 1] and scaled by size[2] above the geom's z; the grid spans +-size[0], +-size[1]."""
    h = np.asarray(terrain.heights, dtype=float)
    lo, hi = float(h.min()), float(h.max())
    span = max(hi - lo, 1e-9)
    rx, ry = 0.5 * (terrain.nx - 1) * terrain.dx, 0.5 * (terrain.ny - 1) * terrain.dy
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "hfield", name="terrain", nrow=str(terrain.ny), ncol=str(terrain.nx),
                  size=_v((rx, ry, span, max(0.1, span))),
                  elevation=" ".join("%.9g" % v for v in ((h[::-1] - lo) / span).ravel()))
    return terrain.x0 + rx, terrain.y0 + ry, lo


def _export_geom(art: Articulation, g: int, body: ET.Element) -> None:
    t = int(art.geom_type[g])
    size = art.geom_size[g]
    b = art.body_names[art.geom_body[g]]
    k = int(np.count_nonzero(art.geom_body[:g] == art.geom_body[g]))
    if t == GEOM_CAPSULE:
        attrs = {"name": f"{b}:capsule{k}", "type": "capsule", "size": _v(size[:2])}
    elif t == GEOM_SPHERE:
        attrs = {"name": f"{b}:sphere{k}", "type": "sphere", "size": _v(size[:1])}
    elif t == GEOM_BOX:
        attrs = {"name": f"{b}:box{k}", "type": "box", "size": _v(size)}
    else:
        raise ValueError(f"geom {g}: unknown geom type {t}")
    attrs["pos"] = _v(art.geom_pos[g])
    if tuple(art.geom_quat[g]) != (0.0, 0.0, 0.0, 1.0):
        attrs["quat"] = _wxyz(art.geom_quat[g])
    if not art.geom_contact[g]:
        attrs.update(contype="0", conaffinity="0")
    ET.SubElement(body, "geom", attrs)


def _write_atomic(path: Path, text: str) -> None:
    """write to a temporary file beside ``path`` and rename it, so no half file is left"""
    from ..rundir import atomic_write_text

    atomic_write_text(path, text)


# --------------------------------------------------------------------------------------
# import


def load_mjcf(path: str | os.PathLike, *, drive_defaults: DriveSpec | None = None) -> Articulation:
    """Import an MJCF humanoid from a file; see :func:`parse_mjcf`."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CharacterError(f"{p}: cannot read: {e}") from None
    return parse_mjcf(text, str(p), drive_defaults=drive_defaults)


def parse_mjcf(text: str, source: str = "<mjcf>", *, drive_defaults: DriveSpec | None = None) -> Articulation:
    """Import an MJCF humanoid (MJCF text; ``source`` names it in messages).

    Read: ``<compiler>`` (angle, eulerseq, autolimits, inertiafromgeom, inertiagrouprange,
    settotalmass), ``<default>`` classes (nested, ``class`` and ``childclass``), one root body
    with a free joint and its subtree; hinge and ball joints (pos, axis, range, limited,
    armature, damping); capsule, sphere and box geoms (size, pos, ``fromto``, and quat,
    axisangle, euler, xyaxes or zaxis); ``<inertial>`` or mass properties from the geoms as
    MuJoCo computes them (density 1000 kg/m^3 unless a geom gives density or mass); actuators
    on joints.

    Actuators become drives of the part that holds their joint (a part with an actuator on
    any of its axes is driven on all of them; where several act on one part the largest
    values are used): a ``<position>`` actuator gives stiffness kp, damping kv and maximum
    torque max|forcerange|; a ``<motor>`` gives maximum torque |gear| * max|ctrlrange| (or
    max|forcerange|) with stiffness and damping from ``drive_defaults`` (default
    :class:`DriveSpec`, the thesis' drive), which also gives the maximum torque where the
    file sets no limit.  Other actuators are not mapped (no drive, with a warning).

    Errors (:class:`CharacterError`, naming the file, line and element): meshes and other
    geom types, slide joints, spatial tendons and actuators on tendons, equality
    constraints, includes, bodies without mass.  Skipped with one :class:`MJCFWarning`:
    cameras, lights, sites, sensors, keyframes, contact pairs and excludes, fixed tendons
    (their coupled joint limits), passive joint stiffness and friction loss, world geoms
    other than a floor plane at z = 0.
    """
    return _Importer(_parse_xml(text, source), source, drive_defaults or DriveSpec()).articulation()


@dataclass
class _Node:
    """an XML element with its line number (ElementTree keeps none)"""

    tag: str
    attrib: dict[str, str]
    line: int
    children: list["_Node"] = field(default_factory=list)


def _parse_xml(text: str, source: str) -> _Node:
    parser = xml.parsers.expat.ParserCreate()
    top: list[_Node] = []
    stack: list[_Node] = []

    def start(tag, attrib):
        node = _Node(tag, attrib, parser.CurrentLineNumber)
        (stack[-1].children if stack else top).append(node)
        stack.append(node)

    def refuse(*_args):  # entity expansion ("billion laughs") and external entities: no DTDs at all
        raise CharacterError(f"{source}: line {parser.CurrentLineNumber}: a DOCTYPE or entity declaration; "
                             "MJCF needs none and diffwalk refuses them (entity expansion, external files)")

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    parser.ExternalEntityRefHandler = refuse
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    try:
        parser.Parse(text, True)
    except xml.parsers.expat.ExpatError as e:
        raise CharacterError(
            f"{source}: line {e.lineno}: not valid XML: {xml.parsers.expat.ErrorString(e.code)}"
        ) from None
    if not top:
        raise CharacterError(f"{source}: no XML element")
    if top[0].tag != "mujoco":
        raise CharacterError(f"{source}: line {top[0].line}: expected <mujoco> as the top element, got <{top[0].tag}>")
    return top[0]


_ACTUATORS = {"general", "motor", "position", "velocity", "intvelocity", "damper", "cylinder",
              "muscle", "adhesion", "plugin"}
_IGNORED_TOP = {"option", "size", "visual", "statistic", "asset"}  # no effect on the character
_UNSUPPORTED = {"include", "deformable", "extension", "frame", "composite", "flexcomp",
                "replicate", "attach", "plugin", "skin", "flex"}
_GEOM_TYPES = ("sphere", "capsule", "box")


@dataclass
class _Body:
    """a body as read, before the actuators are known"""

    name: str
    parent: str | None
    pos: tuple
    quat: tuple
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    geoms: list[GeomSpec]
    axes: list[AxisSpec]


class _Importer:
    def __init__(self, root: _Node, source: str, drive_defaults: DriveSpec):
        self.root = root
        self.source = source
        self.drive_defaults = drive_defaults
        self.degree = True
        self.eulerseq = "xyz"
        self.autolimits = True
        self.inertiafromgeom = "auto"
        self.group_range = (0, 5)
        self.settotalmass = -1.0
        self.defaults: dict[str, dict[str, dict[str, str]]] = {}
        self.skipped: dict[str, list[str]] = {}
        self.bodies: list[_Body] = []
        self.joints: dict[str, tuple[int, list[int]]] = {}  # joint name -> (body, its axes)

    # messages -----------------------------------------------------------------------------
    def error(self, node: _Node, msg: str) -> NoReturn:
        name = node.attrib.get("name")
        what = f"<{node.tag} name={name!r}>" if name else f"<{node.tag}>"
        raise CharacterError(f"{self.source}: line {node.line}: {what}: {msg}")

    def skip(self, what: str, node: _Node | None = None, name: str | None = None):
        """note something not imported, for the one warning at the end"""
        if name is None and node is not None:
            name = node.attrib.get("name") or f"(line {node.line})"
        self.skipped.setdefault(what, []).append(name or "")

    # attribute readers --------------------------------------------------------------------
    def floats(self, node: _Node, attrs: dict, key: str, n: int | None, default=None) -> np.ndarray | None:
        if key not in attrs:
            return None if default is None else np.array(default, dtype=float)
        try:
            v = np.array([float(x) for x in attrs[key].split()], dtype=float)
        except ValueError:
            self.error(node, f"attribute {key}={attrs[key]!r}: expected numbers")
        if n is not None and v.size != n:
            self.error(node, f"attribute {key}={attrs[key]!r}: expected {n} numbers")
        if not np.all(np.isfinite(v)):
            self.error(node, f"attribute {key}={attrs[key]!r}: expected finite numbers")
        return v

    def number(self, node: _Node, attrs: dict, key: str, default: float) -> float:
        return float(self.floats(node, attrs, key, 1, [default])[0])

    def choice(self, node: _Node, attrs: dict, key: str, default: str, allowed=("true", "false")) -> str:
        v = attrs.get(key, default)
        if v not in allowed:
            self.error(node, f"attribute {key}={v!r}: expected one of {', '.join(allowed)}")
        return v

    def angle(self, x):
        return np.radians(x) if self.degree else np.asarray(x, dtype=float)

    def orientation(self, node: _Node, attrs: dict) -> np.ndarray:
        """a frame's orientation (x, y, z, w) from quat, axisangle, euler, xyaxes or zaxis"""
        keys = [k for k in ("quat", "axisangle", "euler", "xyaxes", "zaxis") if k in attrs]
        if len(keys) > 1:
            self.error(node, f"give one orientation, not {' and '.join(keys)}")
        if not keys:
            return np.array([0.0, 0.0, 0.0, 1.0])
        k = keys[0]
        if k == "quat":
            w, x, y, z = self.floats(node, attrs, k, 4)
            q = np.array([x, y, z, w])
        elif k == "axisangle":
            v = self.floats(node, attrs, k, 4)
            q = quat_from_axis_angle(self.unit(node, v[:3], k), float(self.angle(v[3])))
        elif k == "euler":
            q = self.euler(node, self.angle(self.floats(node, attrs, k, 3)))
        elif k == "xyaxes":
            v = self.floats(node, attrs, k, 6)
            x = self.unit(node, v[:3], k)
            y = self.unit(node, v[3:] - x * np.dot(x, v[3:]), k)
            q = quat_from_matrix(np.stack([x, y, np.cross(x, y)], axis=1))
        else:
            q = _z2quat(self.unit(node, self.floats(node, attrs, k, 3), k))
        n = np.linalg.norm(q)
        if n < 1e-12:
            self.error(node, f"attribute {k}: zero quaternion")
        return q / n

    def unit(self, node: _Node, v: np.ndarray, key: str) -> np.ndarray:
        n = np.linalg.norm(v)
        if n < 1e-12:
            self.error(node, f"attribute {key}: zero vector")
        return v / n

    def euler(self, node: _Node, angles: np.ndarray) -> np.ndarray:
        """MuJoCo's euler: lower-case axes rotate with the frame, upper-case ones are fixed"""
        q = np.array([0.0, 0.0, 0.0, 1.0])
        for c, a in zip(self.eulerseq, angles):
            r = quat_from_axis_angle(np.eye(3)["xyz".index(c.lower())], float(a))
            q = quat_mul(q, r) if c.islower() else quat_mul(r, q)
        return q

    def attrs_of(self, node: _Node, kind: str, cls: str) -> dict[str, str]:
        """the element's attributes over its class defaults"""
        cls = node.attrib.get("class", cls)
        if cls not in self.defaults:
            self.error(node, f"unknown class {cls!r}; classes: {', '.join(self.defaults)}")
        return {**self.defaults[cls].get(kind, {}), **node.attrib}

    # sections -----------------------------------------------------------------------------
    def articulation(self) -> Articulation:
        top = self.root.children
        for node in top:
            if node.tag == "compiler":
                self.compiler(node)
        self.defaults["main"] = {}
        for node in top:
            if node.tag == "default":
                if node.attrib.get("class", "main") != "main":
                    self.error(node, "a top-level <default> is the class 'main'")
                self.default(node, "main", self.defaults["main"])
        custom: dict[str, float] = {}
        for node in top:
            if node.tag == "custom":
                for c in node.children:
                    if c.tag == "numeric" and c.attrib.get("name", "").startswith(DRIVE_DAMPING_PREFIX):
                        custom[c.attrib["name"][len(DRIVE_DAMPING_PREFIX):]] = self.number(c, c.attrib, "data", 0.0)
        worlds = [n for n in top if n.tag == "worldbody"]
        for node in top:
            if node.tag in ("compiler", "default", "custom", "worldbody", "actuator") or node.tag in _IGNORED_TOP:
                continue
            if node.tag in ("sensor", "keyframe"):
                for c in node.children:
                    self.skip(node.tag, c)
            elif node.tag == "contact":
                for c in node.children:
                    pair = "+".join(c.attrib[k] for k in ("body1", "body2") if k in c.attrib)
                    self.skip(f"contact {c.tag} (diffwalk has no self-collision)", c,
                              c.attrib.get("name") or pair or None)
            elif node.tag == "tendon":
                for c in node.children:
                    if c.tag != "fixed":
                        self.error(c, "spatial tendons are not supported")
                    self.skip("fixed tendon (its coupled joint limits)", c)
            elif node.tag == "equality":
                if node.children:
                    self.error(node.children[0], "equality constraints are not supported")
            elif node.tag in _UNSUPPORTED:
                self.error(node, "not supported")
            else:
                self.error(node, "unknown MJCF element")
        if not worlds:
            self.error(self.root, "no <worldbody>")
        for w in worlds:
            self.worldbody(w)
        if not self.bodies:
            self.error(worlds[0], "no body")
        drives = self.actuators([n for n in top if n.tag == "actuator"], custom)
        if self.settotalmass > 0:
            scale = self.settotalmass / sum(b.mass for b in self.bodies)
            for b in self.bodies:
                b.mass *= scale
                b.inertia = b.inertia * scale
        parts = [
            PartSpec(name=b.name, parent=b.parent, mass=b.mass, pos=b.pos, quat=b.quat,
                     geoms=tuple(b.geoms), axes=tuple(b.axes), com=tuple(b.com),
                     inertia=tuple(map(tuple, b.inertia)), drive=drives.get(i))
            for i, b in enumerate(self.bodies)
        ]
        if self.skipped:
            warnings.warn(
                f"{self.source}: not imported: "
                + "; ".join(f"{what}: {', '.join(names)}" for what, names in self.skipped.items()),
                MJCFWarning, stacklevel=3,
            )
        name = self.root.attrib.get("model") or Path(self.source).stem
        return compile_parts(name, parts, self.source)

    def compiler(self, node: _Node):
        a = node.attrib
        self.degree = self.choice(node, a, "angle", "degree" if self.degree else "radian",
                                   ("degree", "radian")) == "degree"
        seq = a.get("eulerseq", self.eulerseq)
        if len(seq) != 3 or any(c not in "xyzXYZ" for c in seq):
            self.error(node, f"attribute eulerseq={seq!r}: expected 3 of x, y, z, X, Y, Z")
        self.eulerseq = seq
        self.autolimits = self.choice(node, a, "autolimits", "true" if self.autolimits else "false") == "true"
        self.inertiafromgeom = self.choice(node, a, "inertiafromgeom", self.inertiafromgeom,
                                            ("true", "false", "auto"))
        if "inertiagrouprange" in a:
            lo, hi = self.floats(node, a, "inertiagrouprange", 2)
            self.group_range = (int(lo), int(hi))
        self.settotalmass = self.number(node, a, "settotalmass", self.settotalmass)
        for key, off in (("boundmass", "0"), ("boundinertia", "0"), ("balanceinertia", "false"),
                         ("alignfree", "false"), ("coordinate", "local")):
            if key in a and a[key] not in (off, "0.0"):
                self.error(node, f"attribute {key}={a[key]!r} is not supported")

    def default(self, node: _Node, cls: str, inherited: dict[str, dict[str, str]], depth: int = 1):
        """a class: its parent's attributes, updated by its own elements; then its children"""
        if depth > MAX_DEPTH:
            self.error(node, f"<default> classes nested more than {MAX_DEPTH} deep")
        own = {k: dict(v) for k, v in inherited.items()}
        for c in node.children:
            if c.tag in ("geom", "joint"):
                own.setdefault(c.tag, {}).update(c.attrib)
            elif c.tag in _ACTUATORS:
                own.setdefault("actuator", {}).update(c.attrib)  # MuJoCo keeps one actuator default
        self.defaults[cls] = own
        for c in node.children:
            if c.tag == "default":
                sub = c.attrib.get("class")
                if not sub:
                    self.error(c, "a nested <default> needs a class")
                if sub in self.defaults:
                    self.error(c, f"class {sub!r} defined twice")
                self.default(c, sub, own, depth + 1)

    def worldbody(self, node: _Node):
        for c in node.children:
            if c.tag == "body":
                if self.bodies:
                    self.error(c, f"one character per file: a second root body besides {self.bodies[0].name!r}")
                self.body(c, None, "main")
            elif c.tag == "geom":
                a = self.attrs_of(c, "geom", "main")
                pos = self.floats(c, a, "pos", 3, [0, 0, 0])
                q = self.orientation(c, a)
                if not (a.get("type") == "plane" and pos[2] == 0 and np.allclose(q, [0, 0, 0, 1])):
                    self.skip("world geom", c)
            elif c.tag in ("site", "camera", "light"):
                self.skip(c.tag, c)
            elif c.tag in ("joint", "freejoint", "inertial"):
                self.error(c, "not allowed in <worldbody>")
            elif c.tag in _UNSUPPORTED:
                self.error(c, "not supported")
            else:
                self.error(c, "unknown element in <worldbody>")

    # bodies -------------------------------------------------------------------------------
    def body(self, node: _Node, parent: str | None, childclass: str, depth: int = 1):
        if depth > MAX_DEPTH:
            self.error(node, f"bodies nested more than {MAX_DEPTH} deep")
        a = node.attrib
        childclass = a.get("childclass", childclass)
        if childclass not in self.defaults:
            self.error(node, f"unknown childclass {childclass!r}")
        if a.get("mocap") == "true":
            self.error(node, "mocap bodies are not supported")
        index = len(self.bodies)
        name = a.get("name") or f"body{index}"
        joints, geoms, inertial, children = [], [], None, []
        for c in node.children:
            if c.tag in ("joint", "freejoint"):
                joints.append(c)
            elif c.tag == "geom":
                geoms.append(c)
            elif c.tag == "inertial":
                if inertial is not None:
                    self.error(c, "a second <inertial>")
                inertial = c
            elif c.tag == "body":
                children.append(c)
            elif c.tag in ("site", "camera", "light"):
                self.skip(c.tag, c)
            elif c.tag in _UNSUPPORTED:
                self.error(c, "not supported")
            else:
                self.error(c, "unknown element in <body>")
        geom_specs, geom_mass = [], []
        for g in geoms:
            spec, mass = self.geom(g, childclass)
            geom_specs.append(spec)
            geom_mass.append(mass)
        mass, com, inertia = self.mass_properties(node, inertial, geom_specs, geom_mass)
        body = _Body(name=name, parent=parent, pos=tuple(self.floats(node, a, "pos", 3, [0, 0, 0])),
                     quat=tuple(self.orientation(node, a)), mass=mass, com=com, inertia=inertia,
                     geoms=geom_specs, axes=[])
        self.bodies.append(body)
        free = [j for j in joints
                if j.tag == "freejoint" or self.attrs_of(j, "joint", childclass).get("type") == "free"]
        if parent is None:
            if len(free) != 1 or len(joints) != 1:
                self.error(node, "the root body needs exactly one joint, a free joint")
            self.free_joint(free[0], childclass)
        else:
            if free:
                self.error(free[0], "a free joint is allowed only on the root body")
            for j in joints:
                self.joint(j, childclass, index, body)
            if len(body.axes) > 3:
                self.error(node, f"{len(body.axes)} hinge axes; at most 3 per body are supported")
        for c in children:
            self.body(c, name, childclass, depth + 1)

    def free_joint(self, node: _Node, cls: str):
        if node.tag == "joint":
            a = self.attrs_of(node, "joint", cls)
            for key in ("damping", "armature", "stiffness", "frictionloss"):
                if self.number(node, a, key, 0.0) != 0:
                    self.skip(f"free joint {key}", node)

    def joint(self, node: _Node, cls: str, index: int, body: _Body):
        a = self.attrs_of(node, "joint", cls)
        kind = a.get("type", "hinge")
        if kind not in ("hinge", "ball"):
            self.error(node, f"joint type {kind!r} is not supported (hinge and ball are)")
        jname = a.get("name", "")
        if self.number(node, a, "ref", 0.0) != 0:
            self.error(node, "a nonzero ref (reference angle) is not supported")
        for key in ("stiffness", "frictionloss"):
            if self.number(node, a, key, 0.0) != 0:
                self.skip(f"passive joint {key} (diffwalk joints have none)", node)
        limited = self.choice(node, a, "limited", "auto", ("true", "false", "auto"))
        rng = self.floats(node, a, "range", 2, [0, 0])
        has_range = bool(np.any(rng != 0))
        if limited == "auto":
            if has_range and not self.autolimits:
                self.error(node, "range without limited='true' while autolimits is false")
            limited = "true" if has_range else "false"
        rng = self.angle(rng)
        if limited == "true" and kind == "hinge" and rng[0] > rng[1]:
            self.error(node, f"range={a['range']!r}: the lower limit is above the upper")
        pos = tuple(self.floats(node, a, "pos", 3, [0, 0, 0]))
        armature = self.number(node, a, "armature", 0.0)
        damping = self.number(node, a, "damping", 0.0)
        base = jname[len(body.name) + 1:] if jname.startswith(body.name + ":") else jname
        if kind == "hinge":
            axes = [(self.unit(node, self.floats(node, a, "axis", 3, [0, 0, 1]), "axis"), base,
                     (rng[0], rng[1]) if limited == "true" else (-math.inf, math.inf))]
        else:
            lim = (-rng[1], rng[1]) if limited == "true" else (-math.inf, math.inf)
            axes = [(np.eye(3)[i], f"{base}:{c}" if base else c, lim) for i, c in enumerate("xyz")]
        first = len(body.axes)
        for axis, label, (lo, hi) in axes:
            body.axes.append(AxisSpec(axis=tuple(axis), lower=float(lo), upper=float(hi), name=label,
                                      anchor=pos, armature=armature, damping=damping))
        if jname:
            self.joints[jname] = (index, list(range(first, len(body.axes))))

    def geom(self, node: _Node, cls: str) -> tuple[GeomSpec, float]:
        """the geom and its mass [kg] for the body's inertia (0 outside inertiagrouprange)"""
        a = self.attrs_of(node, "geom", cls)
        kind = a.get("type", "sphere")
        if kind not in _GEOM_TYPES:
            self.error(node, f"geom type {kind!r} is not supported ({', '.join(_GEOM_TYPES)} are)")
        size = self.floats(node, a, "size", None, [0, 0, 0])
        if "fromto" in a:
            if kind == "sphere":
                self.error(node, "fromto is not allowed for a sphere")
            if "pos" in a and np.any(self.floats(node, a, "pos", 3) != 0):
                self.error(node, "both pos and fromto given")
            v = self.floats(node, a, "fromto", 6)
            d = v[:3] - v[3:]  # MuJoCo's local z points from 'to' to 'from'
            length = float(np.linalg.norm(d))
            if length < 1e-12:
                self.error(node, "fromto: the two points coincide")
            pos, quat, half = 0.5 * (v[:3] + v[3:]), _z2quat(d / length), 0.5 * length
        else:
            pos, quat = self.floats(node, a, "pos", 3, [0, 0, 0]), self.orientation(node, a)
            half = None
        need = {"sphere": 1, "capsule": 2, "box": 3}[kind] if half is None else 1
        if size.size < need or np.any(size[:need] <= 0):
            self.error(node, f"size: a {kind} needs {need} positive number{'s' if need > 1 else ''}")
        if np.any(np.abs(size[:need]) > MAX_LENGTH_M) or np.any(np.abs(pos) > MAX_LENGTH_M) or \
                (half is not None and half > MAX_LENGTH_M):
            self.error(node, f"a size or position beyond {MAX_LENGTH_M:g} m (its volume and inertia overflow)")
        contact = int(self.number(node, a, "contype", 1)) != 0 or int(self.number(node, a, "conaffinity", 1)) != 0
        common = dict(pos=tuple(pos), quat=tuple(quat), contact=contact)
        if kind == "sphere":
            spec = GeomSpec("sphere", radius=float(size[0]), **common)
        elif kind == "capsule":
            spec = GeomSpec("capsule", radius=float(size[0]),
                            half_length=float(size[1] if half is None else half), **common)
        else:
            ext = (size[0], size[1], size[2]) if half is None else (size[0], size[0], half)
            spec = GeomSpec("box", half_extents=tuple(float(x) for x in ext), **common)
        if a.get("shellinertia") == "true":
            self.error(node, "shellinertia is not supported")
        group = int(self.number(node, a, "group", 0))
        if not self.group_range[0] <= group <= self.group_range[1]:
            return spec, 0.0
        if "mass" in a:
            return spec, self.number(node, a, "mass", 0.0)
        return spec, self.number(node, a, "density", 1000.0) * geom_volume(spec)

    def mass_properties(self, node: _Node, inertial: _Node | None, geoms: list[GeomSpec],
                        masses: list[float]) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass [kg], com, inertia about the com in the body frame) as MuJoCo compiles them"""
        if inertial is not None and self.inertiafromgeom != "true":
            a = inertial.attrib
            if "mass" not in a or "pos" not in a:
                self.error(inertial, "needs mass and pos")
            mass = self.number(inertial, a, "mass", 0.0)
            com = self.floats(inertial, a, "pos", 3)
            if "fullinertia" in a:
                xx, yy, zz, xy, xz, yz = self.floats(inertial, a, "fullinertia", 6)
                local = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
            elif "diaginertia" in a:
                local = np.diag(self.floats(inertial, a, "diaginertia", 3))
            else:
                self.error(inertial, "needs diaginertia or fullinertia")
            R = quat_to_matrix(self.orientation(inertial, a))
            inertia = local if np.array_equal(R, np.eye(3)) else R @ local @ R.T  # exact when unrotated
        elif self.inertiafromgeom != "false":
            mass = float(sum(masses))
            if mass <= 0:
                self.error(node, "the body has no mass: give it geoms or an <inertial>")
            pos = np.array([g.pos for g in geoms])
            com = (np.array(masses)[:, None] * pos).sum(0) / mass
            inertia = np.zeros((3, 3))
            for g, m in zip(geoms, masses):
                if m > 0:
                    R = quat_to_matrix(g.quat)
                    r = np.asarray(g.pos) - com
                    inertia += R @ geom_inertia_local(g, m) @ R.T + m * (r @ r * np.eye(3) - np.outer(r, r))
        else:
            self.error(node, "no <inertial> while inertiafromgeom is false")
        if not mass > 0:
            self.error(inertial or node, f"mass must be positive, got {mass:g}")
        return mass, com, inertia

    # actuators ----------------------------------------------------------------------------
    def actuators(self, sections: list[_Node], custom: dict[str, float]) -> dict[int, DriveSpec]:
        """drives per body index; takes the exporter's drive damping out of the joint damping"""
        found: dict[int, list[tuple[float, float, float]]] = {}
        actuated: dict[int, set[int]] = {}
        dd = self.drive_defaults
        for section in sections:
            for node in section.children:
                if node.tag not in _ACTUATORS:
                    self.error(node, "unknown actuator")
                a = self.attrs_of(node, "actuator", "main")
                if "tendon" in a:
                    self.error(node, "actuators on tendons are not supported")
                jname = a.get("joint", a.get("jointinparent"))
                if jname is None:
                    self.skip(f"{node.tag} actuators without a joint", node)
                    continue
                if jname not in self.joints:
                    self.error(node, f"unknown joint {jname!r}")
                body, axes = self.joints[jname]
                gear = abs(float(self.floats(node, a, "gear", None, [1])[0]))
                flim = self.limit(node, a, "force")
                if node.tag == "motor":  # torque = gear * clamp(ctrl, ctrlrange), clamped to forcerange
                    limits = [gear * x for x in (self.limit(node, a, "ctrl"), flim) if x is not None]
                    drive = (dd.stiffness, dd.damping, min(limits) if limits else dd.max_force)
                elif node.tag == "position" and gear == 1 and self.number(node, a, "dampratio", 0.0) == 0:
                    damping = self.number(node, a, "kv", 0.0)
                    if jname in custom:
                        damping += custom[jname]
                        for k in axes:
                            self.take_damping(node, self.bodies[body], k, custom[jname])
                    drive = (self.number(node, a, "kp", 1.0), damping, dd.max_force if flim is None else flim)
                else:
                    self.skip(f"{node.tag} actuators (not mapped to a drive)", node)
                    continue
                found.setdefault(body, []).append(drive)
                actuated.setdefault(body, set()).update(axes)
        partly = [self.bodies[b].name for b, s in actuated.items() if len(s) < len(self.bodies[b].axes)]
        if partly:
            self.skip("partly actuated bodies (driven on all axes)", name=", ".join(partly))
        return {b: DriveSpec(*np.max(np.array(v), axis=0).tolist()) for b, v in found.items()}

    def limit(self, node: _Node, a: dict, what: str) -> float | None:
        """max |range| of ctrlrange or forcerange where limited, else None"""
        limited = self.choice(node, a, f"{what}limited", "auto", ("true", "false", "auto"))
        rng = self.floats(node, a, f"{what}range", 2, [0, 0])
        if limited == "false" or (limited == "auto" and not np.any(rng != 0)):
            return None
        return float(np.max(np.abs(rng)))

    def take_damping(self, node: _Node, body: _Body, k: int, drive_damping: float):
        """the passive damping of an exported axis: its joint damping less the drive's"""
        ax = body.axes[k]
        passive = ax.damping - drive_damping
        if passive < -1e-12 * max(1.0, drive_damping):
            self.error(node, f"joint damping {ax.damping:g} is less than the recorded drive damping {drive_damping:g}")
        body.axes[k] = replace(ax, damping=max(passive, 0.0))


def _z2quat(v: np.ndarray) -> np.ndarray:
    """MuJoCo's mjuu_z2quat: the shortest rotation taking +z to the unit vector v (x, y, z, w)"""
    axis = np.cross([0.0, 0.0, 1.0], v)
    s = np.linalg.norm(axis)
    axis = np.array([1.0, 0.0, 0.0]) if s < 1e-10 else axis / s
    return quat_from_axis_angle(axis, math.atan2(s, v[2]))
