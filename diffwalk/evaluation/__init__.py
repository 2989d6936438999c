"""Evaluation of controllers: rollouts with perturbations, metrics of the whole motion
(posture, global path, effort), validation and test rollouts, robustness (pushes, noise, a
changed world, MuJoCo) and ``diffwalk evaluate``. Importing this package does no work."""
