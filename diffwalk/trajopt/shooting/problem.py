"""Shooting problem files: controls optimised through the Warp simulator itself.

The same family as the collocation gait problems (one loader,
:func:`diffwalk.trajopt.problem.load_problem`, picks the schema by ``method``); every key
is a field below, an unknown key or a bad value is one line naming the file and the key
(exit status 2 at the CLI). Example (``problems/walk_cycle.yaml``)::

    method: multiple_shooting
    character: walker
    strength: human
    reference: {clip: ../mocap/walk.bvh}
    horizon: {cycles: 1}
    segments: 8
    objective: {track: 1.0, effort: 0.001}
    solver: {algorithm: alm}
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path

from ..problem import ProblemError, _from_dict, replace_nested

ALGORITHMS = ("alm", "lbfgs", "mma", "slsqp", "auglag", "adam")
CONTROL_KINDS = ("targets", "targets_strength", "torque")
START_SOURCES = ("reference", "standing", "lying_back")


@dataclass(frozen=True)
class Horizon:
    """how long the optimised motion is"""

    cycles: float | None = None
    """cycles of the reference clip (its loop, as ``diffwalk imitate`` finds it)"""
    seconds: float | None = None
    """or a duration [s]; exactly one of the two"""

    def check(self, err):
        if (self.cycles is None) == (self.seconds is None):
            err("horizon", "needs exactly one of cycles and seconds")
        for k in ("cycles", "seconds"):
            v = getattr(self, k)
            if v is not None and not (math.isfinite(v) and 0 < v <= 600):
                err(f"horizon.{k}", f"must be a positive number (at most 600), got {v}")


@dataclass(frozen=True)
class Reference:
    """the motion the ``track`` objective term follows"""

    clip: str | None = None
    """BVH, DeepMimic motion or reference .npz, relative to the problem file (retargeted to the
    character as ``diffwalk imitate`` does; a loop is found in a clip that does not loop)"""
    phase: float = 0.0
    """where in the clip's cycle the horizon starts, in [0, 1)"""

    def check(self, err):
        if not 0.0 <= self.phase < 1.0:
            err("reference.phase", f"must be in [0, 1), got {self.phase}")


@dataclass(frozen=True)
class Start:
    """the state the motion starts from"""

    source: str = "reference"
    """reference: the clip's state at reference.phase; standing: the character's rest pose,
    settled on the ground for 1 s; lying_back: lying on the back, settled for 1.5 s"""
    free: bool = True
    """the start state is optimised too (with single shooting: only with method
    multiple_shooting or when the objective wants it; its distance from the source counts in
    ``start_weight``); false: the start is fixed"""
    start_weight: float = 0.0
    """weight of the squared distance of a free start from its source (1 cm and 0.1 m/s
    count as 1; 0: the other terms alone place it)"""

    def check(self, err):
        if self.source not in START_SOURCES:
            err("start.source", f"must be one of {', '.join(START_SOURCES)}, got {self.source!r}")
        if not (math.isfinite(self.start_weight) and self.start_weight >= 0):
            err("start.start_weight", f"must be a number >= 0, got {self.start_weight}")


@dataclass(frozen=True)
class Controls:
    """what is optimised per control knot"""

    kind: str = "targets"
    """targets: drive targets of every driven hinge at full strength (the drives' own gains and
    torque limits); targets_strength: targets and a strength in [0, 1] per driven joint (the
    joint's torque limit times strength, as a policy's actions); torque: hinge torques, drives
    off, bounded by each joint's max force"""
    hold: int = 1
    """physics steps each knot's control is held (1: per physics step; the character's
    decision rate: physics_hz / control_hz)"""
    target_margin_deg: float = 0.0
    """the optimised angles may lie this far outside the joint limits [deg]"""
    lead: bool = True
    """targets and targets_strength: the variables are the hinge angles the drives should
    reach, the drive target leads them by the drive's time constant,
    ``target = p + (kd / kp) dp/dt`` (dp/dt by backward differences of the knots, from the
    segment's start angle at its first knot): the drive's first-order lag is undone, which
    conditions the problem far better than raw targets (false: the variables are the targets)"""
    start_scale: float = 0.1
    """the generalized coordinates of the segment starts enter the optimiser divided by this
    (they move the whole segment; the controls' and the velocities' scale is 1)"""

    def check(self, err):
        if self.kind not in CONTROL_KINDS:
            err("controls.kind", f"must be one of {', '.join(CONTROL_KINDS)}, got {self.kind!r}")
        if not 1 <= self.hold <= 100:
            err("controls.hold", f"must be 1 to 100 physics steps, got {self.hold}")
        if not (math.isfinite(self.target_margin_deg) and 0 <= self.target_margin_deg <= 90):
            err("controls.target_margin_deg", f"must be in [0, 90], got {self.target_margin_deg}")
        if not (math.isfinite(self.start_scale) and self.start_scale > 0):
            err("controls.start_scale", f"must be a positive number, got {self.start_scale}")


