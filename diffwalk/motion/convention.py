"""Skeleton naming conventions and their maps to diffwalk's canonical joints.

A retargeter needs to know which joint of a clip is the left thigh.  Every known convention
has a map in ``diffwalk/motion/maps/<convention>.yaml`` (installed with the package): for each
canonical joint in :data:`CANONICAL_JOINTS`, the joint names to try in that convention, first
match wins (or ``null`` where the convention has no such joint).  A convention is detected from
a clip's joint names by the share of its canonical joints that it finds.

User maps (:func:`read_map_file`) have the same format, may leave canonical joints out, and
may add ``parts:`` (canonical joint -> bodypart of the character, for characters whose parts
are not named canonically).  They live in a project's ``mocap/maps/`` (:func:`user_map_files`:
``./mocap/maps`` and the source tree's ``mocap/maps``), where retargeting finds them
automatically, or are given explicitly (``diffwalk retarget --map FILE``).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import yaml

from .errors import MotionError

CANONICAL_JOINTS = (
    "hips", "spine", "chest", "neck", "head",
    "upper_arm_l", "forearm_l", "hand_l", "thigh_l", "shin_l", "foot_l", "toe_l",
    "upper_arm_r", "forearm_r", "hand_r", "thigh_r", "shin_r", "foot_r", "toe_r",
)
"""diffwalk's canonical joint names; a joint rotates the body part it is named after"""

CONVENTIONS = ("cmu", "mixamo", "bandai_namco", "motionbuilder", "cmu_asf", "deepmimic")
"""known conventions, in the order that breaks ties; detection may also answer ``"unknown"``"""

MAPS_DIR = Path(__file__).resolve().parent / "maps"
"""where the built-in convention maps live (package data)"""

PROJECT_MAPS_DIR = Path(__file__).resolve().parents[2] / "mocap" / "maps"
"""the source tree's user maps (``mocap/maps``), searched besides ``./mocap/maps``"""

MIN_SHARE = 0.75
"""share of a convention's canonical joints a clip must have for the convention to be detected"""


