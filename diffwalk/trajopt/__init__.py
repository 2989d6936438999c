"""Trajectory optimization: the simulator's dynamics in CasADi (``dynamics``)."""

from .dynamics import CasadiDynamics

__all__ = ["CasadiDynamics"]