@dataclass(frozen=True)
class Solver:
    """the optimiser (see diffwalk.trajopt.shooting.solvers)"""

    algorithm: str = "alm"
    """alm: augmented Lagrangian, each subproblem by nlopt's L-BFGS (one backward pass per
    evaluation, the default); lbfgs: nlopt L-BFGS with the constraints as quadratic penalties;
    mma, slsqp, auglag: nlopt's constrained algorithms (the constraint Jacobian, one backward
    pass per constraint row); adam: torch Adam on the penalty form"""
    max_iter: int = 3000
    """objective evaluations in all (each a forward and backward pass through the simulator)"""
    max_seconds: float = 300.0
    """wall-clock limit [s]"""
    defect_tol: float = 1.0e-4
    """largest |continuity defect| [m, rad, m/s, rad/s] and constraint violation accepted"""
    tol: float = 1.0e-8
    """relative change of the objective at which a subproblem stops"""
    penalty: float = 100.0
    """initial penalty weight (alm, auglag) or fixed weight (lbfgs, adam, mma's objective) of
    the squared defects [per unit^2]"""
    penalty_growth: float = 10.0
    """alm: penalty factor when a subproblem did not reduce the violation by a quarter"""
    outer_iter: int = 12
    """alm: most multiplier updates"""
    inner_iter: int = 300
    """alm: most evaluations per subproblem"""
    lbfgs_memory: int = 20
    """stored gradient pairs of nlopt's L-BFGS"""
    adam_lr: float = 0.01
    """adam: learning rate (in the scaled variables)"""
    threads: int = 1
    """torch threads (Warp's CPU kernels run on one)"""
    window: int = 3
    """multiple shooting's initial guess by a sliding window (0: off): single shooting of
    ``window`` segments from the end of the part already fixed, the first of them kept, one
    segment further each time; the segment starts then are where the controls bring them (no
    defects), and the whole horizon is optimised from there"""
    window_evals: int = 45
    """evaluations per window"""
    window_penalty: float = 10000.0
    """after the sliding-window guess (no defects), the augmented Lagrangian's first penalty:
    large, so that the whole-horizon optimisation stays near feasibility"""
    segment_starts: str = "simulated"
    """multiple shooting's initial segment starts: simulated (each segment starts where the
    initial controls bring the previous one: no defects at the start) | reference (the
    reference's states)"""

    def check(self, err):
        if self.algorithm not in ALGORITHMS:
            err("solver.algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if not 0 <= self.window <= 50:
            err("solver.window", f"must be 0 to 50 segments, got {self.window}")
        for k in ("max_iter", "outer_iter", "inner_iter", "lbfgs_memory", "threads", "window_evals"):
            if getattr(self, k) < 1:
                err(f"solver.{k}", f"must be at least 1, got {getattr(self, k)}")
        for k in ("max_seconds", "defect_tol", "tol", "penalty", "adam_lr", "window_penalty"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                err(f"solver.{k}", f"must be a positive number, got {v}")
        if self.segment_starts not in ("simulated", "reference"):
            err("solver.segment_starts", f"must be simulated or reference, got {self.segment_starts!r}")
        if not self.penalty_growth > 1:
            err("solver.penalty_growth", f"must be above 1, got {self.penalty_growth}")


@dataclass(frozen=True)
class Replay:
    """the open-loop replay of the optimised controls in the Warp simulator"""

    extra_seconds: float = 0.0
    """simulate this long past the horizon with the last control held (a jump's flight)"""

    def check(self, err):
        if not (math.isfinite(self.extra_seconds) and 0 <= self.extra_seconds <= 60):
            err("replay.extra_seconds", f"must be in [0, 60], got {self.extra_seconds}")


@dataclass(frozen=True)
class ShootingProblem:
    """A trajectory optimisation through the Warp simulator (module docstring)."""

    method: str = "multiple_shooting"
    """shooting: one rollout over the horizon; multiple_shooting: ``segments`` rollouts from
    their own start states, joined by continuity (defect) constraints, simulated as batched
    worlds in parallel"""
    character: str = "walker"
    """built-in character name or character file"""
    strength: str = "auto"
    """the character's strength preset (auto: human where the character has it, else the
    file's drives; file; human; ...)"""
    physics_hz: float = 75.0
    """physics steps per second (the rate of the tracking samples and of controls.hold)"""
    substeps: int = 8
    """simulator substeps per physics step"""
    horizon: Horizon = field(default_factory=lambda: Horizon(cycles=1.0))
    segments: int = 1
    """multiple shooting: the horizon in this many segments (1: single shooting)"""
    periodic: bool = False
    """the end state equals the start state, the root moved by the horizontal displacement the
    reference makes over the horizon (a loop ``diffwalk imitate`` can repeat)"""
    reference: Reference = field(default_factory=Reference)
    start: Start = field(default_factory=Start)
    controls: Controls = field(default_factory=Controls)
    objective: dict = field(default_factory=lambda: {"track": 1.0})
    """objective terms by name (diffwalk.trajopt.shooting.terms.TERMS), each a weight or a
    mapping {weight: w, option: value, ...}; all are minimised"""
    constraints: tuple = ()
    """inequalities on quantities of the motion, each {quantity: NAME, at: end | all | start |
    [t0, t1] (seconds), min: x, max: y, body: NAME (where the quantity needs one)}"""
    solver: Solver = field(default_factory=Solver)
    replay: Replay = field(default_factory=Replay)
    sim: dict = field(default_factory=dict)
    """simulator options (diffwalk.sim.SimOptions), e.g. {friction: 0.8}"""
    source: str = ""
    """the file it was read from (set by the loader)"""
    base_dir: str = "."
    """directory that relative paths are taken from (set by the loader)"""

    def check(self, err):
        from .terms import QUANTITIES, TERMS

        if self.method not in ("shooting", "multiple_shooting"):
            err("method", f"must be shooting or multiple_shooting, got {self.method!r}")
        if not (math.isfinite(self.physics_hz) and 10 <= self.physics_hz <= 2000):
            err("physics_hz", f"must be in [10, 2000], got {self.physics_hz}")
        if not 1 <= self.substeps <= 64:
            err("substeps", f"must be 1 to 64, got {self.substeps}")
        if not 1 <= self.segments <= 500:
            err("segments", f"must be 1 to 500, got {self.segments}")
        if self.method == "shooting" and self.segments != 1:
            err("segments", f"must be 1 with method: shooting (multiple_shooting splits the horizon), got {self.segments}")
        for sub in (self.horizon, self.reference, self.start, self.controls, self.solver, self.replay):
            sub.check(err)
        if self.horizon.cycles is not None and not self.reference.clip:
            err("horizon.cycles", "needs a reference clip (reference.clip); or give horizon.seconds")
        if self.start.source == "reference" and not self.reference.clip:
            err("start.source", "reference needs a reference clip (reference.clip)")
        if self.periodic and not self.reference.clip:
            err("periodic", "needs a reference clip (its displacement over the horizon)")
        if not self.objective:
            err("objective", "needs at least one term")
        for name, spec in self.objective.items():
            if name not in TERMS:
                err(f"objective.{name}", f"is not an objective term; known: {', '.join(sorted(TERMS))}")
            TERMS[name].parse(spec, lambda k, m, n=name: err(f"objective.{n}{'.' + k if k else ''}", m))
            if TERMS[name].needs_reference and not self.reference.clip:
                err(f"objective.{name}", "needs a reference clip (reference.clip)")
        for i, c in enumerate(self.constraints):
            where = f"constraints[{i}]"
            if not isinstance(c, dict):
                err(where, f"must be a mapping {{quantity, at, min, max}}, got {c!r}")
            QUANTITIES.parse_constraint(c, lambda k, m, w=where: err(f"{w}{'.' + k if k else ''}", m))
        from ...sim.model import SimOptions

        known = {f.name for f in dataclasses.fields(SimOptions)}
        for k, v in self.sim.items():
            if k not in known:
                err(f"sim.{k}", f"is not a simulator option; known: {', '.join(sorted(known))}")
            if k == "gravity":
                if not (isinstance(v, (list, tuple)) and len(v) == 3 and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
                    err("sim.gravity", f"must be a list of 3 numbers, got {v!r}")
            elif k == "contact":
                if not isinstance(v, bool):
                    err("sim.contact", f"must be true or false, got {v!r}")
            elif isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                err(f"sim.{k}", f"must be a number >= 0, got {v!r}")

    def clip_path(self) -> Path | None:
        if not self.reference.clip:
            return None
        p = Path(self.reference.clip)
        return p if p.is_absolute() else Path(self.base_dir) / p

    def replace(self, **changes) -> "ShootingProblem":
        """a copy with fields replaced; nested ones by 'solver.algorithm'-style keys"""
        return replace_nested(self, changes)

    def checked(self, where: str = "<problem>") -> "ShootingProblem":
        def err(key, msg):
            raise ProblemError(f"{where}: {key} {msg}")

        self.check(err)
        return self


def shooting_problem_from_dict(data: dict, where: str = "<problem>",
                               base_dir: str | os.PathLike = ".") -> ShootingProblem:
    """a ShootingProblem from a parsed mapping; ProblemError names ``where`` and the key"""
    prob = _from_dict(ShootingProblem, data, where, "")
    prob = dataclasses.replace(prob, source=str(where), base_dir=str(base_dir))
    if not isinstance(prob.constraints, tuple):
        prob = dataclasses.replace(prob, constraints=tuple(prob.constraints))
    return prob.checked(where)


__all__ = ["ShootingProblem", "shooting_problem_from_dict", "ALGORITHMS", "CONTROL_KINDS", "typing"]
