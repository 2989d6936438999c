"""The motions of a run directory as body frames, for rendering.

Every kind of run writes its simulated motion on the character's own skeleton as BVH
(``motion.bvh``: demo, imitate, train, play, trajopt by shooting; ``replay.bvh``: trajopt by
collocation) and names its character in a JSON record (``config.json``, ``problem.json``,
``report.json``, ``metrics.json``, or the run's parent for ``play/<schedule>/``). The BVH's
joints are the character's bodies with their rest offsets (:func:`diffwalk.sim.export.
clip_from_trajectory`), so the clip's own forward kinematics gives the body frames directly
(no hinge angles to fit). The reference, where there is one, is ``reference.bvh`` (train,
play: on the motion's timeline) or ``reference.npz`` (imitate, trajopt: the reference in the
character's coordinates, at its own frame rate, through the character's forward kinematics).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..character import Articulation, forward_kinematics
from ..errors import UsageError

MOTION_FILES = ("motion.bvh", "replay.bvh")
REFERENCE_FILES = ("reference.bvh", "reference.npz")
RECORDS = ("config.json", "problem.json", "report.json", "metrics.json", "play.json")


@dataclass(frozen=True)
class Stream:
    """one character's motion as body frames"""

    name: str
    """``motion`` or ``reference``"""
    source: Path
    fps: float
    body_pos: np.ndarray
    """(T, nb, 3) [m]"""
    body_rot: np.ndarray
    """(T, nb, 3, 3)"""

    @property
    def frame_count(self) -> int:
        return len(self.body_pos)


def _recorded_characters(run: Path) -> list[tuple[Path, str]]:
    """(record, character) pairs the run and its parents name, nearest first"""
    found = []
    for d in (run, run.parent, run.parent.parent):
        for name in RECORDS:
            p = d / name
            if not p.is_file():
                continue
            try:
                data = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if not isinstance(data, dict):
                continue
            c = data.get("character")
            if c is None and isinstance(data.get("problems"), list) and data["problems"]:
                first = data["problems"][0]
                c = first.get("character") if isinstance(first, dict) else None
            if isinstance(c, str) and c:
                found.append((p, c))
        if found:
            break
    return found


def run_character(run: Path, character: str | None = None) -> Articulation:
    """the run's character (``character`` overrides what the run records)"""
    from ..character import load_character
    from ..character.articulation import CharacterError

    if character is not None:
        return load_character(character)
    records = _recorded_characters(run)
    if not records:
        raise UsageError(f"{run}: no config.json, problem.json, report.json or metrics.json naming the character "
                         f"(pass --character NAME_OR_FILE)")
    why = ""
    for record, name in records:
        for candidate in (name, str(record.parent / name)):
            try:
                return load_character(candidate)
            except CharacterError as e:
                why = str(e)
    raise UsageError(f"{records[0][0]}: character {records[0][1]!r} cannot be loaded ({why}); "
                     f"pass --character NAME_OR_FILE")


def _find(run: Path, names: tuple[str, ...]) -> Path | None:
    return next((run / n for n in names if (run / n).is_file()), None)


def _bvh_stream(name: str, path: Path, art: Articulation) -> Stream:
    from ..motion.bvh import read_bvh
    from scipy.spatial.transform import Rotation

    from ..motion.native import skeleton_matches

    clip = read_bvh(path, units="cm", up="y")  # as diffwalk writes it (a fallen body fools the guess)
    why = skeleton_matches(clip, art)
    if why is not None:
        raise UsageError(f"{path}: not a motion of character {art.name!r} ({why}); pass --character")
    idx = [clip.joint_names.index(b) for b in art.body_names]
    rot = clip.world_rotations()[:, idx]
    pos = clip.world_positions()[:, idx]
    mats = Rotation.from_quat(rot.reshape(-1, 4)).as_matrix().reshape(rot.shape[:2] + (3, 3))
    return Stream(name, path, round(float(clip.fps), 6), pos, mats)  # BVH frame times are rounded


def _npz_stream(name: str, path: Path, art: Articulation) -> Stream:
    from ..motion.errors import MotionError
    from ..motion.reference import Reference

    ref = Reference.load(path)
    if ref.character != art.name or ref.q.shape[1] != art.coord_count:
        raise MotionError(f"{path}: a reference of character {ref.character!r} with {ref.q.shape[1]} coordinates, "
                          f"not of {art.name!r} ({art.coord_count})")
    pos, rot = forward_kinematics(art, ref.q)
    return Stream(name, path, float(ref.fps), pos, rot)


def load_streams(run: str | Path, what: str = "motion", character: str | None = None
                 ) -> tuple[Articulation, list[Stream]]:
    """the run's character and its streams: ``what`` is motion, reference or both; bad input
    (no such directory, no motion, a motion of another character) is a one-line UsageError
    or MotionError"""
    run = Path(run)
    if not run.is_dir():
        raise UsageError(f"{run}: no such run directory" if not run.exists() else f"{run}: not a directory")
    motion = _find(run, MOTION_FILES)
    reference = _find(run, REFERENCE_FILES)
    if what in ("motion", "both") and motion is None:
        raise UsageError(f"{run}: no motion.bvh or replay.bvh: not a diffwalk run directory with a motion")
    if what in ("reference", "both") and reference is None:
        raise UsageError(f"{run}: no reference.bvh or reference.npz: the run has no reference motion")
    art = run_character(run, character)
    streams = []
    if what in ("motion", "both"):
        streams.append(_bvh_stream("motion", motion, art))
    if what in ("reference", "both"):
        load = _bvh_stream if reference.suffix == ".bvh" else _npz_stream
        streams.append(load("reference", reference, art))
    return art, streams