@functools.lru_cache(maxsize=None)
def convention_map(convention: str) -> dict[str, tuple[str, ...]]:
    """Canonical joint -> the joint names to try in ``convention`` (empty: it has none)."""
    if convention not in CONVENTIONS:
        raise MotionError(f"unknown skeleton convention {convention!r}; known: "
                          f"{', '.join(CONVENTIONS)}")
    path = MAPS_DIR / f"{convention}.yaml"
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise MotionError(f"{path}: cannot read the {convention} joint map: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise MotionError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict) or set(data) != {"convention", "description", "joints"}:
        raise MotionError(f"{path}: expected the keys convention, description and joints")
    if data["convention"] != convention:
        raise MotionError(f"{path}: convention is {data['convention']!r}, expected {convention!r}")
    joints = data["joints"]
    if not isinstance(joints, dict) or set(joints) != set(CANONICAL_JOINTS):
        found = set(joints) if isinstance(joints, dict) else set()
        raise MotionError(f"{path}: joints must map exactly the canonical joints; missing "
                          f"{sorted(set(CANONICAL_JOINTS) - found)}, unknown "
                          f"{sorted(found - set(CANONICAL_JOINTS))}")
    result = {}
    for canonical in CANONICAL_JOINTS:
        names = joints[canonical]
        names = [] if names is None else [names] if isinstance(names, str) else names
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
            raise MotionError(f"{path}: joints.{canonical} must be null, a joint name or a list "
                              f"of joint names")
        result[canonical] = tuple(names)
    return result


def local_name(name: str) -> str:
    """A joint's name without its namespace: ``mixamorig1:Hips``, ``Beta:Hips`` and ``rig|Hips``
    are all ``Hips`` (exporters prefix a rig's or a file's namespace)."""
    return re.split(r"[:|]", name)[-1]


def _has_namespace(names: Iterable[str]) -> bool:
    return any(local_name(n) != n for n in names)


def _resolve(candidates: dict[str, tuple[str, ...]], present: set[str]) -> dict[str, str]:
    """canonical joint -> the present joint its first candidate found names: the candidate's
    exact name, else the one present joint with the same name without namespaces"""
    by_local: dict[str, list[str]] = {}
    for n in sorted(present):
        by_local.setdefault(local_name(n), []).append(n)
    out = {}
    for canonical, names in candidates.items():
        for n in names:
            if n in present:
                out[canonical] = n
                break
            hits = by_local.get(local_name(n), ())
            if len(hits) == 1:
                out[canonical] = hits[0]
                break
    return out


def _score(candidates: dict[str, tuple[str, ...]], present: set[str]) -> tuple[float, float, bool]:
    """(share of the canonical joints found, share found by exact name, whether the map's and
    the skeleton's names both have namespaces or both have none): larger is a better match"""
    wanted = sum(1 for names in candidates.values() if names)
    if not wanted:
        return 0.0, 0.0, False
    found = _resolve(candidates, present)
    exact = sum(1 for c, n in found.items() if n in candidates[c])
    same_style = _has_namespace(n for names in candidates.values() for n in names) == _has_namespace(present)
    return len(found) / wanted, exact / wanted, same_style


def _share(convention: str, present: set[str]) -> float:
    return _score(convention_map(convention), present)[0]


def detect_convention(joint_names: Iterable[str]) -> str:
    """The convention in :data:`CONVENTIONS` whose canonical joints a skeleton has the largest
    share of (at least :data:`MIN_SHARE`; names compared with and then without namespaces, so
    ``Beta:Hips`` and ``mixamorig1:Hips`` are found), else ``"unknown"``. Ties go to the
    convention matched by more exact names, then to one whose names carry namespaces as the
    skeleton's do, then to the first in :data:`CONVENTIONS`."""
    present = set(joint_names)
    best = max(CONVENTIONS, key=lambda c: _score(convention_map(c), present))  # max keeps the first of ties
    return best if _share(best, present) >= MIN_SHARE else "unknown"


def canonical_joints(joint_names: Iterable[str], convention: str | None = None) -> dict[str, str]:
    """Canonical joint -> the name of that joint in a skeleton, for those it has.

    ``convention``: one of :data:`CONVENTIONS`; None detects it (an unknown convention maps
    nothing).
    """
    present = set(joint_names)
    convention = detect_convention(present) if convention is None else convention
    if convention == "unknown":
        return {}
    return _resolve(convention_map(convention), present)


# ------------------------------------------------------------------------------ user maps

_USER_KEYS = {"convention", "description", "joints", "parts"}


@dataclass(frozen=True)
class JointMap:
    """A joint map: canonical joint -> the clip joint names to try, first match wins."""

    name: str
    """the convention's name (a built-in convention or a user map's ``convention``)"""
    joints: dict[str, tuple[str, ...]]
    """canonical joint -> candidate clip joint names (empty: none)"""
    parts: dict[str, str] = field(default_factory=dict)
    """canonical joint -> the character's bodypart (user maps only; empty: canonical names)"""
    source: str = ""
    """the map file"""

    def resolve(self, joint_names: Iterable[str]) -> dict[str, str]:
        """canonical joint -> the clip joint it maps to, for those the clip has"""
        return _resolve(self.joints, set(joint_names))

    def share(self, joint_names: Iterable[str]) -> float:
        """share of this map's canonical joints that a skeleton has"""
        return self.score(joint_names)[0]

    def score(self, joint_names: Iterable[str]) -> tuple[float, float, bool]:
        """how well the map fits a skeleton (larger is better; see :func:`detect_convention`)"""
        return _score(self.joints, set(joint_names))


def builtin_map(convention: str) -> JointMap:
    """The built-in map of ``convention`` as a :class:`JointMap`."""
    return JointMap(convention, convention_map(convention), {}, str(MAPS_DIR / f"{convention}.yaml"))


def read_map_file(path) -> JointMap:
    """Read a user joint map (YAML).  Format::

        convention: my_rig                # a name for messages and reports
        description: what skeletons it is for
        joints:                           # canonical joint -> clip joint name(s), or null
          hips: pelvis
          thigh_l: [l_thigh, LeftThigh]   # first match wins
          ...                             # canonical joints left out map to nothing
        parts:                            # optional: canonical joint -> character bodypart
          thigh_l: left_upper_leg

    Canonical joints: see :data:`CANONICAL_JOINTS`.  Errors name the file and the key.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise MotionError(f"{path}: cannot read the joint map: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise MotionError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise MotionError(f"{path}: a joint map is a mapping with the keys "
                          f"{', '.join(sorted(_USER_KEYS))}")
    unknown = sorted(set(map(str, data)) - _USER_KEYS)
    if unknown:
        raise MotionError(f"{path}: unknown key(s) {', '.join(unknown)}; known keys: "
                          f"{', '.join(sorted(_USER_KEYS))}")
    if "joints" not in data or not isinstance(data["joints"], dict) or not data["joints"]:
        raise MotionError(f"{path}: joints: expected a mapping canonical joint -> clip joint "
                          f"name(s); canonical joints: {', '.join(CANONICAL_JOINTS)}")
    name = data.get("convention", path.stem)
    if not isinstance(name, str) or not name:
        raise MotionError(f"{path}: convention: expected a name")
    joints = {}
    for canonical, names in data["joints"].items():
        if canonical not in CANONICAL_JOINTS:
            raise MotionError(f"{path}: joints.{canonical}: not a canonical joint; canonical "
                              f"joints: {', '.join(CANONICAL_JOINTS)}")
        names = [] if names is None else [names] if isinstance(names, str) else names
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
            raise MotionError(f"{path}: joints.{canonical}: expected null, a joint name or a "
                              f"list of joint names")
        joints[canonical] = tuple(names)
    for canonical in CANONICAL_JOINTS:
        joints.setdefault(canonical, ())
    parts = data.get("parts") or {}
    if not isinstance(parts, dict):
        raise MotionError(f"{path}: parts: expected a mapping canonical joint -> bodypart name")
    for canonical, part in parts.items():
        if canonical not in CANONICAL_JOINTS:
            raise MotionError(f"{path}: parts.{canonical}: not a canonical joint; canonical "
                              f"joints: {', '.join(CANONICAL_JOINTS)}")
        if not isinstance(part, str) or not part:
            raise MotionError(f"{path}: parts.{canonical}: expected a bodypart name")
    return JointMap(name, {c: joints[c] for c in CANONICAL_JOINTS}, dict(parts), str(path))


def user_map_files() -> list[Path]:
    """The user maps of the project: ``*.yaml`` in ``./mocap/maps`` and in the source tree's
    ``mocap/maps`` (each file once)."""
    seen, files = set(), []
    for folder in (Path.cwd() / "mocap" / "maps", PROJECT_MAPS_DIR):
        if folder.is_dir():
            for path in sorted(folder.glob("*.yaml")):
                key = path.resolve()
                if key not in seen:
                    seen.add(key)
                    files.append(path)
    return files


def detect_map(joint_names: Iterable[str], *, user_maps: bool = True) -> JointMap | None:
    """The map, built-in or a user map in the project's ``mocap/maps``, whose canonical joints a
    skeleton has the largest share of (at least :data:`MIN_SHARE`); built-ins win ties.
    None when none reaches that share."""
    present = set(joint_names)
    candidates = [builtin_map(c) for c in CONVENTIONS]
    if user_maps:
        candidates += [read_map_file(p) for p in user_map_files()]
    best = max(candidates, key=lambda m: m.score(present))  # max keeps the first of ties
    return best if best.share(present) >= MIN_SHARE else None
