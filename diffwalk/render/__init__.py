"""Pictures of the simulated character."""

from .matplotlib_render import render_frames

__all__ = ["render_frames"]
