"""Retargeting a motion clip to a character: ``Clip`` -> :class:`~diffwalk.motion.reference.Reference`.

What it does, in order:

1. **Joint maps.**  The clip's skeleton convention is detected from its joint names (built-in
   maps in ``diffwalk/motion/maps``: CMU/Biovision, Mixamo, Bandai Namco, MotionBuilder, CMU ASF,
   DeepMimic; user maps in the project's ``mocap/maps``), or a map is given.  The character's
   parts are found by canonical name (``thigh_l``...; a user map's ``parts:`` overrides).  The
   retarget needs the hips, thighs, shins, feet, upper arms, forearms and hands on both sides;
   toes and head are used when both skeletons have them.  What cannot be mapped is listed in
   one :class:`MotionError`, with the clip's joints and the character's parts.
2. **Resampling** to the output rate (default :data:`REFERENCE_FPS` = 75 Hz, the simulator's
   physics rate: every physics step has its reference frame; the 15 Hz decisions are every 5th).
3. **Key points** (the same anatomical points on both skeletons, :data:`KEYPOINTS`): hip joints,
   knees, ankles, toes, shoulder joints, elbows, wrists, head joint, head top, organised as a
   tree from the mid-hip point (mid-hip -> hips -> knees -> ankles -> toes; mid-hip ->
   mid-shoulder -> shoulders -> elbows -> wrists; mid-shoulder -> head -> head top).
4. **Scaling** by leg length: ``s`` = (thigh + shin of the character) / (thigh + shin of the
   clip); the clip's mid-hip trajectory (root translation and, through the hip line, heading)
   is scaled by ``s``.
5. **Proportion-normalised targets** ("align rest poses"): every key point's target is its tree
   parent's target plus *the character's* segment length times *the clip's* segment direction.
   So the target is the clip's pose on the character's proportions; a character with every
   joint free and no limits would match it exactly.  Three segments whose end points are defined
   differently by different skeletons are rest-aligned: the torso (mid-hip -> mid-shoulder) and
   the head segments get the sagittal angle between the clip's rest pose and the character's
   rest pose (when the clip's rest pose is upright; Bandai Namco's is not), the foot segment
   (ankle -> toe) the pitch difference between the clip's foot flat on the floor (the median
   over the frames where the clip's ankle and toe both stand still; the other foot's where one
   never does) and the character's rest foot, turned about the foot's own lateral axis (fixed
   in the clip's foot, so that a foot pointing down past the vertical at a toe-off turns the
   right way).  The pelvis up direction is also a (weak) target.
6. **Contacts** per foot from the targets: the heel (ankle) or the toe point within
   ``contact_height`` of its flat-foot height and slower than ``contact_speed``.
7. **Per-frame inverse kinematics with nlopt** (``LD_LBFGS``, bounds = the character's joint
   limits, exact reverse-mode gradients from :mod:`diffwalk.motion.kinematics`) of one objective:
   the key points relative to the mid-hip point (what ``keypoint_error_m`` measures) and the
   mid-hip point itself, a steep extra penalty on any key point farther than
   ``excess_threshold`` from its target (a soft bound on the max error: where the joints cannot
   follow, the residual is spread over the other points instead of piling up on one), the
   pelvis up direction, an acceleration (smoothness) term against the extrapolation of the two
   previous frames, a tiny rest prior for the joint axes that no key point sees, and ground
   terms: in contact frames a smooth minimum of the foot's contact-point heights on z = 0 and
   the points that touched the floor in the previous frame held where they were (no skate) -
   or, where the clip's foot turns on the floor (a heel or toe pivot), turned with it about the
   point that the clip's foot motion keeps stillest; in every frame a penalty on any contact
   point below the floor.  Each frame starts from the extrapolated previous frames, takes a
   few projected Levenberg-Marquardt steps on that objective (it is a sum of squares, and
   L-BFGS alone needs some 100 evaluations per frame where these need 2-3), then nlopt
   finishes within the bounds in diagonally preconditioned coordinates; the result is clipped
   to the limits (a no-op up to rounding), so limit violations are zero by construction.
8. **Velocities** by central differences (one-sided at the ends): hinge and root-position
   rates, root angular velocity in the body frame from quaternion differences
   (``2 q^-1 dq/dt``, MuJoCo's free-joint convention).  Cyclic clips are detected by comparing
   the first and the last pose.

Metrics (``RetargetResult.metrics``, the JSON of ``diffwalk retarget --format json``):

- ``keypoint_error_m``: ``mean`` and ``max`` over frames and key points of the distance between
  the character's key point and its target, both relative to their own mid-hip point (the
  midpoint of the hip joints) - the residual of the IK fit to the clip's scaled, proportion-
  normalised pose.  This measures what the character's joints and limits lose, not the
  proportion differences between the actor and the character (those are in
  ``keypoint_error_scaled_m``: the same points against the clip's key points scaled by ``s``,
  mid-hip relative, for information).  ``keypoints`` lists the points measured,
  ``keypoint_error_by_point_m`` their mean errors and ``keypoint_error_worst`` where the max is
  (``frame``, ``time_s``, ``point``, ``m``).
- ``limit_violations``: number of (frame, hinge) values outside the character's limits.
- ``foot_skate_m``: for every foot in contact at two consecutive frames, the horizontal
  displacement between those frames of its body-fixed contact point that is lowest at the
  second frame; ``mean`` and ``max`` over those (foot, frame) pairs [m per frame], their number
  ``foot_frames`` and the number of distinct frames among them, ``frames``.
- ``penetration_m``: the deepest any contact shape goes below z = 0, over all frames.
- ``contact_height_m``: mean and max |height| of the lowest point of a foot in contact frames.
- ``seconds``: wall time of the retarget (``cpu_seconds``: its process CPU time).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import nlopt
import numpy as np

from ..character.articulation import (GEOM_BOX, GEOM_CAPSULE, GEOM_SPHERE, Articulation, contact_points,
                                      forward_kinematics, quat_from_matrix, quat_to_matrix)
from .clip import Clip
from .clip import forward_kinematics as clip_forward_kinematics
from .convention import CANONICAL_JOINTS, JointMap, detect_map, read_map_file
from .errors import MotionError
from .kinematics import PoseKinematics, root_matrix
from .reference import Reference
from .rotations import quat_conj, quat_mul, quat_rotate

REFERENCE_FPS = 75.0
"""default output rate [1/s]: the simulator's physics rate (diffwalk.sim.rollout.PHYSICS_HZ)"""

REQUIRED = ("hips", "thigh_l", "shin_l", "foot_l", "thigh_r", "shin_r", "foot_r",
            "upper_arm_l", "forearm_l", "hand_l", "upper_arm_r", "forearm_r", "hand_r")
"""canonical joints that both the clip and the character must have"""

PART_ALIASES = {
    "spine": ("spine", "spine1", "abdomen", "lower_back"),
    "chest": ("chest", "spine3", "spine2", "thorax", "upper_chest"),
    "neck": ("neck",),
    "head": ("neck",),  # DeepMimic's humanoid3d: the neck joint's body is the head
    **{f"{part}_{s}": (f"{side}_{dm}",) for s, side in (("l", "left"), ("r", "right"))
       for part, dm in (("thigh", "hip"), ("shin", "knee"), ("foot", "ankle"), ("upper_arm", "shoulder"),
                        ("forearm", "elbow"), ("hand", "wrist"))},
}
"""character part names tried for a canonical joint besides the canonical name itself"""

