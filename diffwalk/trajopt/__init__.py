"""Trajectory optimization with the simulator's dynamics in CasADi.

- :mod:`.dynamics`: :class:`CasadiDynamics`, the Warp simulator's model in CasADi (equal to the
  Warp step to rounding), with continuous-time pieces for collocation
- :mod:`.gaitmodel`: those pieces in the gait problems' coordinates (Euler-angle root)
- :mod:`.collocation`: trapezoidal, Hermite-Simpson and Radau collocation schemes
- :mod:`.mirror`: left/right mirroring of a character's coordinates
- :mod:`.gait`: the periodic half-cycle gait problem (IPOPT) and its solve report
- :mod:`.problem`: gait problem files (schema, loading with clear errors)
- :mod:`.warmstart`, :mod:`.cyclic`: initial guesses from a retargeted clip or a standing pose
- :mod:`.trajectory`, :mod:`.replay`, :mod:`.outputs`: the solved gait over whole cycles, its
  replay in Warp, the Reference / BVH / plots written by ``diffwalk trajopt`` (:mod:`.cli`,
  :mod:`.runner`); :mod:`.bench`: the solve-time table
"""

from .dynamics import CasadiDynamics

__all__ = ["CasadiDynamics"]
