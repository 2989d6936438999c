"""Skeleton naming conventions and their maps to diffwalk's canonical joints.

A retargeter needs to know which joint of a clip is the left thigh.  Every known convention
has a map in ``mocap/maps/<convention>.yaml``: for each canonical joint in
:data:`CANONICAL_JOINTS`, the joint names to try in that convention, first match wins (or
``null`` where the convention has no such joint).  A convention is detected from a clip's joint
names by the share of its canonical joints that it finds.
"""

from __future__ import annotations

import functools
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

MAPS_DIR = Path(__file__).resolve().parents[2] / "mocap" / "maps"
"""where the convention maps live"""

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


def _resolve(candidates: dict[str, tuple[str, ...]], present: set[str]) -> dict[str, str]:
    return {canonical: next(n for n in names if n in present)
            for canonical, names in candidates.items() if any(n in present for n in names)}


def _share(convention: str, present: set[str]) -> float:
    candidates = convention_map(convention)
    wanted = sum(1 for names in candidates.values() if names)
    return len(_resolve(candidates, present)) / wanted


def detect_convention(joint_names: Iterable[str]) -> str:
    """The convention in :data:`CONVENTIONS` whose canonical joints a skeleton has the largest
    share of (at least :data:`MIN_SHARE`), else ``"unknown"``."""
    present = set(joint_names)
    best = max(CONVENTIONS, key=lambda c: _share(c, present))  # max keeps the first of ties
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
