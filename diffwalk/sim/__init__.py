"""The differentiable Warp simulator of a character's bodypart list."""

from .model import Control, Model, Scratch, SimOptions, Simulator, State, Tape, contact_points

__all__ = ["Control", "Model", "Scratch", "SimOptions", "Simulator", "State", "Tape", "contact_points"]