# key point -> (canonical joint it sits at, tree parent, rest alignment); "mid_hip" is the root
# of the tree; "mid_shoulder" is the midpoint of the shoulders.  Alignment: "torso" (sagittal
# angle of the clip's rest pose about the hip line), "head" (about the shoulder line), "foot"
# (flat-foot pitch), None.
KEYPOINTS = (
    ("hip_l", "thigh_l", "mid_hip", None),
    ("knee_l", "shin_l", "hip_l", None),
    ("ankle_l", "foot_l", "knee_l", None),
    ("toe_l", "toe_l", "ankle_l", "foot"),
    ("hip_r", "thigh_r", "mid_hip", None),
    ("knee_r", "shin_r", "hip_r", None),
    ("ankle_r", "foot_r", "knee_r", None),
    ("toe_r", "toe_r", "ankle_r", "foot"),
    ("mid_shoulder", None, "mid_hip", "torso"),
    ("shoulder_l", "upper_arm_l", "mid_shoulder", None),
    ("elbow_l", "forearm_l", "shoulder_l", None),
    ("wrist_l", "hand_l", "elbow_l", None),
    ("shoulder_r", "upper_arm_r", "mid_shoulder", None),
    ("elbow_r", "forearm_r", "shoulder_r", None),
    ("wrist_r", "hand_r", "elbow_r", None),
    ("head", "head", "mid_shoulder", "head"),
    ("head_top", None, "head", "head"),
)
"""the key points: name, canonical joint, tree parent, rest alignment"""

VIRTUAL = ("mid_hip", "mid_shoulder")
"""key points that are midpoints (targets for the tree, not measured)"""


@dataclass(frozen=True)
class RetargetOptions:
    """Options of :func:`retarget` (SI units)."""

    fps: float = REFERENCE_FPS
    """output frame rate [1/s]"""
    keypoint_weight: float = 1.0
    """weight of a key point's squared position error (mid-hip relative, see ``relative``)
    [1/m^2]"""
    relative: bool = True
    """fit the key points relative to the mid-hip point (as the metrics measure them) and the
    mid-hip point itself with ``root_weight``; else every key point in world coordinates"""
    root_weight: float = 1.0
    """weight of the mid-hip point's squared position error [1/m^2] (with ``relative``)"""
    excess_weight: float = 100.0
    """weight of the squared excess of a key point's error over ``excess_threshold`` [1/m^2]
    (mid-hip relative, as measured): pulls the points that stay far from their targets harder,
    spreading what the joints cannot reach over the others (a soft bound on the max error)"""
    excess_threshold: float = 0.06
    """[m] (the issue's bound on the max error is 0.08)"""
    pelvis_weight: float = 0.01
    """weight of the pelvis up direction's squared error"""
    smooth_weight: float = 1e-3
    """weight of the squared deviation from the extrapolated previous frames, per coordinate"""
    rest_weight: float = 1e-5
    """weight of the squared hinge angles (resolves what no key point sees)"""
    ground_weight: float = 100.0
    """weight of the squared height of a contact foot's lowest point [1/m^2]"""
    skate_weight: float = 100.0
    """weight of the squared horizontal motion of a contact foot's touching points [1/m^2]"""
    penetration_weight: float = 1e4
    """weight of the squared depth of a contact point below the floor [1/m^2]"""
    swing_clearance: float = 0.0
    """the contact points of a foot not in contact are held at least this high above the floor
    (with ``penetration_weight``) [m], for a clip whose swing foot skims the floor (DeepMimic's
    zombie walk: 1.5-2 mm in the tenth of its swing frames nearest it); 0: above the floor
    only"""
    contact_height: float = 0.02
    """a foot point is low enough for contact within this of its flat-foot height [m]"""
    contact_speed: float = 0.4
    """... and slow enough below this horizontal speed [m/s]"""
    min_contact_frames: int = 3
    """contact runs and gaps shorter than this many frames are removed"""
    min_segment: float = 0.05
    """clip segments shorter than this (scaled, median) [m] are skipped in the key-point tree"""
    max_eval: int = 5
    """objective evaluations per frame"""
    first_max_eval: int = 500
    """objective evaluations for the first frame (solved from the rest pose)"""
    xtol: float = 1e-5
    """per-frame stopping tolerance on every coordinate [m or rad]"""
    ftol: float = 1e-12
    """per-frame relative stopping tolerance on the objective"""
    gauss_newton: int = 12
    """at most this many projected Gauss-Newton steps warm-start each frame's nlopt solve"""
    gn_tol: float = 1e-4
    """... stopping when a step lowers the objective by less than this fraction"""
    precondition: bool = True
    """solve in coordinates scaled by the Gauss-Newton Hessian's diagonal"""
    algorithm: str = "LD_LBFGS"
    """nlopt algorithm of the per-frame solve (gradient-based, with bounds)"""
    loop_tolerance: float = 0.05
    """a clip is cyclic when its first and last poses (mid-hip relative, heading removed) differ
    by less than this on average over the key points [m], and their heights by less than it"""

    def __post_init__(self):
        for f in ("fps", "contact_height", "contact_speed", "min_segment", "xtol", "loop_tolerance",
                  "excess_threshold"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise MotionError(f"retarget option {f} must be a positive number, got {v!r}")
        v = self.swing_clearance
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v < 0.2):
            raise MotionError(f"retarget option swing_clearance must be in [0, 0.2) m, got {v!r}")


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """What :func:`retarget` returns."""

    reference: Reference
    """the motion in the character's coordinates at ``fps``"""
    clip: Clip
    """the character's own skeleton performing it (for BVH and Blender)"""
    metrics: dict
    """quality numbers (see the module docstring); also in ``reference.info``"""


# ------------------------------------------------------------------------------------ maps


def _part_candidates(canonical: str) -> tuple[str, ...]:
    return (canonical,) + PART_ALIASES.get(canonical, ())


def _listing(names: list[str], most: int = 16) -> str:
    return ", ".join(names[:most]) + (f", ... ({len(names) - most} more)" if len(names) > most else "")


def resolve_maps(clip: Clip, art: Articulation, joint_map: JointMap | str | os.PathLike | None = None
                 ) -> tuple[JointMap, dict[str, int], dict[str, int]]:
    """(map used, canonical -> clip joint index, canonical -> character body index).

    Raises a :class:`MotionError` that lists every required joint that cannot be mapped, the
    clip's joints and the character's parts.
    """
    where = clip.source or "clip"
    if joint_map is None:
        jm = detect_map(clip.joint_names)
    elif isinstance(joint_map, JointMap):
        jm = joint_map
    else:
        jm = read_map_file(joint_map)
    clip_joints = {} if jm is None else jm.resolve(clip.joint_names)
    parts: dict[str, int] = {"hips": 0}
    overrides = {} if jm is None else jm.parts
    for canonical in CANONICAL_JOINTS:
        if canonical in overrides:
            name = overrides[canonical]
            if name not in art.body_names:
                raise MotionError(f"{jm.source}: parts.{canonical}: character {art.name} has no "
                                  f"part {name!r}; its parts: {', '.join(art.body_names)}")
            parts[canonical] = art.body_names.index(name)
            continue
        if canonical == "hips":
            continue
        for name in _part_candidates(canonical):
            if name in art.body_names:
                parts[canonical] = art.body_names.index(name)
                break
    missing_clip = [c for c in REQUIRED if c not in clip_joints]
    missing_char = [c for c in REQUIRED if c not in parts]
    if missing_clip or missing_char:
        lines = [f"{where}: cannot retarget to {art.name}"]
        if missing_clip:
            how = (f"convention {jm.name!r}" if jm is not None else
                   "no known skeleton convention matches its joint names")
            lines.append(f"  clip joints not found for: {', '.join(missing_clip)} ({how})")
        if missing_char:
            lines.append(f"  character parts not found for: {', '.join(missing_char)}")
        lines.append(f"  the clip's joints: {_listing([n for n, e in zip(clip.joint_names, clip.end_sites) if not e])}")
        lines.append(f"  the character's parts: {_listing(list(art.body_names))}")
        example = missing_clip[0] if missing_clip else "thigh_l"
        lines.append(f"  give a joint map: --map FILE with 'joints: {{{example}: <clip joint>, ...}}' "
                     "(format: mocap/maps/README.md)")
        raise MotionError("\n".join(lines))
    idx = {c: clip.joint_index(n) for c, n in clip_joints.items()}
    return jm, idx, parts


