"""The differentiable Warp simulator of a character's bodypart list."""

from .model import SCALES, Control, Effort, Model, Scratch, SimOptions, Simulator, State, Tape, contact_points

__all__ = ["SCALES", "Control", "Effort", "Model", "Scratch", "SimOptions", "Simulator", "State", "Tape",
           "contact_points"]
