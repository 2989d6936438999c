"""The compiled articulation: the one description of a character that the simulator, the
MJCF exporter, the CasADi model and the retargeter all read.

A character file (YAML, MJCF) is parsed into a list of :class:`PartSpec`; :func:`compile_parts`
turns it into an immutable :class:`Articulation` of numpy arrays.

Conventions (see DESIGN.md): SI units, Z-up, X forward, Y left, right-handed; quaternions in
(x, y, z, w) order.  Bodies are in depth-first pre-order (children in file order), MuJoCo's body
order, so every parent comes before its children; body 0 is the root and has a free joint.
Every other body has a chain of 0-3 hinge axes at its joint anchor; its frame is
``parent_frame * (body_pos, body_quat) * R(a1, q1) * R(a2, q2) * ...`` where each rotation
turns about its axis (in the body frame) through its anchor (in the body frame).  This is
MuJoCo's convention for several hinge joints in one body.

Generalized coordinates ``q`` (nq = 7 + hinges): root position [m], root orientation
quaternion (x, y, z, w), hinge angles [rad].  Generalized velocities ``qd`` (nv = 6 + hinges):
root linear velocity in the world frame [m/s], root angular velocity in the root's body frame
[rad/s] (MuJoCo's free-joint convention), hinge rates [rad/s].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..errors import OneLineError

SHAPES = ("capsule", "sphere", "box")
MAX_LENGTH_M = 1e6
"""largest position or size [m] in a character (beyond it, inertias overflow)"""
GEOM_CAPSULE, GEOM_SPHERE, GEOM_BOX = 0, 1, 2


class CharacterError(OneLineError, ValueError):
    """A character description is invalid; the message (one line) names the file and the key."""


@dataclass(frozen=True)
class AxisSpec:
    """One hinge axis of a joint."""

    axis: tuple[float, float, float]
    """unit axis in the part's frame"""
    lower: float
    """lower limit [rad]"""
    upper: float
    """upper limit [rad]"""
    name: str = ""
    """axis label as written in the character file (``x``, ``-y``, ...)"""
    anchor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """point the axis passes through, in the part's frame [m]"""
    armature: float | None = None
    """rotor inertia added to the mass matrix diagonal [kg m^2]; None: the joint's"""
    damping: float | None = None
    """passive joint damping [N m s/rad]; None: the joint's"""


@dataclass(frozen=True)
class GeomSpec:
    """A collision and display shape attached to a part, in the part's frame."""

    shape: str
    """``capsule``, ``sphere`` or ``box``"""
    radius: float = 0.0
    """capsule and sphere radius [m]"""
    half_length: float = 0.0
    """capsule half length of the segment (without the caps) [m]"""
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """box half extents [m]"""
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """centre in the part frame [m]"""
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """orientation in the part frame (x, y, z, w); a capsule's segment is along its local z"""
    contact: bool = True
    """whether the shape touches the ground"""


@dataclass(frozen=True)
class DriveSpec:
    """The thesis' joint drive: implicit spring-damper toward target angles."""

    stiffness: float = 40000.0
    """spring [N m/rad]"""
    damping: float = 5000.0
    """damper [N m s/rad]"""
    max_force: float = 20000.0
    """maximum drive torque at strength 1 [N m]"""


@dataclass(frozen=True)
class PartSpec:
    """One bodypart as a character file describes it."""

    name: str
    parent: str | None
    mass: float
    """[kg]"""
    pos: tuple[float, float, float]
    """joint anchor (part frame origin) in the parent's frame at rest [m]; root: world"""
    geoms: tuple[GeomSpec, ...]
    axes: tuple[AxisSpec, ...] = ()
    """hinge axes in order of application; empty: welded to the parent (root: free)"""
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """part frame orientation in the parent's frame at rest (x, y, z, w)"""
    com: tuple[float, float, float] | None = None
    """centre of mass in the part frame [m]; None: from the geoms (volume weighted)"""
    inertia: tuple[tuple[float, float, float], ...] | None = None
    """3x3 inertia about the centre of mass in the part frame [kg m^2]; None: from the geoms"""
    drive: DriveSpec | None = None
    """None: the part is not driven (the root, welded parts, or a passive joint)"""
    armature: float = 0.0
    damping: float = 0.0
    fall_contact: bool | None = None
    """True: this part touching the ground is a fall (DeepMimic's ``EnableFallContact``);
    None: not said (the character then has no fall-contact flags unless another part says)"""