# ------------------------------------------------------------------------------- geometry


def contact_shapes(art: Articulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact spheres of the character's geoms, as the simulator has them: body (n,), centre in
    the body frame (n, 3), radius (n,) (``diffwalk.character.articulation.contact_points``)."""
    bodies, local, radius = contact_points(art)
    return bodies.astype(int), local, radius


def _descendants(parents, root: int) -> list[int]:
    out = [root]
    for j in range(root + 1, len(parents)):
        if parents[j] in out:
            out.append(j)
    return out


def _geom_points(art: Articulation, body: int) -> np.ndarray:
    """Surface sample points of a body's geoms in its frame (box corners, capsule/sphere
    extremes along the frame axes)."""
    pts = []
    for g in range(art.geom_count):
        if art.geom_body[g] != body:
            continue
        R = quat_to_matrix(art.geom_quat[g])
        c = np.asarray(art.geom_pos[g])
        size = art.geom_size[g]
        t = int(art.geom_type[g])
        if t == GEOM_BOX:
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        pts.append(c + R @ (size * np.array([sx, sy, sz])))
        else:
            r = size[0]
            ends = [c] if t == GEOM_SPHERE else [c - R @ np.array([0, 0, size[1]]),
                                                   c + R @ np.array([0, 0, size[1]])]
            for e in ends:
                for a in np.vstack([np.eye(3), -np.eye(3)]):
                    pts.append(e + r * a)
    return np.array(pts).reshape(-1, 3)


def _character_keypoints(art: Articulation, parts: dict[str, int]
                         ) -> dict[str, tuple[int, np.ndarray]]:
    """key point -> (body, point in the body frame) on the character"""
    kp: dict[str, tuple[int, np.ndarray]] = {}
    for name, canonical, _, _ in KEYPOINTS:
        if canonical is not None and canonical in parts and not canonical.startswith("toe_"):
            kp[name] = (parts[canonical], np.zeros(3))
    for side in ("l", "r"):
        foot = parts[f"foot_{side}"]
        if f"toe_{side}" in parts:
            kp[f"toe_{side}"] = (parts[f"toe_{side}"], np.zeros(3))
        else:  # a point on the sole, 60 % of the way from the ankle to the front of the foot
            pts = _geom_points(art, foot)
            if len(pts):
                front, sole = pts[:, 0].max(), pts[:, 2].min()
                if front > 0.03:
                    kp[f"toe_{side}"] = (foot, np.array([0.6 * front, 0.0, sole]))
    if "head" in parts:
        pts = _geom_points(art, parts["head"])
        if len(pts) and pts[:, 2].max() > 0.03:
            kp["head_top"] = (parts["head"], np.array([0.0, 0.0, pts[:, 2].max()]))
    return kp


def _clip_head_top(clip: Clip, head: int, positions: np.ndarray) -> int | None:
    """the leaf below the clip's head joint farthest from it (the head's end site), or None"""
    below = _descendants(clip.parents, head)[1:]
    leaves = [j for j in below if not np.any(clip.parents == j)]
    if not leaves:
        return None
    dist = [np.median(np.linalg.norm(positions[:, j] - positions[:, head], axis=-1)) for j in leaves]
    return leaves[int(np.argmax(dist))]


def _clip_toe(clip: Clip, idx: dict[str, int], side: str) -> int | None:
    if f"toe_{side}" in idx:
        return idx[f"toe_{side}"]
    foot = idx[f"foot_{side}"]
    kids = [j for j in range(clip.joint_count) if clip.parents[j] == foot]
    return kids[0] if len(kids) == 1 else None


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """rotate vectors v (..., 3) about unit axes (..., 3) by angle [rad] (Rodrigues)"""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=-1, keepdims=True) * (1 - c)


def _lean(v: np.ndarray, left: np.ndarray) -> np.ndarray:
    """signed angle [rad] of v about the left axis from 'up' (positive: leaning forward)"""
    up = np.array([0.0, 0.0, 1.0])
    fwd = _normalize(np.cross(left, up))
    return np.arctan2(np.sum(v * fwd, axis=-1), np.sum(v * up, axis=-1))


def _rot2(v: np.ndarray, c: float, s: float) -> np.ndarray:
    """rotate 2-d vectors v (n, 2) by the angle with cosine c and sine s"""
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)


def _horizontal_speed(X: np.ndarray, dt: float) -> np.ndarray:
    """horizontal speed of a trajectory X (T, 3) [m/s], by central differences"""
    if len(X) > 2:
        vel = np.gradient(X[:, :2], dt, axis=0)
    else:
        vel = np.diff(X[:, :2], axis=0, prepend=X[:1, :2]) / dt
    return np.linalg.norm(vel, axis=-1)


def _pitch(v: np.ndarray) -> np.ndarray:
    return np.arctan2(v[..., 2], np.linalg.norm(v[..., :2], axis=-1))


def _runs(mask: np.ndarray, value: bool) -> list[tuple[int, int]]:
    out, start = [], None
    for i, m in enumerate(list(mask) + [not value]):
        if m == value and start is None:
            start = i
        elif m != value and start is not None:
            out.append((start, i))
            start = None
    return out


def _clean_contacts(c: np.ndarray, n: int) -> np.ndarray:
    c = c.copy()
    for a, b in _runs(c, False):  # fill short gaps inside contact
        if a > 0 and b < len(c) and b - a < n:
            c[a:b] = True
    for a, b in _runs(c, True):  # drop short contacts
        if b - a < n:
            c[a:b] = False
    return c


# ------------------------------------------------------------------------------- the solve


class _Objective:
    """Per-frame IK objective for nlopt; its fields are set for each frame."""

    def __init__(self, kin: PoseKinematics, nk: int, contact_radius: np.ndarray,
                 foot_points: list[np.ndarray], opt: RetargetOptions,
                 combine: np.ndarray | None = None, weights: np.ndarray | None = None,
                 excess_rows: np.ndarray | None = None):
        self.kin, self.nk, self.opt = kin, nk, opt
        self.radius = contact_radius
        self.foot_points = foot_points
        # the key-point residuals are C @ (key points) - C @ (their targets): rows of C pick a
        # point relative to the mid-hip point (what the metrics measure) or the mid-hip itself
        self.C = np.eye(nk) if combine is None else np.asarray(combine, dtype=float)
        self.kp_weight = (np.full(len(self.C), opt.keypoint_weight) if weights is None
                          else np.asarray(weights, dtype=float))
        self.excess_rows = (np.arange(len(self.C)) if excess_rows is None
                            else np.asarray(excess_rows, dtype=int))
        self.targets = np.zeros((nk, 3))
        self.up = np.array([0.0, 0.0, 1.0])
        self.R0 = np.eye(3)
        self.xhat = np.zeros(kin.nv)
        self.wsmooth = np.zeros(kin.nv)
        self.wrest = np.zeros(kin.nv)
        self.wrest[6:] = opt.rest_weight
        self.contact = [False] * len(foot_points)
        self.floor = np.zeros(len(contact_radius))
        """per contact point the height it is held above (0; ``swing_clearance`` for a swing foot's)"""
        self.pin_index = np.zeros(0, dtype=int)
        self.pin_xy = np.zeros((0, 2))
        self.best_f = np.inf
        self.best_x = None
        self.evals = 0

    @property
    def targets(self) -> np.ndarray:
        return self._targets

    @targets.setter
    def targets(self, value: np.ndarray) -> None:
        self._targets = np.asarray(value, dtype=float)
        self._ctargets = self.C @ self._targets

    def residuals(self, P: np.ndarray) -> np.ndarray:
        """the key-point residuals (nr, 3) of key points P (nk, 3)"""
        return self.C @ P - self._ctargets

    def residual_jacobian(self, JP: np.ndarray) -> np.ndarray:
        """(nr, nv, 3) from the key points' Jacobians JP (nk, nv, 3)"""
        return np.tensordot(self.C, JP, axes=(1, 0))

    def diagonal_scale(self, x: np.ndarray) -> np.ndarray:
        """1 / sqrt of the Gauss-Newton Hessian's diagonal at ``x`` (a preconditioner that
        keeps the joint limits box constraints)"""
        kin, nk, o = self.kin, self.nk, self.opt
        kin.evaluate(x, self.R0)
        JP, JD = kin.jacobian(self._jacobian_rows(None))
        JR = self.residual_jacobian(JP[:nk])
        h = np.tensordot(self.kp_weight, np.sum(JR * JR, axis=2), axes=1)
        act, M = self._excess_curvature(kin.P[:nk])
        if len(act):
            JM = JR[act] @ M
            h += o.excess_weight * np.sum(JM * JR[act], axis=(0, 2))
        h += o.pelvis_weight * np.sum(JD * JD, axis=(0, 2))
        for foot, on in enumerate(self.contact):
            if on:
                ids = nk + self.foot_points[foot]
                h += o.ground_weight * np.sum(JP[ids, :, 2] ** 2, axis=0) / len(ids)
        h += self.wsmooth + self.wrest + 1e-6
        return 1.0 / np.sqrt(h)

    def _jacobian_rows(self, z: np.ndarray | None) -> np.ndarray:
        """the points whose Jacobian rows the Gauss-Newton model needs: the key points, the feet
        in contact, the pinned points and (given their heights z) the points near the floor"""
        nk = self.nk
        parts = [np.arange(nk), nk + self.pin_index]
        parts += [nk + ids for ids, on in zip(self.foot_points, self.contact) if on]
        if z is not None:
            parts.append(nk + np.nonzero(z < 0.002)[0])
        return np.unique(np.concatenate(parts).astype(int))

    def _excess_curvature(self, P: np.ndarray):
        """the key points beyond the excess threshold and the Gauss-Newton curvature (3, 3) of
        their squared excess: n n^T + (u / e) (I - n n^T), n the unit error, u the excess"""
        o = self.opt
        if not o.excess_weight:
            return np.zeros(0, dtype=int), None
        rows = self.excess_rows
        r = self.residuals(P)[rows]
        e = np.sqrt(np.sum(r * r, axis=1))
        sel = e > o.excess_threshold
        act, r, e = rows[sel], r[sel], e[sel]
        if not len(act):
            return act, None
        n = r / e[:, None]
        c = ((e - o.excess_threshold) / e)[:, None, None]
        nn = n[:, :, None] * n[:, None, :]
        return act, nn + c * (np.eye(3)[None] - nn)

    def gauss_newton(self, x: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                     iterations: int) -> np.ndarray:
        """A few projected Levenberg-Marquardt steps from ``x`` within the bounds: the warm
        start of the nlopt solve.  The objective is a sum of squares, so its Gauss-Newton Hessian
        J^T W J is at hand and converges in a few steps where L-BFGS alone needs many."""
        kin, nk, o = self.kin, self.nk, self.opt
        g = np.zeros(kin.nv)
        f = self.value(x, g)
        lam = None
        for _ in range(iterations):
            z = kin.P[nk:, 2] - self.radius - self.floor
            JP, JD = kin.jacobian(self._jacobian_rows(z))
            Wp = np.zeros((JP.shape[0], 3))
            # points at or near the floor: their penalty's curvature (conservative for those
            # just above it, which keeps steps from pushing them through)
            Wp[nk:, 2] += o.penetration_weight * (z < 0.002)
            if len(self.pin_index):
                Wp[nk + self.pin_index, :2] += o.skate_weight
            active = np.any(Wp > 0, axis=1)
            J = JP[active]
            JR = self.residual_jacobian(JP[:nk])
            act, M = self._excess_curvature(kin.P[:nk])
            # H = 2 sum_k J_k^T W_k J_k, as one matrix product of the stacked, weighted rows
            rows = [J * np.sqrt(Wp[active])[:, None, :],
                    JR * np.sqrt(self.kp_weight)[:, None, None],
                    math.sqrt(o.pelvis_weight) * JD]
            if len(act):
                rows.append(math.sqrt(o.excess_weight) * (JR[act] @ _sqrtm_psd(M)))
            Jw = np.concatenate([r.transpose(1, 0, 2).reshape(kin.nv, -1) for r in rows], axis=1)
            H = 2.0 * (Jw @ Jw.T)
            for foot, on in enumerate(self.contact):
                if on:
                    ids = self.foot_points[foot]
                    _, p = _softmin(z[ids])
                    jr = np.einsum("k,kv->v", p, JP[nk + ids, :, 2])
                    H += 2.0 * o.ground_weight * np.outer(jr, jr)
            H[np.diag_indices_from(H)] += 2.0 * (self.wsmooth + self.wrest) + 1e-9
            dH = np.diag(H).copy()
            if lam is None:
                lam = 1e-4
            accepted = False
            for _attempt in range(6):
                Hl = H + np.diag(lam * dH)
                free = np.ones(kin.nv, dtype=bool)
                step = np.zeros(kin.nv)
                for _pass in range(3):  # fix the coordinates that the step pushes into a bound
                    step[:] = 0.0
                    try:
                        step[free] = -np.linalg.solve(Hl[np.ix_(free, free)], g[free])
                    except np.linalg.LinAlgError:
                        return x
                    xn = x + step
                    out = free & (((xn < lower) & (step < 0)) | ((xn > upper) & (step > 0)))
                    if not out.any():
                        break
                    free &= ~out
                gn = np.zeros(kin.nv)
                for alpha in (1.0, 0.5, 0.25):
                    xn = np.clip(x + alpha * step, lower, upper)
                    fn = self.value(xn, gn)
                    if fn < f:
                        accepted = True
                        break
                if accepted:
                    break
                lam *= 10.0
            if not accepted:
                break
            done = f - fn < self.opt.gn_tol * f
            x, f, g = xn, fn, gn
            lam = max(lam / 10.0, 1e-6)
            if done:
                break
        return x

    def __call__(self, y: np.ndarray, grad: np.ndarray) -> float:
        x = self.x_base + self.scale * y
        f = self.value(x, grad)
        if grad.size:
            grad *= self.scale
        return f

    def value(self, x: np.ndarray, grad: np.ndarray) -> float:
        kin, nk, o = self.kin, self.nk, self.opt
        kin.evaluate(x, self.R0)
        P, D = kin.P, kin.D
        GP = np.zeros_like(P)
        r = self.residuals(P[:nk])
        wr = self.kp_weight[:, None] * r
        f = float(np.sum(wr * r))
        G = 2.0 * wr
        if o.excess_weight:
            rows = self.excess_rows
            e = np.sqrt(np.sum(r[rows] * r[rows], axis=1))
            u = np.maximum(e - o.excess_threshold, 0.0)
            if u.any():
                f += o.excess_weight * float(u @ u)
                G[rows] += (2.0 * o.excess_weight * u / np.maximum(e, 1e-12))[:, None] * r[rows]
        GP[:nk] = self.C.T @ G
        rd = D[0] - self.up
        f += o.pelvis_weight * float(rd @ rd)
        GD = (2.0 * o.pelvis_weight * rd)[None]
        z = P[nk:, 2] - self.radius
        pen = np.minimum(z - self.floor, 0.0)
        f += o.penetration_weight * float(pen @ pen)
        GP[nk:, 2] += 2.0 * o.penetration_weight * pen
        for foot, on in enumerate(self.contact):
            if on:
                ids = self.foot_points[foot]
                zs, p = _softmin(z[ids])
                f += o.ground_weight * zs ** 2
                GP[nk + ids, 2] += 2.0 * o.ground_weight * zs * p
        if len(self.pin_index):
            rp = P[nk + self.pin_index, :2] - self.pin_xy
            f += o.skate_weight * float(np.sum(rp * rp))
            GP[nk + self.pin_index, :2] += 2.0 * o.skate_weight * rp  # pins are distinct points
        g = kin.gradient(GP, GD)
        dx = x - self.xhat
        f += float(np.sum(self.wsmooth * dx * dx)) + float(np.sum(self.wrest * x * x))
        g += 2.0 * self.wsmooth * dx + 2.0 * self.wrest * x
        self.evals += 1
        if f < self.best_f and grad is not None:
            self.best_f, self.best_x = f, x.copy()
        if grad.size:
            grad[:] = g
        return f


def _sqrtm_psd(M: np.ndarray) -> np.ndarray:
    """symmetric square roots of positive semi-definite matrices M (n, 3, 3)"""
    w, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.maximum(w, 0.0))[:, None, :]) @ V.transpose(0, 2, 1)


