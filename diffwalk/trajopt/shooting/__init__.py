"""Trajectory optimisation through the Warp simulator itself: single and multiple shooting.

A problem file with ``method: shooting | multiple_shooting`` (:mod:`.problem`) poses it: the
character and its strength, the horizon, the controls (drive targets per physics step or per
decision, optionally strengths, or torques), the objective by term name (:mod:`.terms`:
tracking a clip, effort, jump height or distance, reaching, standing up, any reward of
:mod:`diffwalk.rewards`), inequality constraints on quantities of the motion, the solver.
:mod:`.transcription` turns variables into a simulated motion with gradients from the Warp
tape (segments as batched worlds), :mod:`.solvers` optimises it (nlopt L-BFGS, MMA, SLSQP,
AUGLAG, torch Adam, an augmented Lagrangian), :mod:`.replay` judges the result open loop in
Warp, :mod:`.runner` writes the run directory.
"""
