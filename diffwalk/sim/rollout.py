"""Rollouts: control steps of several substeps, differentiable on a ``wp.Tape``.

A differentiable rollout keeps one State and one Scratch per substep, so the tape never sees
an array overwritten; the non-differentiable path (``Simulator.simulate``) reuses two. Run
again (on a new tape, or after ``tape.reset()``), a differentiable rollout replays the
launches each substep recorded the first time (see ``Simulator.step``): make it once and
reuse it.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .model import Control, Model, Scratch, Simulator, State

CONTROL_HZ = 75.0 / 5.0
"""decisions per second (the thesis: physics at 75 Hz, a decision every 5 physics steps)"""
PHYSICS_HZ = 75.0
"""the thesis' physics rate; diffwalk subdivides each physics step into substeps"""


class Rollout:
    """``steps`` control steps, each holding one Control for ``substeps`` substeps of
    ``dt / substeps`` seconds, over ``world_count`` worlds.

    ``states[i]`` is the state after ``i`` substeps; ``controls[t]`` the control of step ``t``.
    """

    def __init__(self, sim: Simulator, world_count: int, steps: int, substeps: int, dt: float,
                 requires_grad: bool = True):
        self.sim = sim
        self.model: Model = sim.model
        self.world_count = world_count
        self.steps = steps
        self.substeps = substeps
        self.dt = dt
        self.h = dt / substeps
        self.requires_grad = requires_grad
        m = self.model
        self.states: list[State] = [m.state(world_count, requires_grad=requires_grad)
                                    for _ in range(steps * substeps + 1)]
        self.controls: list[Control] = [m.control(world_count, requires_grad=requires_grad) for _ in range(steps)]
        self.scratch: list[Scratch] = [Scratch(m, world_count, requires_grad) for _ in range(steps * substeps)] \
            if requires_grad else [sim.scratch(world_count, False)] * (steps * substeps)

    @property
    def initial(self) -> State:
        return self.states[0]

    @property
    def final(self) -> State:
        return self.states[-1]

    def state_at(self, step: int) -> State:
        """the state after ``step`` control steps"""
        return self.states[step * self.substeps]

    def run(self, first_step: int = 0, last_step: int | None = None) -> None:
        """simulate control steps [first_step, last_step) (record on a tape if one is active)"""
        last = self.steps if last_step is None else last_step
        for t in range(first_step, last):
            c = self.controls[t]
            for s in range(self.substeps):
                i = t * self.substeps + s
                self.sim.step(self.states[i], self.states[i + 1], c, self.h, self.scratch[i])

    def set_targets(self, targets: np.ndarray) -> None:
        """targets: (steps, world_count, nv) drive target angles [rad]"""
        for t, c in enumerate(self.controls):
            c.target.assign(np.ascontiguousarray(targets[t], dtype=self.model._np_dtype))
