"""Several clips as one playback: the reference of a tracker that learns many clips at once.

A :class:`MultiPlayback` holds the :class:`~diffwalk.learn.playback.Playback` of every clip
(each a loop or a whole clip, as ``env.episode`` chose for it) and answers what the
environment, the training and the evaluation ask of one: a physics step ``k`` carries its
clip in its high bits, ``k = clip * STRIDE + step``, so that ``k + frame_skip`` stays in the
same clip and every caller that only adds to ``k`` works unchanged. Random episode starts draw
a clip (each with equal probability) and a frame of it; evaluation starts are spread over the
clips (start ``i`` on clip ``i % K``) and over each clip's frames.

The tracker is conditioned on the reference, not on a clip: its observation has the
reference's upcoming pose (the pose at the end of the decision, as a single-clip policy's has)
and no phase -- the phase features are constant (``phase_angle`` is 0) -- so the same policy
follows a clip it was not trained on (``MultiPlayback([playback])``).
"""

from __future__ import annotations

import numpy as np
import torch

from .playback import Playback

STRIDE = 1 << 40
"""physics steps per clip in the encoded step index (far beyond any episode)"""


class MultiPlayback:
    """The playbacks of several clips of one character, as one (see the module docstring)."""

    def __init__(self, playbacks: list[Playback], names: list[str] | None = None):
        if not playbacks:
            raise ValueError("MultiPlayback needs at least one playback")
        hz = {float(p.hz) for p in playbacks}
        if len(hz) != 1:
            raise ValueError(f"the playbacks have different rates: {sorted(hz)}")
        self.playbacks = list(playbacks)
        self.names = list(names) if names is not None else [p.source for p in playbacks]
        self.hz = float(playbacks[0].hz)
        self.once = False
        """(whole clips among them answer ``ended`` for themselves)"""
        self.source = "; ".join(self.names)
        self.cycle = (0, 0)
        p0 = playbacks[0]
        self.displacement = torch.zeros(3, dtype=p0.q.dtype)
        """no single direction of travel (path metrics use each reference's heading)"""
        self.raw_body_pos = None

    # ------------------------------------------------------------------------------------
    @property
    def clips(self) -> int:
        return len(self.playbacks)

    @property
    def frames(self) -> int:
        """frames of the first clip (a one-clip MultiPlayback is that clip)"""
        return self.playbacks[0].frames

    @property
    def period(self) -> float:
        return self.playbacks[0].period

    @property
    def episode(self) -> str:
        return "multi" if self.clips > 1 else self.playbacks[0].episode

    @staticmethod
    def split(k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k = torch.as_tensor(k, dtype=torch.long)
        c = torch.div(k, STRIDE, rounding_mode="floor")
        return c, k - c * STRIDE

    @staticmethod
    def join(clip: torch.Tensor | int, step: torch.Tensor | np.ndarray | int) -> torch.Tensor:
        return torch.as_tensor(clip, dtype=torch.long) * STRIDE + torch.as_tensor(step, dtype=torch.long)

    # ------------------------------------------------------------------------------------
    def at(self, k: torch.Tensor) -> dict[str, torch.Tensor]:
        c, s = self.split(k)
        if self.clips == 1:
            return self.playbacks[0].at(s)
        out = None
        for i, pb in enumerate(self.playbacks):
            m = c == i
            if not bool(m.any()):
                continue
            part = pb.at(s[m])
            part.setdefault("raw_body_pos", part["body_pos"])
            if out is None:
                out = {key: torch.zeros((len(s),) + v.shape[1:], dtype=v.dtype) for key, v in part.items()}
            for key, v in part.items():
                out[key][m] = v
        return out

    def phase(self, k: torch.Tensor) -> torch.Tensor:
        """each step's phase within its own clip"""
        c, s = self.split(k)
        out = torch.zeros(s.shape, dtype=self.playbacks[0].q.dtype)
        for i, pb in enumerate(self.playbacks):
            m = c == i
            if bool(m.any()):
                out[m] = pb.phase(s[m])
        return out

    def phase_angle(self, k: torch.Tensor) -> torch.Tensor:
        """0: a tracker observes no phase (see the module docstring)"""
        return torch.zeros(torch.as_tensor(k).shape, dtype=self.playbacks[0].q.dtype)

    def ended(self, k: torch.Tensor, hold_steps: int) -> torch.Tensor:
        c, s = self.split(k)
        out = torch.zeros(s.shape, dtype=torch.bool)
        for i, pb in enumerate(self.playbacks):
            m = c == i
            if bool(m.any()):
                out[m] = pb.ended(s[m], hold_steps)
        return out

    def random_start(self, n: int, generator: torch.Generator) -> torch.Tensor:
        c = torch.randint(0, self.clips, (int(n),), generator=generator)
        frames = torch.tensor([p.frames for p in self.playbacks], dtype=torch.long)
        u = torch.rand(int(n), generator=generator, dtype=torch.float64)
        s = torch.minimum((u * frames[c]).long(), frames[c] - 1)
        return self.join(c, s)

    def spread(self, n: int, offset: float = 0.0) -> np.ndarray:
        """start ``i`` on clip ``i % K``, the starts of each clip spread over its frames"""
        out = np.zeros(n, dtype=np.int64)
        for i in range(self.clips):
            idx = np.arange(i, n, self.clips)
            if len(idx):
                out[idx] = int(self.join(i, 0)) + self.playbacks[i].spread(len(idx), offset)
        return out

    def reference_states(self) -> torch.Tensor:
        return torch.cat([p.reference_states() for p in self.playbacks])

    def q_numpy(self, steps: int, start: int = 0) -> np.ndarray:
        return self.at(torch.arange(start, start + steps))["q"].double().numpy()
