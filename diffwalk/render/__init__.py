"""Pictures of the simulated character (:mod:`.matplotlib_render`), its video
(:mod:`.video`: preview.mp4 / preview.gif), the animated glTF (:mod:`.glb`: motion.glb) and the
run outputs for animators' tools (:mod:`.outputs`)."""

from .matplotlib_render import render_frames

__all__ = ["render_frames"]