SOFTMIN_WIDTH = 0.002
"""[m]: the ground term pulls a smooth minimum of a contact foot's point heights to z = 0"""


def _softmin(z: np.ndarray) -> tuple[float, np.ndarray]:
    """smooth minimum of heights z and its gradient (weights summing to 1)"""
    m = float(z.min())
    e = np.exp(-(z - m) / SOFTMIN_WIDTH)
    se = float(e.sum())
    return m - SOFTMIN_WIDTH * math.log(se), e / se


def _solve(objective: _Objective, nlo: nlopt.opt, x0: np.ndarray, max_eval: int,
           lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """minimise from x0 within the bounds, in diagonally preconditioned coordinates"""
    objective.best_f, objective.best_x = np.inf, None
    if objective.opt.gauss_newton:
        x0 = objective.gauss_newton(x0, lower, upper, objective.opt.gauss_newton)
        objective.best_f, objective.best_x = np.inf, None
    scale = objective.diagonal_scale(x0) if objective.opt.precondition else np.ones_like(x0)
    objective.x_base, objective.scale = x0, scale
    nlo.set_lower_bounds((lower - x0) / scale)
    nlo.set_upper_bounds((upper - x0) / scale)
    nlo.set_xtol_abs(objective.opt.xtol / scale)
    nlo.set_maxeval(int(max_eval))
    try:
        nlo.optimize(np.zeros_like(x0))
    except (nlopt.RoundoffLimited, RuntimeError):  # keep the best point seen
        pass
    x = objective.best_x if objective.best_x is not None else x0
    return np.clip(np.asarray(x, dtype=float), lower, upper)


# ------------------------------------------------------------------------------ retarget


def _load_character(character) -> Articulation:
    if isinstance(character, Articulation):
        return character
    from ..character import load_character  # characters are parsed only when asked for
    return load_character(character)


def retarget(clip: Clip, character: Articulation | str, *,
             joint_map: JointMap | str | os.PathLike | None = None,
             options: RetargetOptions | None = None) -> RetargetResult:
    """Retarget ``clip`` to ``character`` (an Articulation, a built-in name or a file).

    ``joint_map``: None (detect the convention, user maps in ``mocap/maps`` included), a
    :class:`JointMap` or a map file.  Returns the :class:`Reference`, the character's own clip
    and the metrics (module docstring).  Raises :class:`MotionError` for clips that cannot be
    retargeted.
    """
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    o = options or RetargetOptions()
    art = _load_character(character)
    where = clip.source or "clip"
    jm, cidx, parts = resolve_maps(clip, art, joint_map)
    if clip.frame_count < 2:
        raise MotionError(f"{where}: a clip of {clip.frame_count} frame cannot be retargeted; "
                          f"it needs at least 2")
    src = clip if abs(clip.fps - o.fps) < 1e-9 else clip.resample(o.fps)
    if src.frame_count < 2:
        raise MotionError(f"{where}: the clip is {clip.duration:.4g} s long, shorter than one "
                          f"frame at {o.fps:g} fps")
    T = src.frame_count
    Q, P = clip_forward_kinematics(src.parents, src.local_rot, src.local_pos)
    if not np.all(np.isfinite(P)):
        raise MotionError(f"{where}: joint positions are not finite")

    # ---- clip key points -------------------------------------------------------------
    clip_kp_index: dict[str, int] = {}
    for name, canonical, _, _ in KEYPOINTS:
        if canonical is not None and canonical in cidx and not canonical.startswith("toe_"):
            clip_kp_index[name] = cidx[canonical]
    for side in ("l", "r"):
        j = _clip_toe(src, cidx, side)
        if j is not None:
            clip_kp_index[f"toe_{side}"] = j
    if "head" in cidx:
        j = _clip_head_top(src, cidx["head"], P)
        if j is not None:
            clip_kp_index["head_top"] = j
    # rest pose of the clip (all rotations zero)
    nj = src.joint_count
    rest_rot = np.zeros((1, nj, 4))
    rest_rot[..., 3] = 1.0
    P_rest = clip_forward_kinematics(src.parents, rest_rot, src.offsets[None])[1][0]

    def clip_point(name, X):
        if name == "mid_hip":
            return 0.5 * (X[..., clip_kp_index["hip_l"], :] + X[..., clip_kp_index["hip_r"], :])
        if name == "mid_shoulder":
            return 0.5 * (X[..., clip_kp_index["shoulder_l"], :] + X[..., clip_kp_index["shoulder_r"], :])
        return X[..., clip_kp_index[name], :]

    # ---- character key points ---------------------------------------------------------
    char_kp = _character_keypoints(art, parts)
    q_rest = art.rest_q()
    Xr, Rr = forward_kinematics(art, q_rest)

    def char_rest(name):
        if name == "mid_hip":
            return 0.5 * (char_rest("hip_l") + char_rest("hip_r"))
        if name == "mid_shoulder":
            return 0.5 * (char_rest("shoulder_l") + char_rest("shoulder_r"))
        b, p = char_kp[name]
        return Xr[b] + Rr[b] @ p

    # ---- scale -----------------------------------------------------------------------
    def seg(a, b, X):
        return np.linalg.norm(clip_point(a, X) - clip_point(b, X), axis=-1)

    leg_clip = 0.5 * sum(np.median(seg(f"hip_{s}", f"knee_{s}", P) + seg(f"knee_{s}", f"ankle_{s}", P))
                         for s in "lr")
    leg_char = 0.5 * sum(np.linalg.norm(char_rest(f"hip_{s}") - char_rest(f"knee_{s}"))
                         + np.linalg.norm(char_rest(f"knee_{s}") - char_rest(f"ankle_{s}")) for s in "lr")
    if not leg_clip > 1e-6:
        raise MotionError(f"{where}: the clip's legs have no length (hip, knee and ankle joints "
                          f"coincide)")
    s = leg_char / leg_clip
    Ps = P * s
    Ps_rest = P_rest * s

    # ---- key-point tree ----------------------------------------------------------------
    have = set(clip_kp_index) & set(char_kp) | set(VIRTUAL)
    parent_of = {name: par for name, _, par, _ in KEYPOINTS}
    align_of = {name: al for name, _, _, al in KEYPOINTS}
    tree: list[tuple[str, str]] = []  # (key point, tree parent), parents first
    kept = {"mid_hip"}
    for name, _, _, _ in KEYPOINTS:
        if name not in have:
            continue
        par = parent_of[name]
        while par not in kept:
            par = parent_of[par]
        length = np.median(np.linalg.norm(clip_point(name, Ps) - clip_point(par, Ps), axis=-1))
        if length < o.min_segment and name not in VIRTUAL:
            continue
        tree.append((name, par))
        kept.add(name)
    measured = [n for n, _ in tree if n not in VIRTUAL]

    # ---- rest alignment ----------------------------------------------------------------
    notes = []
    left_rest = _normalize(clip_point("hip_l", Ps_rest) - clip_point("hip_r", Ps_rest))
    up_rest = _normalize(clip_point("mid_shoulder", Ps_rest) - clip_point("mid_hip", Ps_rest))
    rest_upright = bool(up_rest[2] > math.cos(math.radians(30)) and abs(left_rest[2]) < 0.5)
    if not rest_upright:
        notes.append("the clip's rest pose is not upright: torso and head are not rest-aligned")
    char_left = _normalize(char_rest("hip_l") - char_rest("hip_r"))
    clip_shoulder_left_rest = _normalize(clip_point("shoulder_l", Ps_rest) - clip_point("shoulder_r", Ps_rest))
    char_shoulder_left = _normalize(char_rest("shoulder_l") - char_rest("shoulder_r"))
    beta: dict[str, float] = {}
    foot_axis: dict[str, np.ndarray] = {}
    for name, par in tree:
        al = align_of[name]
        if al in ("torso", "head") and rest_upright:
            lc = left_rest if al == "torso" else clip_shoulder_left_rest
            la = char_left if al == "torso" else char_shoulder_left
            v_clip = clip_point(name, Ps_rest) - clip_point(par, Ps_rest)
            v_char = char_rest(name) - char_rest(par)
            # lean is measured about each skeleton's own rest lateral axis, made horizontal
            lc = _normalize(lc * np.array([1.0, 1.0, 0.0]))
            la = _normalize(la * np.array([1.0, 1.0, 0.0]))
            beta[name] = float(_lean(v_char, la) - _lean(v_clip, lc))
    # the flat foot: frames where both the ankle and the toe are lowest (the floor height);
    # its pitch: the median over the frames where the ankle and the toe both stand still (the
    # lowest frames alone are fooled by a stance on the toes or a toe pushed into the floor);
    # a foot that never stands still in the clip takes the other foot's pitch
    flat_frames: dict[str, np.ndarray] = {}
    still: dict[str, np.ndarray] = {}
    dt = 1.0 / o.fps
    for side in "lr":
        za = clip_point(f"ankle_{side}", Ps)[:, 2]
        ha = za - za.min()
        if f"toe_{side}" in kept:
            zt = clip_point(f"toe_{side}", Ps)[:, 2]
            h = ha + (zt - zt.min())
        else:
            h = ha
        k = max(1, int(round(0.1 * T)))
        flat_frames[side] = np.argsort(h, kind="stable")[:k]
        if f"toe_{side}" in kept:
            stands = np.ones(T, dtype=bool)
            for name in (f"ankle_{side}", f"toe_{side}"):
                stands &= _horizontal_speed(clip_point(name, Ps), dt) < 0.5 * o.contact_speed
            if stands.sum() >= o.min_contact_frames:
                still[side] = np.nonzero(stands)[0]
    for side in "lr":
        if f"toe_{side}" not in kept:
            continue
        v = clip_point(f"toe_{side}", Ps) - clip_point(f"ankle_{side}", Ps)
        other = "r" if side == "l" else "l"
        if side in still:
            pitch_flat = float(np.median(_pitch(v[still[side]])))
        elif other in still:
            vo = clip_point(f"toe_{other}", Ps) - clip_point(f"ankle_{other}", Ps)
            pitch_flat = float(np.median(_pitch(vo[still[other]])))
        else:
            pitch_flat = float(np.median(_pitch(v[flat_frames[side]])))
        pitch_char = float(_pitch(char_rest(f"toe_{side}") - char_rest(f"ankle_{side}")))
        beta[f"toe_{side}"] = pitch_flat - pitch_char
        # the foot's lateral (flexion) axis, fixed in the clip's foot: the pelvis' lateral axis
        # in the foot's frame where it stands (or is lowest), made perpendicular to the foot
        frames = still.get(side, flat_frames[side])
        qf = Q[:, cidx[f"foot_{side}"]]
        lat = _normalize(clip_point("hip_l", Ps) - clip_point("hip_r", Ps))
        loc_v = _normalize(quat_rotate(quat_conj(qf), v))
        loc_l = quat_rotate(quat_conj(qf), lat)
        loc_l = loc_l - np.sum(loc_l * loc_v, axis=-1, keepdims=True) * loc_v
        a = _normalize(np.median(_normalize(loc_l[frames]), axis=0))
        foot_axis[f"toe_{side}"] = quat_rotate(qf, np.broadcast_to(a, (T, 3)))

    # ---- targets -------------------------------------------------------------------------
    targets: dict[str, np.ndarray] = {"mid_hip": clip_point("mid_hip", Ps)}
    lateral_hip = _normalize(clip_point("hip_l", Ps) - clip_point("hip_r", Ps))
    lateral_sh = _normalize(clip_point("shoulder_l", Ps) - clip_point("shoulder_r", Ps))
    up = np.array([0.0, 0.0, 1.0])
    for name, par in tree:
        d = _normalize(clip_point(name, Ps) - clip_point(par, Ps))
        al = align_of[name]
        if name in beta:
            if al == "torso":
                d = _rotate(d, lateral_hip, beta[name])
            elif al == "head":
                d = _rotate(d, lateral_sh, beta[name])
            elif al == "foot":
                # about the foot's own lateral axis (a horizontal axis across d would flip
                # sides when the foot points past the vertical, as at a strong toe-off)
                ax = foot_axis[name]
                ax = ax - np.sum(ax * d, axis=-1, keepdims=True) * d
                bad = np.linalg.norm(ax, axis=-1) < 0.3
                ax[bad] = np.cross(up, d[bad])
                d = _rotate(d, _normalize(ax), beta[name])
        length = float(np.linalg.norm(char_rest(name) - char_rest(par)))
        targets[name] = targets[par] + length * d
    # pelvis up: from the mid-hip to the first spine joint well above it (else the shoulders)
    up_src = None
    for c in ("spine", "chest", "neck"):
        if c in cidx:
            v = Ps[:, cidx[c]] - clip_point("mid_hip", Ps)
            if np.median(np.linalg.norm(v, axis=-1)) > o.min_segment:
                up_src = c
                break
    if up_src is not None:
        v = Ps[:, cidx[up_src]] - clip_point("mid_hip", Ps)
        v_rest = Ps_rest[cidx[up_src]] - clip_point("mid_hip", Ps_rest)
    else:
        v = clip_point("mid_shoulder", Ps) - clip_point("mid_hip", Ps)
        v_rest = clip_point("mid_shoulder", Ps_rest) - clip_point("mid_hip", Ps_rest)
    v = v - np.sum(v * lateral_hip, axis=-1, keepdims=True) * lateral_hip
    pelvis_up = _normalize(v)
    if rest_upright:
        lc = _normalize(left_rest * np.array([1.0, 1.0, 0.0]))
        pelvis_up = _rotate(pelvis_up, lateral_hip, float(0.0 - _lean(v_rest, lc)))
    # the floor: the ankle, at the flat-foot frames, sits as high as the character's ankle
    # sits above its sole
    foot_bodies = {side: parts[f"foot_{side}"] for side in "lr"}
    cb, cl, cr = contact_shapes(art)
    foot_groups = {side: _descendants(art.body_parent, foot_bodies[side]) for side in "lr"}
    sole = {}
    for side in "lr":
        ids = [i for i in range(len(cb)) if cb[i] in foot_groups[side]]
        if not ids:
            raise MotionError(f"{art.name}: part {art.body_names[foot_bodies[side]]} has no contact "
                              f"shape to stand on")
        zs = [(Xr[cb[i]] + Rr[cb[i]] @ cl[i])[2] - cr[i] for i in ids]
        sole[side] = float(min(zs))
    ankle_height = {side: float(char_rest(f"ankle_{side}")[2] - sole[side]) for side in "lr"}
    dz = float(np.median(np.concatenate([
        ankle_height[side] - targets[f"ankle_{side}"][flat_frames[side], 2] for side in "lr"])))
    for name in targets:
        targets[name] = targets[name] + np.array([0.0, 0.0, dz])

    # ---- contacts ------------------------------------------------------------------------
    contacts = np.zeros((T, 2), dtype=bool)
    for k, side in enumerate("lr"):
        on = np.zeros(T, dtype=bool)
        pts = [(f"ankle_{side}", ankle_height[side])]
        if f"toe_{side}" in kept:
            pts.append((f"toe_{side}", float(char_rest(f"toe_{side}")[2] - sole[side])))
        for name, h0 in pts:
            X = targets[name]
            speed = _horizontal_speed(X, dt)
            on |= (X[:, 2] - h0 < o.contact_height) & (speed < o.contact_speed)
        contacts[:, k] = _clean_contacts(on, o.min_contact_frames)

    # ---- IK --------------------------------------------------------------------------------
    ik_names = [n for n, _ in tree if n not in VIRTUAL]
    nk = len(ik_names)
    points = [char_kp[n] for n in ik_names] + [(int(b), cl[i]) for i, b in enumerate(cb)]
    kin = PoseKinematics(art, points, [(0, np.array([0.0, 0.0, 1.0]))])
    foot_points = [np.array([i for i in range(len(cb)) if cb[i] in foot_groups[side]]) for side in "lr"]
    if o.relative and "hip_l" in ik_names and "hip_r" in ik_names:
        # residuals as measured: every key point relative to the mid-hip point; and that point
        combine = np.eye(nk + 1, nk)
        mid = np.zeros(nk)
        mid[[ik_names.index("hip_l"), ik_names.index("hip_r")]] = 0.5
        combine[:nk] -= mid[None]
        combine[nk] = mid
        weights = np.concatenate([np.full(nk, o.keypoint_weight), [o.root_weight]])
        objective = _Objective(kin, nk, cr, foot_points, o, combine, weights, np.arange(nk))
    else:
        objective = _Objective(kin, nk, cr, foot_points, o)
    tgt = np.stack([targets[n] for n in ik_names], axis=1)  # (T, nk, 3)
    nv = art.dof_count
    lower = np.concatenate([[-1e3] * 3, [-0.5] * 3, art.dof_lower[6:]])
    upper = np.concatenate([[1e3] * 3, [0.5] * 3, art.dof_upper[6:]])
    nlo = nlopt.opt(getattr(nlopt, o.algorithm), nv)
    nlo.set_min_objective(objective)
    nlo.set_ftol_rel(o.ftol)

    def _foot_motion(side):
        """where a contact foot's touching points (n, 2) at frame t-1 go at t: turned as the
        clip's foot turns about the vertical (from its joint's rotation, which stays defined when
        the foot points down), about the point that the clip's foot motion (that turn about the
        midpoint of the target ankle and toe, and that midpoint's motion) moves least; None
        without a toe"""
        if f"toe_{side}" not in kept:
            return None
        qf = Q[:, cidx[f"foot_{side}"]]
        dq = quat_mul(qf[1:], quat_conj(qf[:-1]))
        dq = dq * np.where(dq[:, 3:4] < 0, -1.0, 1.0)
        half = np.arctan2(np.linalg.norm(dq[:, :3], axis=-1), dq[:, 3])
        turn = np.concatenate([[0.0], 2.0 * half * dq[:, 2] / np.maximum(np.sin(half), 1e-12)])
        centre = 0.5 * (targets[f"ankle_{side}"][:, :2] + targets[f"toe_{side}"][:, :2])

        def move(t, pts):
            if len(pts) < 2 or abs(turn[t]) < 1e-9:
                return pts
            c, s_ = math.cos(turn[t]), math.sin(turn[t])
            moved = centre[t] + _rot2(pts - centre[t - 1], c, s_)
            pivot = pts[int(np.argmin(np.linalg.norm(moved - pts, axis=-1)))]
            return pivot + _rot2(pts - pivot, c, s_)
        return move

    foot_motion = [_foot_motion(side) for side in "lr"]

    # first frame: from the rest pose placed and turned as the target pelvis
    y = lateral_hip[0]
    zax = _normalize(pelvis_up[0] - (pelvis_up[0] @ y) * y)
    R_first = np.stack([np.cross(y, zax), y, zax], axis=1)
    mid_local = char_rest("mid_hip") - q_rest[0:3]
    x0 = np.zeros(nv)
    x0[0:3] = targets["mid_hip"][0] - R_first @ mid_local
    x0[6:] = np.clip(0.0, lower[6:], upper[6:])
    xs = np.zeros((T, nv))
    Rs = np.zeros((T, 3, 3))
    for t in range(T):
        objective.targets = tgt[t]
        objective.up = pelvis_up[t]
        objective.contact = [bool(contacts[t, 0]), bool(contacts[t, 1])]
        objective.floor[:] = 0.0
        for k in range(2):
            if not contacts[t, k]:
                objective.floor[foot_points[k]] = o.swing_clearance
        if t == 0:
            objective.R0 = R_first
            objective.xhat = x0.copy()
            objective.wsmooth[:] = 0.0
            objective.pin_index = np.zeros(0, dtype=int)
            x = _solve(objective, nlo, x0, o.first_max_eval, lower, upper)
        else:
            if t == 1:
                R0 = Rs[0]
                xhat = xs[0].copy()
            else:
                R0 = Rs[t - 1] @ Rs[t - 2].T @ Rs[t - 1]
                R0 = _orthonormal(R0)
                xhat = 2.0 * xs[t - 1] - xs[t - 2]
                xhat[3:6] = 0.0
            xhat[0:3] = (2.0 * xs[t - 1, 0:3] - xs[t - 2, 0:3]) if t > 1 else xs[0, 0:3]
            xhat[3:6] = 0.0
            xhat = np.clip(xhat, lower, upper)
            objective.R0 = R0
            objective.xhat = xhat
            objective.wsmooth[:] = o.smooth_weight
            # pins: the points of a foot in contact now and before that touched the floor
            # before, held where they were; where the clip's foot turns on the floor (a heel or
            # a toe pivot), turned with it about the one that its motion keeps stillest
            pin_idx, pin_xy = [], []
            for k in range(2):
                if contacts[t, k] and contacts[t - 1, k]:
                    zprev = prev_points[foot_points[k], 2] - cr[foot_points[k]]
                    touching = foot_points[k][zprev < zprev.min() + 0.005]
                    xy = prev_points[touching, :2]
                    if foot_motion[k] is not None:
                        xy = foot_motion[k](t, xy)
                    pin_idx.extend(touching.tolist())
                    pin_xy.extend(xy.tolist())
            objective.pin_index = np.array(pin_idx, dtype=int)
            objective.pin_xy = np.array(pin_xy, dtype=float).reshape(-1, 2)
            x = _solve(objective, nlo, xhat, o.max_eval, lower, upper)
        # re-express the root rotation: base becomes the solved rotation, angles zero
        Rs[t] = _orthonormal(root_matrix(x, objective.R0))
        x = x.copy()
        x[3:6] = 0.0
        xs[t] = x
        kin.evaluate(x, Rs[t])
        prev_points = kin.P[nk:].copy()
    evals = objective.evals

    # ---- generalized coordinates, velocities, contacts --------------------------------------
    q = np.zeros((T, art.coord_count))
    q[:, 0:3] = xs[:, 0:3]
    quats = np.array([quat_from_matrix(R) for R in Rs])
    for t in range(1, T):  # a continuous quaternion sign
        if quats[t] @ quats[t - 1] < 0:
            quats[t] = -quats[t]
    q[:, 3:7] = quats
    q[:, 7:] = xs[:, 6:]
    qd = velocities(q, o.fps)
    body_pos, body_rot = forward_kinematics(art, q)

    # ---- metrics ---------------------------------------------------------------------------
    metrics = _metrics(art, q, body_pos, body_rot, char_kp, measured, targets, Ps, clip_point,
                       contacts, cb, cl, cr, foot_points, o)
    loop_distance = _loop_distance(measured, targets)
    loop = bool(loop_distance < o.loop_tolerance) if clip.loop is None else bool(clip.loop)
    metrics.update({
        "frames": int(T), "fps": float(o.fps), "duration_s": float((T - 1) / o.fps),
        "source_frames": int(clip.frame_count), "source_fps": float(clip.fps),
        "character": art.name, "convention": jm.name, "joint_map": jm.source,
        "scale": float(s), "loop": bool(loop), "loop_declared": clip.loop, "loop_distance_m": float(loop_distance),
        "contact_frames": {art.body_names[foot_bodies[side]]: int(contacts[:, k].sum())
                           for k, side in enumerate("lr")},
        "rest_alignment_deg": {k: float(np.degrees(v)) for k, v in beta.items()},
        "ik_evaluations_per_frame": float(evals / T),
        "notes": notes,
    })
    metrics["seconds"] = float(time.perf_counter() - t_start)
    metrics["cpu_seconds"] = float(time.process_time() - cpu_start)
    ref = Reference(
        character=art.name, q=q, qd=qd, body_pos=body_pos, contacts=contacts,
        contact_bodies=tuple(art.body_names[foot_bodies[side]] for side in "lr"), fps=o.fps,
        phase=np.arange(T) / T, loop=loop, source=str(clip.source), info=dict(metrics))
    char_clip = character_clip(art, q, o.fps, source=f"{clip.source} -> {art.name}")
    return RetargetResult(reference=ref, clip=char_clip, metrics=metrics)


def _orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def velocities(q: np.ndarray, fps: float) -> np.ndarray:
    """Generalized velocities of a trajectory ``q`` (T, nq) by central differences (one-sided
    at the ends): root linear velocity (world), root angular velocity in the body frame
    ``2 q^-1 dq/dt`` from the quaternion differences, hinge rates.  Shape (T, nq - 1)."""
    q = np.asarray(q, dtype=float)
    T = q.shape[0]
    dt = 1.0 / fps
    qd = np.zeros((T, q.shape[1] - 1))
    if T < 2:
        return qd
    grad = np.gradient(q, dt, axis=0, edge_order=1)
    qd[:, 0:3] = grad[:, 0:3]
    qd[:, 6:] = grad[:, 7:]
    quat = q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    dq = np.gradient(quat, dt, axis=0, edge_order=1)
    w = 2.0 * quat_mul(quat_conj(quat), dq)
    qd[:, 3:6] = w[:, :3]
    return qd


def _metrics(art, q, body_pos, body_rot, char_kp, measured, targets, Ps, clip_point, contacts,
             cb, cl, cr, foot_points, o) -> dict:
    def char_point(name):
        if name == "mid_hip":
            return 0.5 * (char_point("hip_l") + char_point("hip_r"))
        b, p = char_kp[name]
        return body_pos[:, b] + np.einsum("tij,j->ti", body_rot[:, b], p)

    mid = char_point("mid_hip")
    tmid = targets["mid_hip"]
    err = np.stack([np.linalg.norm((char_point(n) - mid) - (targets[n] - tmid), axis=-1)
                    for n in measured], axis=1)  # (T, nk)
    smid = clip_point("mid_hip", Ps)
    err_scaled = np.stack([np.linalg.norm((char_point(n) - mid) - (clip_point(n, Ps) - smid), axis=-1)
                           for n in measured], axis=1)
    lo, hi = art.dof_lower[6:], art.dof_upper[6:]
    h = q[:, 7:]
    violations = int(np.sum((h < lo - 1e-9) | (h > hi + 1e-9)))
    world = body_pos[:, cb] + np.einsum("tnij,nj->tni", body_rot[:, cb], cl)  # (T, npts, 3)
    zc = world[..., 2] - cr
    penetration = float(max(0.0, -zc.min()))
    skate, heights, skate_frames = [], [], set()
    for k, ids in enumerate(foot_points):
        for t in range(q.shape[0]):
            if contacts[t, k]:
                heights.append(abs(float(zc[t, ids].min())))
            if t > 0 and contacts[t, k] and contacts[t - 1, k]:
                i = ids[int(np.argmin(zc[t, ids]))]
                skate.append(float(np.linalg.norm(world[t, i, :2] - world[t - 1, i, :2])))
                skate_frames.add(t)
    per_point = err.mean(axis=0)
    t_worst, k_worst = np.unravel_index(int(np.argmax(err)), err.shape)
    return {
        "keypoint_error_m": {"mean": float(err.mean()), "max": float(err.max())},
        "keypoint_error_worst": {"frame": int(t_worst), "time_s": float(t_worst / o.fps),
                                 "point": measured[k_worst], "m": float(err[t_worst, k_worst])},
        "keypoint_error_scaled_m": {"mean": float(err_scaled.mean()), "max": float(err_scaled.max())},
        "keypoint_error_by_point_m": {n: float(v) for n, v in zip(measured, per_point)},
        "keypoints": list(measured),
        "limit_violations": violations,
        "foot_skate_m": {"mean": float(np.mean(skate)) if skate else 0.0,
                         "max": float(np.max(skate)) if skate else 0.0,
                         "foot_frames": len(skate), "frames": len(skate_frames)},
        "penetration_m": penetration,
        "contact_height_m": {"mean": float(np.mean(heights)) if heights else 0.0,
                             "max": float(np.max(heights)) if heights else 0.0},
    }


def _loop_distance(measured, targets) -> float:
    """how far the first and the last pose are apart [m]: mean distance of the mid-hip relative
    key points with the heading removed, or the difference in mid-hip height if larger"""
    mid = targets["mid_hip"]

    def pose(t):
        left = targets["hip_l"][t] - targets["hip_r"][t]
        yaw = math.atan2(-left[0], left[1])
        c, s_ = math.cos(-yaw), math.sin(-yaw)
        Rz = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
        return np.stack([Rz @ (targets[n][t] - mid[t]) for n in measured])

    d = float(np.linalg.norm(pose(0) - pose(-1), axis=-1).mean())
    return max(d, abs(float(mid[0, 2] - mid[-1, 2])))


def character_clip(art: Articulation, q: np.ndarray, fps: float, source: str = "diffwalk") -> Clip:
    """The character's own skeleton performing ``q`` (T, nq): joint b's local rotation is its
    rest rotation times its hinge rotations (vectorised ``diffwalk.sim.export``'s
    ``clip_from_trajectory``)."""
    if np.any(np.asarray(art.dof_anchor)[6:] != 0):
        raise MotionError(f"{art.name}: hinge anchors away from the body origin cannot be "
                          f"written as BVH rotations")
    q = np.asarray(q, dtype=float)
    nf, nb = q.shape[0], art.body_count
    rot = np.zeros((nf, nb, 4))
    rot[..., 3] = 1.0
    pos = np.tile(np.asarray(art.body_pos, dtype=float)[None], (nf, 1, 1))
    rot[:, 0] = q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    pos[:, 0] = q[:, 0:3]
    for b in range(1, nb):
        r = np.tile(np.asarray(art.body_quat[b], dtype=float), (nf, 1))
        for d in range(int(art.body_dof_start[b]), int(art.body_dof_start[b] + art.body_dof_count[b])):
            half = 0.5 * q[:, d + 1]
            hq = np.zeros((nf, 4))
            hq[:, :3] = np.sin(half)[:, None] * art.dof_axis[d]
            hq[:, 3] = np.cos(half)
            r = quat_mul(r, hq)
        rot[:, b] = r
    return Clip(joint_names=art.body_names, parents=art.body_parent, offsets=art.body_pos,
                local_rot=rot, local_pos=pos, fps=fps, source=source)
