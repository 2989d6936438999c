"""diffwalk: differentiable-physics trajectory optimization and motion imitation for
simulated humanoids."""

__version__ = "0.1.0"