@dataclass(frozen=True)
class StrengthPreset:
    """A named set of drive gains and torque limits of a character (``strength:`` in a
    character file): ``thesis`` (the thesis' servo drives), ``human`` (human-scale limits)..."""

    name: str
    description: str
    stiffness: np.ndarray
    """drive spring per dof [N m/rad], shape (nv,)"""
    damping: np.ndarray
    """drive damper per dof [N m s/rad], shape (nv,)"""
    max_force: np.ndarray
    """torque limit per driven joint [N m], shape (nj,): the norm of the joint's drive torques"""


@dataclass(frozen=True)
class Articulation:
    """An immutable, compiled character. Arrays are read-only numpy arrays."""

    name: str
    body_names: tuple[str, ...]
    body_parent: np.ndarray
    """parent index per body, -1 for the root, shape (nb,)"""
    body_pos: np.ndarray
    """body frame origin in the parent frame at rest [m], shape (nb, 3); root: initial position"""
    body_quat: np.ndarray
    """body frame orientation in the parent frame (x, y, z, w), shape (nb, 4)"""
    body_mass: np.ndarray
    """[kg], shape (nb,)"""
    body_com: np.ndarray
    """centre of mass in the body frame [m], shape (nb, 3)"""
    body_inertia: np.ndarray
    """inertia about the centre of mass in the body frame [kg m^2], shape (nb, 3, 3)"""
    body_dof_start: np.ndarray
    """first hinge dof (index into qd) of each body, shape (nb,); root: 0"""
    body_dof_count: np.ndarray
    """number of dofs of each body (root: 6), shape (nb,)"""
    dof_body: np.ndarray
    """body of each dof, shape (nv,)"""
    dof_axis: np.ndarray
    """hinge axis in its body frame, shape (nv, 3); zeros for the root's 6 dofs"""
    dof_anchor: np.ndarray
    """hinge anchor in its body frame [m], shape (nv, 3)"""
    dof_lower: np.ndarray
    """[rad], shape (nv,); -inf for the root"""
    dof_upper: np.ndarray
    """[rad], shape (nv,); +inf for the root"""
    dof_armature: np.ndarray
    """[kg m^2], shape (nv,)"""
    dof_damping: np.ndarray
    """passive damping [N m s/rad], shape (nv,)"""
    dof_parent: np.ndarray
    """previous dof on the path to the root (-1 for dof 0), shape (nv,)"""
    dof_names: tuple[str, ...]
    dof_stiffness: np.ndarray
    """drive spring [N m/rad], shape (nv,); 0 where undriven"""
    dof_drive_damping: np.ndarray
    """drive damper [N m s/rad], shape (nv,); 0 where undriven"""
    dof_joint: np.ndarray
    """driven-joint index of each dof (selects its strength), -1 where undriven, shape (nv,)"""
    joint_body: np.ndarray
    """body of each driven joint, shape (nj,)"""
    joint_max_force: np.ndarray
    """maximum drive torque per driven joint [N m], shape (nj,)"""
    geom_body: np.ndarray
    """shape (ng,)"""
    geom_type: np.ndarray
    """GEOM_CAPSULE, GEOM_SPHERE or GEOM_BOX, shape (ng,)"""
    geom_size: np.ndarray
    """capsule (radius, half length, 0); sphere (radius, 0, 0); box half extents [m], (ng, 3)"""
    geom_pos: np.ndarray
    """[m], shape (ng, 3), in the body frame"""
    geom_quat: np.ndarray
    """(x, y, z, w), shape (ng, 4), in the body frame"""
    geom_contact: np.ndarray
    """bool, shape (ng,)"""
    parts: tuple[PartSpec, ...] = field(repr=False, default=())
    """the specs this was compiled from (for export)"""
    fall_contact: np.ndarray | None = None
    """bool per body, shape (nb,): ground contact of this part is a fall (early termination);
    None: the file does not say (imitation then allows feet, shins and toes by name)"""
    control_hz: float | None = None
    """the character's own control rate [1/s] (DeepMimic's controller ``UpdateRate``); None:
    SPEC's 15 Hz"""
    strength_presets: tuple[StrengthPreset, ...] = field(repr=False, default=())
    """named drive gains and torque limits the file defines (see ``with_strength``)"""
    strength: str = "file"
    """the preset the drives come from; ``file``: as the character file writes them"""

    # sizes -------------------------------------------------------------------------------
    @property
    def body_count(self) -> int:
        return len(self.body_names)

    @property
    def dof_count(self) -> int:
        """nv: generalized velocity size"""
        return int(self.dof_body.shape[0])

    @property
    def coord_count(self) -> int:
        """nq: generalized coordinate size"""
        return self.dof_count + 1

    @property
    def hinge_count(self) -> int:
        return self.dof_count - 6

    @property
    def joint_count(self) -> int:
        """number of driven joints (each has one strength action)"""
        return int(self.joint_body.shape[0])

    @property
    def action_size(self) -> int:
        """one target per driven axis plus one strength per driven joint (walker: 39)"""
        return int(np.count_nonzero(self.dof_joint >= 0)) + self.joint_count

    @property
    def observation_size(self) -> int:
        """SPEC's observation: 18 global values, 10 per bodypart, 5 per driven joint"""
        return 18 + 10 * self.body_count + 5 * self.joint_count

    @property
    def total_mass(self) -> float:
        return float(self.body_mass.sum())

    @property
    def geom_count(self) -> int:
        return int(self.geom_body.shape[0])

    def body_index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise CharacterError(
                f"{self.name}: no bodypart {name!r}; parts are {', '.join(self.body_names)}"
            ) from None

    def children(self, body: int) -> list[int]:
        return [int(b) for b in np.nonzero(self.body_parent == body)[0]]

    def dof_ancestors(self, dof: int) -> list[int]:
        """dofs on the path from ``dof`` (exclusive) to the root, nearest first"""
        out = []
        d = int(self.dof_parent[dof])
        while d >= 0:
            out.append(d)
            d = int(self.dof_parent[d])
        return out

    def rest_q(self) -> np.ndarray:
        """generalized coordinates of the rest pose (root at body_pos[0]), shape (nq,)"""
        q = np.zeros(self.coord_count)
        q[0:3] = self.body_pos[0]
        q[3:7] = self.body_quat[0]
        return q

    def replace(self, **kw) -> "Articulation":
        """a copy with some arrays replaced (e.g. masses for a parameter study)"""
        new = dataclasses.replace(self, **{k: _ro(np.asarray(v, dtype=float)) for k, v in kw.items()})
        return new

    @property
    def strength_names(self) -> tuple[str, ...]:
        """the presets ``with_strength`` accepts: ``file`` and the file's own"""
        return ("file",) + tuple(p.name for p in self.strength_presets)

    def with_strength(self, name: str) -> "Articulation":
        """The character with the drive gains and torque limits of preset ``name`` (``file``:
        as written; ``auto``: ``human`` where the file defines it, else as written)."""
        if name == "auto":
            name = "human" if any(p.name == "human" for p in self.strength_presets) else "file"
        if name == self.strength:
            return self
        if name == "file":
            base = next((p for p in self.strength_presets if p.name == "file"), None)
            if base is None:
                raise CharacterError(f"{self.name}: the drives as written are no longer known")
            preset = base
        else:
            preset = next((p for p in self.strength_presets if p.name == name), None)
            if preset is None:
                raise CharacterError(
                    f"{self.name}: no strength preset {name!r}; known: {', '.join(self.strength_names)}, auto")
        # the drives as written stay available under "file"
        keep = self.strength_presets
        if self.strength == "file" and not any(p.name == "file" for p in keep):
            keep = keep + (StrengthPreset("file", "as written in the character file", self.dof_stiffness,
                                          self.dof_drive_damping, self.joint_max_force),)
        return dataclasses.replace(self, dof_stiffness=_ro(preset.stiffness), dof_drive_damping=_ro(preset.damping),
                                   joint_max_force=_ro(preset.max_force), strength=name, strength_presets=keep)

    def role_bodies(self) -> dict[str, int]:
        """the head, hands and feet (``head``, ``hand_l``, ``hand_r``, ``foot_l``, ``foot_r``):
        by name (walker and ybot names, DeepMimic's ``neck``, ``left_wrist``, ``left_ankle``...),
        else from the rest pose: the lowest leaf of each side is its foot, the highest leaf the
        head, the leaf farthest to each side of the rest its hand"""
        names = {n: i for i, n in enumerate(self.body_names)}
        by_name = {"head": ("head", "neck", "Head"), "hand_l": ("hand_l", "left_wrist", "left_hand", "LeftHand"),
                   "hand_r": ("hand_r", "right_wrist", "right_hand", "RightHand"),
                   "foot_l": ("foot_l", "left_ankle", "left_foot", "LeftFoot"),
                   "foot_r": ("foot_r", "right_ankle", "right_foot", "RightFoot")}
        out = {}
        for role, cands in by_name.items():
            hit = next((names[c] for c in cands if c in names), None)
            if hit is not None:
                out[role] = hit
        if len(out) == len(by_name):
            return out
        X, _ = forward_kinematics(self, self.rest_q())
        leaves = [b for b in range(1, self.body_count) if not self.children(b)]
        left = [b for b in leaves if X[b, 1] > X[0, 1] + 1e-6]
        right = [b for b in leaves if X[b, 1] < X[0, 1] - 1e-6]
        if left:
            out.setdefault("foot_l", min(left, key=lambda b: X[b, 2]))
        if right:
            out.setdefault("foot_r", min(right, key=lambda b: X[b, 2]))
        if leaves:
            out.setdefault("head", max(leaves, key=lambda b: X[b, 2]))
        rest = [b for b in leaves if b not in out.values()]
        if rest:
            out.setdefault("hand_l", max(rest, key=lambda b: X[b, 1]))
            out.setdefault("hand_r", min(rest, key=lambda b: X[b, 1]))
        return out

    def fall_contact_mask(self, allowed_fragments: tuple[str, ...] = ("foot", "shin", "toe")) -> np.ndarray:
        """bool per body: ground contact of this part is a fall. The file's flags where it has
        them, else every part whose name contains none of ``allowed_fragments``."""
        if self.fall_contact is not None:
            return np.asarray(self.fall_contact, dtype=bool)
        return np.array([not any(f in n for f in allowed_fragments) for n in self.body_names])


