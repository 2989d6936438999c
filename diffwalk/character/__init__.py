"""Characters: bodypart lists, their compiled articulation, built-ins and MJCF."""

from .articulation import (
    Articulation,
    AxisSpec,
    CharacterError,
    DriveSpec,
    GeomSpec,
    PartSpec,
    body_com_positions,
    compile_parts,
    forward_kinematics,
)
from .spec import builtin_names, load_character, parse_character

__all__ = [
    "Articulation", "AxisSpec", "CharacterError", "DriveSpec", "GeomSpec", "PartSpec",
    "body_com_positions", "compile_parts", "forward_kinematics", "builtin_names",
    "load_character", "parse_character",
]