# --------------------------------------------------------------------------------------
# inertia of the shapes (uniform density)


def geom_volume(g: GeomSpec) -> float:
    if g.shape == "sphere":
        return 4.0 / 3.0 * np.pi * g.radius**3
    if g.shape == "capsule":
        r, h = g.radius, g.half_length
        return np.pi * r * r * 2.0 * h + 4.0 / 3.0 * np.pi * r**3
    if g.shape == "box":
        a, b, c = g.half_extents
        return 8.0 * a * b * c
    raise CharacterError(f"unknown shape {g.shape!r}; expected one of {', '.join(SHAPES)}")


def geom_inertia_local(g: GeomSpec, mass: float) -> np.ndarray:
    """inertia about the geom centre in the geom's own frame, for ``mass`` [kg m^2]"""
    if g.shape == "sphere":
        i = 0.4 * mass * g.radius**2
        return np.diag([i, i, i])
    if g.shape == "box":
        a, b, c = (2.0 * np.asarray(g.half_extents)) ** 2
        return mass / 12.0 * np.diag([b + c, a + c, a + b])
    if g.shape == "capsule":
        # cylinder of half length h along z plus two hemispherical caps (as MuJoCo computes it)
        r, h = g.radius, g.half_length
        vc = np.pi * r * r * 2.0 * h
        vs = 4.0 / 3.0 * np.pi * r**3
        rho = mass / (vc + vs)
        mc, ms = rho * vc, rho * vs
        L = 2.0 * h
        izz = 0.5 * mc * r * r + 0.4 * ms * r * r
        ixx = mc * (r * r / 4.0 + L * L / 12.0) + ms * (0.4 * r * r + 0.375 * r * L + 0.25 * L * L)
        return np.diag([ixx, ixx, izz])
    raise CharacterError(f"unknown shape {g.shape!r}; expected one of {', '.join(SHAPES)}")


def quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_mul(a, b) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_from_axis_angle(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    s = np.sin(0.5 * angle)
    return np.array([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(0.5 * angle)])


def quat_from_matrix(m) -> np.ndarray:
    m = np.asarray(m, dtype=float)
    t = np.trace(m)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def part_mass_properties(p: PartSpec) -> tuple[np.ndarray, np.ndarray]:
    """(com, inertia about com) of a part in its frame, from the spec or its geoms"""
    geoms = [g for g in p.geoms]
    vols = np.array([geom_volume(g) for g in geoms]) if geoms else np.zeros(0)
    if p.com is not None:
        com = np.asarray(p.com, dtype=float)
    elif geoms and vols.sum() > 0:
        com = (vols[:, None] * np.array([g.pos for g in geoms])).sum(0) / vols.sum()
    else:
        com = np.zeros(3)
    if p.inertia is not None:
        return com, np.asarray(p.inertia, dtype=float)
    if not geoms or vols.sum() <= 0:
        # a point mass with a tiny isotropic inertia keeps the mass matrix positive definite
        i = 1e-4 * p.mass
        return com, np.diag([i, i, i])
    inertia = np.zeros((3, 3))
    for g, v in zip(geoms, vols):
        m = p.mass * v / vols.sum()
        R = quat_to_matrix(g.quat)
        ic = R @ geom_inertia_local(g, m) @ R.T
        r = np.asarray(g.pos) - com
        inertia += ic + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    return com, inertia


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def compile_parts(name: str, parts: list[PartSpec], source: str = "<character>", *,
                  presets: dict[str, tuple[str, dict[str, DriveSpec]]] | None = None,
                  control_hz: float | None = None) -> Articulation:
    """Validate a part list and compile it. Errors name ``source`` and the part.

    ``presets``: strength presets, name -> (description, drive per driven part name); a driven
    part the preset leaves out keeps its own drive. ``control_hz``: the character's control rate."""
    if not parts:
        raise CharacterError(f"{source}: no parts")
    by_name: dict[str, PartSpec] = {}
    for p in parts:
        if p.name in by_name:
            raise CharacterError(f"{source}: parts.{p.name}: duplicate part name")
        by_name[p.name] = p
    for p in parts:
        if p.parent is not None and p.parent not in by_name:
            raise CharacterError(
                f"{source}: parts.{p.name}.parent: unknown part {p.parent!r}; known parts: "
                + ", ".join(by_name)
            )
        if not (np.isfinite(p.mass) and p.mass > 0):
            raise CharacterError(f"{source}: parts.{p.name}.mass: must be positive, got {p.mass}")
        for k, a in enumerate(p.axes):
            if not a.lower <= a.upper:
                raise CharacterError(
                    f"{source}: parts.{p.name}.joint[{k}]: lower limit {np.degrees(a.lower):g} > "
                    f"upper limit {np.degrees(a.upper):g}"
                )
            if not 1e-9 < np.linalg.norm(a.axis) < 1e150:  # zero, or so long that it overflows
                raise CharacterError(f"{source}: parts.{p.name}.joint[{k}]: zero axis (or one of overflowing length)")
        axis_names = [a.name or str(k) for k, a in enumerate(p.axes)]
        for k, n in enumerate(axis_names):
            if n in axis_names[:k]:
                raise CharacterError(f"{source}: parts.{p.name}.joint[{k}]: duplicate axis name {n!r}")
        if not np.linalg.norm(p.quat) > 1e-12:
            raise CharacterError(f"{source}: parts.{p.name}.quat: zero quaternion")
        lengths = [*p.pos, *(x for a in p.axes for x in a.anchor), *(p.com or ()),
                   *(x for g in p.geoms for x in (g.radius, g.half_length, *g.half_extents, *g.pos))]
        if lengths and not max(abs(x) for x in lengths) <= MAX_LENGTH_M:
            raise CharacterError(f"{source}: parts.{p.name}: a position or size beyond {MAX_LENGTH_M:g} m "
                                 f"(wrong units?)")
        for k, g in enumerate(p.geoms):
            if not np.linalg.norm(g.quat) > 1e-12:
                raise CharacterError(f"{source}: parts.{p.name}.shape[{k}]: zero quaternion")
            if g.shape not in SHAPES:
                raise CharacterError(
                    f"{source}: parts.{p.name}.shape[{k}]: unknown shape {g.shape!r}; expected one of "
                    + ", ".join(SHAPES)
                )
        if p.parent is None and p.axes:
            raise CharacterError(f"{source}: parts.{p.name}.joint: the root has a free joint; give no axes")
    # cycles: following the parents from any part must end at a root; each part is walked
    # once (a chain of n parts costs n steps, not n^2 or n^3)
    ends_at_root: set[str] = set()
    for p in parts:
        chain, on_chain = [p.name], {p.name: 0}
        while chain[-1] not in ends_at_root and by_name[chain[-1]].parent is not None:
            parent = by_name[chain[-1]].parent
            if parent in on_chain:
                cycle = chain[on_chain[parent]:] + [parent]
                shown = cycle if len(cycle) <= 12 else cycle[:5] + ["..."] + cycle[-5:]
                raise CharacterError(
                    f"{source}: parts.{cycle[0]}.parent: cycle {' -> '.join(shown)}"
                )
            on_chain[parent] = len(chain)
            chain.append(parent)
        ends_at_root.update(chain)
    roots = [p for p in parts if p.parent is None]
    if len(roots) != 1:  # at least one: without cycles every chain ends at a root
        raise CharacterError(
            f"{source}: parts.{roots[1].name}.parent: a second root part (parent: null) besides "
            f"{roots[0].name!r}; expected exactly one"
        )
    # depth-first pre-order from the root, children in file order: parents come before their
    # children, and this is MuJoCo's body order for the same tree, so q and qd have the same
    # layout as MuJoCo's qpos and qvel of the exported model
    children: dict[str, list[PartSpec]] = {p.name: [] for p in parts}
    for p in parts:
        if p.parent is not None:
            children[p.parent].append(p)
    order: list[PartSpec] = []
    stack = [roots[0]]
    while stack:
        p = stack.pop()
        order.append(p)
        stack.extend(reversed(children[p.name]))
    index = {p.name: i for i, p in enumerate(order)}

    nb = len(order)
    body_parent = np.array([-1 if p.parent is None else index[p.parent] for p in order], dtype=np.int32)
    body_pos = np.array([p.pos for p in order], dtype=float)
    body_quat = np.array([np.asarray(p.quat) / np.linalg.norm(p.quat) for p in order], dtype=float)
    body_mass = np.array([p.mass for p in order], dtype=float)
    coms, inertias = zip(*[part_mass_properties(p) for p in order])

    dof_body, dof_axis, dof_anchor, lo, hi, arm, damp, names = [], [], [], [], [], [], [], []
    stiff, ddamp, djoint = [], [], []
    joint_body, joint_max = [], []
    start, count = [], []
    root = order[0]
    for k, lab in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        dof_body.append(0)
        dof_axis.append((0.0, 0.0, 0.0))
        dof_anchor.append((0.0, 0.0, 0.0))
        lo.append(-np.inf)
        hi.append(np.inf)
        arm.append(0.0)
        damp.append(0.0)
        names.append(f"{root.name}:{lab}")
        stiff.append(0.0)
        ddamp.append(0.0)
        djoint.append(-1)
    start.append(0)
    count.append(6)
    for b, p in enumerate(order[1:], start=1):
        start.append(len(dof_body))
        count.append(len(p.axes))
        j = -1
        if p.axes and p.drive is not None:
            j = len(joint_body)
            joint_body.append(b)
            joint_max.append(p.drive.max_force)
        for k, a in enumerate(p.axes):
            ax = np.asarray(a.axis, dtype=float)
            dof_body.append(b)
            dof_axis.append(tuple(ax / np.linalg.norm(ax)))
            dof_anchor.append(a.anchor)
            lo.append(a.lower)
            hi.append(a.upper)
            arm.append(p.armature if a.armature is None else a.armature)
            damp.append(p.damping if a.damping is None else a.damping)
            names.append(f"{p.name}:{a.name or k}")
            stiff.append(p.drive.stiffness if j >= 0 else 0.0)
            ddamp.append(p.drive.damping if j >= 0 else 0.0)
            djoint.append(j)
    nv = len(dof_body)
    # dof parent: previous dof in the same body, else last dof of the nearest ancestor with dofs
    last_dof = [-1] * nb
    dof_parent = np.full(nv, -1, dtype=np.int32)
    for b in range(nb):
        s, c = start[b], count[b]
        prev = -1
        a = int(body_parent[b])
        while a >= 0 and prev < 0:
            prev = last_dof[a]
            a = int(body_parent[a])
        for d in range(s, s + c):
            dof_parent[d] = prev
            prev = d
        last_dof[b] = prev if c > 0 else (last_dof[body_parent[b]] if b > 0 else -1)

    g_body, g_type, g_size, g_pos, g_quat, g_contact = [], [], [], [], [], []
    for b, p in enumerate(order):
        for g in p.geoms:
            g_body.append(b)
            g_type.append(SHAPES.index(g.shape))
            if g.shape == "capsule":
                g_size.append((g.radius, g.half_length, 0.0))
            elif g.shape == "sphere":
                g_size.append((g.radius, 0.0, 0.0))
            else:
                g_size.append(tuple(g.half_extents))
            g_pos.append(g.pos)
            g_quat.append(np.asarray(g.quat) / np.linalg.norm(g.quat))
            g_contact.append(bool(g.contact))

    fall = None
    if any(p.fall_contact is not None for p in order):
        fall = _ro(np.array([bool(p.fall_contact) for p in order], dtype=bool))
    compiled_presets = []
    for pname, (desc, drives) in (presets or {}).items():
        unknown = sorted(set(drives) - set(by_name))
        if unknown:
            raise CharacterError(f"{source}: strength.{pname}: unknown part {unknown[0]!r}")
        undriven = sorted(n for n in drives if by_name[n].drive is None or not by_name[n].axes)
        if undriven:
            raise CharacterError(f"{source}: strength.{pname}.parts.{undriven[0]}: the part has no drive")
        st = np.array(stiff, dtype=float)
        dd = np.array(ddamp, dtype=float)
        mf = np.array(joint_max, dtype=float)
        for j, b in enumerate(joint_body):
            p = order[b]
            drv = drives.get(p.name)
            if drv is None:
                continue
            mf[j] = drv.max_force
            s0 = start[b]
            st[s0:s0 + count[b]] = drv.stiffness
            dd[s0:s0 + count[b]] = drv.damping
        compiled_presets.append(StrengthPreset(pname, desc, _ro(st), _ro(dd), _ro(mf)))
    if control_hz is not None and not (np.isfinite(control_hz) and control_hz > 0):
        raise CharacterError(f"{source}: control rate must be positive, got {control_hz}")
    # values that are finite one by one can still overflow together (a mass of 1e300 in an
    # inertia, a position of 1e300 in a centre of mass): the compiled model must be finite
    for what, per_body in (("pos", body_pos), ("quat", body_quat), ("com", coms), ("inertia", inertias)):
        bad = [b for b, v in enumerate(per_body) if not np.all(np.isfinite(v))]
        if bad:
            raise CharacterError(f"{source}: parts.{order[bad[0]].name}: its {what} is not finite (values too large "
                                 f"or a zero quaternion)")
    for g, b in enumerate(g_body):
        if not np.all(np.isfinite(np.r_[g_size[g], g_pos[g], g_quat[g]])):
            raise CharacterError(f"{source}: parts.{order[b].name}: a shape's size, centre or orientation is not "
                                 f"finite (values too large or a zero quaternion)")
    for d, b in enumerate(dof_body):
        if not np.all(np.isfinite(np.r_[dof_axis[d], dof_anchor[d], stiff[d], ddamp[d], arm[d], damp[d]])):
            raise CharacterError(f"{source}: parts.{order[b].name}: a joint axis, anchor, drive gain, armature or "
                                 f"damping is not finite")

    return Articulation(
        name=name,
        fall_contact=fall,
        control_hz=None if control_hz is None else float(control_hz),
        strength_presets=tuple(compiled_presets),
        body_names=tuple(p.name for p in order),
        body_parent=_ro(body_parent),
        body_pos=_ro(body_pos),
        body_quat=_ro(body_quat),
        body_mass=_ro(body_mass),
        body_com=_ro(np.array(coms)),
        body_inertia=_ro(np.array(inertias)),
        body_dof_start=_ro(np.array(start, dtype=np.int32)),
        body_dof_count=_ro(np.array(count, dtype=np.int32)),
        dof_body=_ro(np.array(dof_body, dtype=np.int32)),
        dof_axis=_ro(np.array(dof_axis, dtype=float)),
        dof_anchor=_ro(np.array(dof_anchor, dtype=float)),
        dof_lower=_ro(np.array(lo, dtype=float)),
        dof_upper=_ro(np.array(hi, dtype=float)),
        dof_armature=_ro(np.array(arm, dtype=float)),
        dof_damping=_ro(np.array(damp, dtype=float)),
        dof_parent=_ro(dof_parent),
        dof_names=tuple(names),
        dof_stiffness=_ro(np.array(stiff, dtype=float)),
        dof_drive_damping=_ro(np.array(ddamp, dtype=float)),
        dof_joint=_ro(np.array(djoint, dtype=np.int32)),
        joint_body=_ro(np.array(joint_body, dtype=np.int32)),
        joint_max_force=_ro(np.array(joint_max, dtype=float)),
        geom_body=_ro(np.array(g_body, dtype=np.int32)),
        geom_type=_ro(np.array(g_type, dtype=np.int32)),
        geom_size=_ro(np.array(g_size, dtype=float).reshape(-1, 3)),
        geom_pos=_ro(np.array(g_pos, dtype=float).reshape(-1, 3)),
        geom_quat=_ro(np.array(g_quat, dtype=float).reshape(-1, 4)),
        geom_contact=_ro(np.array(g_contact, dtype=bool)),
        parts=tuple(order),
    )


# --------------------------------------------------------------------------------------
# reference kinematics in numpy (used by retargeting, tests and exporters)


def contact_points(art: Articulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact spheres of the geoms: (body (n,), centre in the body frame (n, 3), radius (n,)).

    Spheres are one point; capsules the two cap centres (their lowest point is always at a
    cap); boxes their 8 corners with radius 0.
    """
    bodies, local, radius = [], [], []
    for g in range(art.geom_count):
        if not art.geom_contact[g]:
            continue
        b = int(art.geom_body[g])
        R = quat_to_matrix(art.geom_quat[g])
        c = art.geom_pos[g]
        size = art.geom_size[g]
        t = int(art.geom_type[g])
        if t == GEOM_SPHERE:
            pts, r = [c], size[0]
        elif t == GEOM_CAPSULE:
            ax = R @ np.array([0.0, 0.0, size[1]])
            pts, r = [c - ax, c + ax], size[0]
        elif t == GEOM_BOX:
            pts, r = [], 0.0
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        pts.append(c + R @ (size * np.array([sx, sy, sz])))
        else:
            raise CharacterError(f"{art.name}: unknown geom type {t}")
        for p in pts:
            bodies.append(b)
            local.append(p)
            radius.append(r)
    return (np.array(bodies, dtype=np.int32), np.array(local, dtype=float).reshape(-1, 3),
            np.array(radius, dtype=float))


def forward_kinematics(art: Articulation, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World body frames for generalized coordinates.

    q: shape (..., nq). Returns (pos (..., nb, 3) [m], rot (..., nb, 3, 3)).
    """
    q = np.asarray(q, dtype=float)
    batch = q.shape[:-1]
    qf = q.reshape(-1, q.shape[-1])
    n = qf.shape[0]
    nb = art.body_count
    pos = np.zeros((n, nb, 3))
    rot = np.zeros((n, nb, 3, 3))
    root_q = qf[:, 3:7] / np.linalg.norm(qf[:, 3:7], axis=1, keepdims=True)
    pos[:, 0] = qf[:, 0:3]
    rot[:, 0] = _quat_to_matrix_batch(root_q)
    for b in range(1, nb):
        p = art.body_parent[b]
        Rb = rot[:, p] @ quat_to_matrix(art.body_quat[b])
        xb = pos[:, p] + np.einsum("nij,j->ni", rot[:, p], art.body_pos[b])
        s, c = art.body_dof_start[b], art.body_dof_count[b]
        for d in range(s, s + c):
            angle = qf[:, d + 1]
            anchor_w = xb + np.einsum("nij,j->ni", Rb, art.dof_anchor[d])
            Rj = _axis_angle_batch(art.dof_axis[d], angle)
            Rnew = Rb @ Rj
            # rotation about the anchor: x' = anchor - Rnew * anchor_local
            xb = anchor_w - np.einsum("nij,j->ni", Rnew, art.dof_anchor[d])
            Rb = Rnew
        pos[:, b] = xb
        rot[:, b] = Rb
    return pos.reshape(batch + (nb, 3)), rot.reshape(batch + (nb, 3, 3))


def body_com_positions(art: Articulation, q: np.ndarray) -> np.ndarray:
    """World centre of mass of each body, shape (..., nb, 3)"""
    pos, rot = forward_kinematics(art, q)
    return pos + np.einsum("...bij,bj->...bi", rot, art.body_com)


def _quat_to_matrix_batch(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    m = np.empty((q.shape[0], 3, 3))
    m[:, 0, 0] = 1 - 2 * (y * y + z * z)
    m[:, 0, 1] = 2 * (x * y - z * w)
    m[:, 0, 2] = 2 * (x * z + y * w)
    m[:, 1, 0] = 2 * (x * y + z * w)
    m[:, 1, 1] = 1 - 2 * (x * x + z * z)
    m[:, 1, 2] = 2 * (y * z - x * w)
    m[:, 2, 0] = 2 * (x * z - y * w)
    m[:, 2, 1] = 2 * (y * z + x * w)
    m[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def _axis_angle_batch(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    s = np.sin(angle)[:, None, None]
    c = np.cos(angle)[:, None, None]
    return np.eye(3)[None] + s * K[None] + (1 - c) * (K @ K)[None]
