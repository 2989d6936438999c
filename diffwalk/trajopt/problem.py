"""Gait problem files: the schema (frozen dataclasses that reject unknown keys) and loading.

A problem file is YAML (read with ``safe_load``); every key is a field of one of the
dataclasses below, a typo is an error naming the file, the key path and the keys that exist,
and the CLI turns it into one line and exit status 2. Paths in the file are relative to the
file. Example (``problems/gait_walk.yaml``)::

    character: walker
    speed: 1.2
    half_period: [0.55, 0.75]
    mesh: {intervals: 25, method: hermite_simpson}
    solver: {hessian: exact}
    warm_start: {clip: ../mocap/walk.bvh}
    cost: {effort: 1.0, smoothness: 0.01}

The direction of travel: ``velocity: [vx, vy]`` in the character's heading frame (x forward,
y left; ``speed: v`` is short for ``velocity: [v, 0]``, give one of the two). The root's mean
heading stays the frame's x axis, so ``velocity: [-0.6, 0]`` walks backwards and
``velocity: [0, 0.4]`` sidesteps to the left. ``symmetry`` picks the formulation: ``mirror``
(one half cycle, the other half its left/right mirror image: forward and backward walking) or
``none`` (the full cycle, both steps as variables, periodic with the cycle's displacement: the
only one for a sideways velocity, since the mirror image of a step to the left is a step to
the right).
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import UsageError
from .collocation import METHODS

HESSIANS = ("exact", "limited-memory")
WARM_STARTS = ("clip", "standing", "steps")
SYMMETRIES = ("mirror", "none")
DEFAULT_SPEED = 1.2
"""[m/s] the forward speed of a problem that gives neither ``speed`` nor ``velocity``"""


class ProblemError(UsageError):
    """A problem file that cannot be used (one line: file, key, what was expected)."""


@dataclass(frozen=True)
class Mesh:
    """the time discretisation of the half cycle"""

    intervals: int = 25
    """mesh intervals per half cycle"""
    method: str = "hermite_simpson"
    """trapezoidal | hermite_simpson | radau"""
    degree: int = 3
    """Radau: collocation points per interval"""
    contact_forces: str = "variables"
    """variables: the contact forces are variables, constrained to the simulator's contact model
    (lifting: the stiff contact law is a constraint of its own); implicit: the model's forces
    inside the dynamics residual"""
    friction: str = "implicit"
    """with contact force variables: implicit: the friction law as f_t sqrt(|u_t|^2 + eps^2) +
    mu f_n u_t = 0 (the same law, less curvature); explicit: f_t = -mu f_n u_t / sqrt(...)"""

    def check(self, err):
        if self.intervals < 2:
            err("mesh.intervals", f"must be at least 2, got {self.intervals}")
        if self.method not in METHODS:
            err("mesh.method", f"must be one of {', '.join(METHODS)}, got {self.method!r}")
        if not 1 <= self.degree <= 5:
            err("mesh.degree", f"must be 1 to 5, got {self.degree}")
        if self.contact_forces not in ("variables", "implicit"):
            err("mesh.contact_forces", f"must be variables or implicit, got {self.contact_forces!r}")
        if self.friction not in ("implicit", "explicit"):
            err("mesh.friction", f"must be implicit or explicit, got {self.friction!r}")


@dataclass(frozen=True)
class Solver:
    """IPOPT (with MUMPS) options"""

    hessian: str = "exact"
    """exact | limited-memory (L-BFGS)"""
    max_iter: int = 1500
    tol: float = 1e-6
    """IPOPT's overall (scaled) optimality tolerance"""
    constr_viol_tol: float = 1e-10
    """largest constraint violation at success (of the scaled problem; see the report for the
    violation in physical units)"""
    acceptable_iter: int = 0
    """0: only a full success counts (IPOPT's 'acceptable' termination off)"""
    mu_strategy: str = "monotone"
    """IPOPT's barrier update: monotone (one linear solve per iteration) or adaptive (several)"""
    mu_init: float = 0.01
    """IPOPT's initial barrier parameter (the first solve)"""
    linear_solver_ordering: int = 5
    """MUMPS' pivot order (IPOPT's mumps_pivot_order): 5 METIS, 0 AMD, 7 automatic"""
    print_level: int = 0
    """IPOPT's console output, 0-12"""
    max_seconds: float = 1800.0
    """wall-clock limit of the whole solve [s]: every contact-homotopy stage and Hessian phase
    together (IPOPT's max_wall_time of each is what is left of it)"""
    homotopy: tuple = ()
    """contact-smoothing stages solved first, each a mapping of simulator options (e.g.
    {contact_width: 0.002, friction_velocity: 0.02}); each stage starts from the previous
    one's primal-dual solution and the last solve always uses the simulator's own contact"""
    homotopy_tol: float = 0.0
    """IPOPT's tol for the smoothed-contact stages (0: solver.tol); they only start the next"""
    lbfgs_iterations: int = 0
    """with hessian: exact, first this many iterations with the L-BFGS Hessian, then exact"""
    warm_mu_init: float = 1e-4
    """barrier parameter the exact phase starts from after the L-BFGS phase"""
    threads: int = 1
    """threads evaluating the trajectory points (CasADi map); the machine's other users count"""
    ipopt: dict = field(default_factory=dict)
    """further IPOPT options, passed as they are (e.g. {perturb_dec_fact: 0.9}); IPOPT rejects
    unknown ones"""

    def check(self, err):
        if self.hessian not in HESSIANS:
            err("solver.hessian", f"must be one of {', '.join(HESSIANS)}, got {self.hessian!r}")
        if self.mu_strategy not in ("adaptive", "monotone"):
            err("solver.mu_strategy", f"must be adaptive or monotone, got {self.mu_strategy!r}")
        for k in ("max_iter", "threads"):
            if getattr(self, k) < 1:
                err(f"solver.{k}", f"must be at least 1, got {getattr(self, k)}")
        for k in ("tol", "constr_viol_tol", "max_seconds", "warm_mu_init", "mu_init"):
            if not getattr(self, k) > 0:
                err(f"solver.{k}", f"must be positive, got {getattr(self, k)}")
        if self.lbfgs_iterations < 0:
            err("solver.lbfgs_iterations", f"must be >= 0, got {self.lbfgs_iterations}")
        from ..sim.model import SimOptions

        known = {f.name for f in dataclasses.fields(SimOptions)} - {"contact", "gravity"}
        for i, st in enumerate(self.homotopy):
            if not isinstance(st, dict):
                err(f"solver.homotopy[{i}]", f"must be a mapping of simulator options, got {st!r}")
            for k, v in st.items():
                if k not in known:
                    err(f"solver.homotopy[{i}].{k}", f"is not a simulator option; known: {', '.join(sorted(known))}")
                if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
                    err(f"solver.homotopy[{i}].{k}", f"must be a positive number, got {v!r}")


@dataclass(frozen=True)
class WarmStart:
    """the initial guess"""

    source: str = "standing"
    """clip: a retargeted motion clip (falls back to standing, with a note, when retargeting is
    not available); standing: the character's standing pose moving at the average velocity;
    steps: that pose with the feet stepping (planted flat for their stance, swung to the next
    footprint in the swing window, the leg hinges by inverse kinematics; ``limits.swing_window``
    with a contact-timing template)"""
    clip: str | None = None
    """the clip (BVH, DeepMimic motion, or a reference .npz), relative to the problem file"""
    start: str = "left_touchdown"
    """where in the clip the half cycle starts: left_touchdown | right_touchdown | a phase in
    [0, 1) of the clip's cycle"""
    reverse: bool | None = None
    """play the clip backwards in time: a forward walk becomes a backward one that still faces
    forward (its touchdowns are the forward walk's lift-offs); null: when the problem's velocity
    points backwards (vx < 0)"""

    def check(self, err):
        if self.source not in WARM_STARTS:
            err("warm_start.source", f"must be one of {', '.join(WARM_STARTS)}, got {self.source!r}")
        if self.source == "clip" and not self.clip:
            err("warm_start.clip", "is needed with source: clip")
        if self.start not in ("left_touchdown", "right_touchdown"):
            try:
                x = float(self.start)
            except ValueError:
                x = -1.0
            if not 0.0 <= x < 1.0:
                err("warm_start.start", f"must be left_touchdown, right_touchdown or a phase in [0, 1), "
                                        f"got {self.start!r}")


@dataclass(frozen=True)
class Limits:
    """bounds of the problem (joint limits come from the character)"""

    torque: float = 400.0
    """|hinge torque| bound [N m]; never above the drive's maximum force times max_strength"""
    max_strength: float = 1.0
    """drive strength in (0, 1] the torques may use (the drive force limit is strength x the
    character's max_force)"""
    joint_margin_deg: float = 0.5
    """hinge angles stay this far inside the character's limits [deg] (where the soft limits'
    torque is negligible)"""
    clearance: float = 0.01
    """height that contact points other than the soles keep above the ground [m] (at least the
    contact cut-off, where the simulator's force is exactly zero)"""
    root_height: tuple[float, float] = (0.6, 1.2)
    """root (hips) height bounds [m]"""
    root_tilt_deg: float = 35.0
    """|yaw|, |pitch|, |roll| of the root bound [deg]"""
    hinge_speed: float = 25.0
    """|hinge rate| bound [rad/s]"""
    swing_clearance: float = 0.0
    """height [m] that every sole point of the swing foot keeps above the ground during
    ``swing_window`` (0: off). The swing foot is the one that does not lead the half cycle
    (``warm_start.start``: the right foot for left_touchdown or a phase, the left one for
    right_touchdown; with ``symmetry: none`` the feet change roles in the cycle's second half).
    A contact-timing constraint for guesses that carry no gait (a standing start): without it,
    IPOPT finds shuffles and short taps as well as steps"""
    swing_window: tuple[float, float] = (0.15, 0.6)
    """the part [tau0, tau1] of the half cycle (0..1) where ``swing_clearance`` holds"""
    stance_height: float | None = None
    """height [m] that no sole point of the leading foot rises above during ``stance_window``
    (null: off): the leading foot stays flat on the ground while the other one swings"""
    stance_window: tuple[float, float] = (0.0, 0.8)
    """the part [tau0, tau1] of the half cycle (0..1) where ``stance_height`` holds"""
    foot_gap: float | None = None
    """smallest sideways gap [m] between the feet (null: off): every sole point of the left foot
    stays this far to the left (+y) of every sole point of the right one, all along the cycle, so
    the feet neither cross nor overlap (the simulator has no contact between the character's
    own bodies). For sidesteps: without it the closing foot crosses over the other one"""

    def check(self, err):
        if not self.torque > 0:
            err("limits.torque", f"must be positive, got {self.torque}")
        if not 0 < self.max_strength <= 1:
            err("limits.max_strength", f"must be in (0, 1], got {self.max_strength}")
        if not self.clearance >= 0:
            err("limits.clearance", f"must be >= 0, got {self.clearance}")
        lo, hi = self.root_height
        if not lo < hi:
            err("limits.root_height", f"must be [low, high] with low < high, got {list(self.root_height)}")
        if not (math.isfinite(self.swing_clearance) and self.swing_clearance >= 0):
            err("limits.swing_clearance", f"must be a number >= 0, got {self.swing_clearance}")
        if self.stance_height is not None and not math.isfinite(self.stance_height):
            err("limits.stance_height", f"must be a number or null, got {self.stance_height}")
        if self.foot_gap is not None and not (math.isfinite(self.foot_gap) and -0.5 < self.foot_gap < 0.5):
            err("limits.foot_gap", f"must be a number of metres in (-0.5, 0.5) or null, got {self.foot_gap}")
        for k in ("swing_window", "stance_window"):
            w = getattr(self, k)
            if not 0 <= w[0] < w[1] <= 1:
                err(f"limits.{k}", f"must be [tau0, tau1] with 0 <= tau0 < tau1 <= 1, got {list(w)}")


@dataclass(frozen=True)
class Cost:
    """weights of the cost terms (0 switches a term off)"""

    effort: float = 1.0
    """integral of sum (u / torque_scale)^2 dt per metre travelled"""
    torque_scale: float = 100.0
    """[N m] torque that counts as 1 in the effort and smoothness terms"""
    smoothness: float = 0.01
    """mean of sum (du/dt / (torque_scale / 1 s))^2 over the half cycle"""
    force_smoothness: float = 0.0
    """mean of sum (df/dt / (weight / 0.1 s))^2 of the contact forces (contact_forces:
    variables): ground reaction forces that vary smoothly, which the mesh resolves, rather than
    impulses at single collocation points that the simulator cannot reproduce"""
    tracking: float = 0.0
    """mean squared deviation of hinge angles, root height, pitch and roll [rad^2, m^2] from
    the warm start clip at the same phase"""
    foot_switch: float = 0.0
    """the thesis' foot-switch prior, clamp(t/4 - 0.3, 0, 1) averaged over the half cycle
    (t: time since the leading foot changed; zero for foot switches within 1.2 s)"""
    energy: float = 0.0
    """the thesis' energy prior, clamp(P/3000 - 0.05, 0, 1) averaged, P = sum |u qd| [W]"""
    period: float = 0.0
    """(T / T_clip - 1)^2: pulls the foot-switch period to the clip's"""

    def check(self, err):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                err(f"cost.{f.name}", f"must be a number >= 0, got {v}")
        if not self.torque_scale > 0:
            err("cost.torque_scale", f"must be positive, got {self.torque_scale}")


@dataclass(frozen=True)
class Replay:
    """how the optimised gait is re-simulated in Warp"""

    cycles: int = 1
    """full gait cycles (two half cycles each)"""
    control: str = "drive"
    """drive: drive targets per substep that reproduce the optimised torques on the optimised
    trajectory (target = q + (tau + kd qd) / kp at full strength); torque: the torques as
    Control.tau with the drives off"""
    substeps: int = 8
    """substeps per physics step (75 Hz)"""

    def check(self, err):
        if self.control not in ("drive", "torque"):
            err("replay.control", f"must be drive or torque, got {self.control!r}")
        if self.cycles < 1:
            err("replay.cycles", f"must be at least 1, got {self.cycles}")


@dataclass(frozen=True)
class GaitProblem:
    """A periodic walking problem: a half gait cycle, mirrored (module docstring)."""

    method: str = "collocation"
    """collocation (this schema); shooting and multiple_shooting problems through the Warp
    simulator have their own (:mod:`diffwalk.trajopt.shooting.problem`)"""
    character: str = "walker"
    """built-in character name or character file"""
    speed: float | None = None
    """average forward speed [m/s] (0: standing still, periodic in place): short for
    ``velocity: [speed, 0]``; give speed or velocity (neither: 1.2 m/s forward)"""
    velocity: tuple[float, float] | None = None
    """average velocity [vx, vy] [m/s] in the character's heading frame (x forward, y left): the
    cycle moves the root by velocity x period while its mean heading stays the x axis
    ([-0.6, 0]: backwards; [0, 0.4]: sidesteps to the left, which need ``symmetry: none``)"""
    symmetry: str | None = None
    """mirror: one half cycle (a step) is optimised, the other half is its left/right mirror
    image (forward and backward walks); none: the full cycle, both steps as variables, periodic
    with the cycle's displacement (twice the variables; the only choice with a sideways
    velocity); null: mirror unless the velocity has a sideways part"""
    half_period: typing.Any = (0.5, 0.8)
    """duration of the half cycle (the foot-switch period) [s]: a number (fixed), [low, high]
    (free within), or 'clip' (the warm start clip's)"""
    mesh: Mesh = field(default_factory=Mesh)
    solver: Solver = field(default_factory=Solver)
    warm_start: WarmStart = field(default_factory=WarmStart)
    limits: Limits = field(default_factory=Limits)
    cost: Cost = field(default_factory=Cost)
    replay: Replay = field(default_factory=Replay)
    source: str = ""
    """the file it was read from (set by load_problem)"""
    base_dir: str = "."
    """directory that relative paths are taken from (set by load_problem)"""

    def check(self, err):
        if self.method != "collocation":
            err("method", f"must be collocation for a gait problem, got {self.method!r}")
        if self.speed is not None and self.velocity is not None:
            err("speed", f"and velocity both given ({self.speed} and {list(self.velocity)}): give one "
                         f"(speed: v is velocity: [v, 0])")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed >= 0):
            err("speed", f"must be a number >= 0, got {self.speed} (velocity: [vx, vy] for other directions)")
        if self.velocity is not None:
            v = self.velocity
            if len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                      for x in v):
                err("velocity", f"must be [vx, vy] (two numbers [m/s]), got {v!r}")
            if math.hypot(*v) > 10.0:
                err("velocity", f"must be a walking velocity (at most 10 m/s), got {list(v)}")
        if self.symmetry is not None and self.symmetry not in SYMMETRIES:
            err("symmetry", f"must be one of {', '.join(SYMMETRIES)} or null, got {self.symmetry!r}")
        vx, vy = self.travel_velocity()
        if self.symmetry == "mirror" and vy != 0:
            err("symmetry", f"mirror cannot make a walk with a sideways velocity (velocity [{vx:g}, {vy:g}]): the "
                            f"mirror image of a step to one side is a step to the other, so the mirrored cycle "
                            f"goes nowhere sideways; use symmetry: none (the full cycle)")
        hp = self.half_period
        if isinstance(hp, str):
            if hp != "clip":
                err("half_period", f"must be a number, [low, high] or 'clip', got {hp!r}")
        elif isinstance(hp, (list, tuple)):
            if len(hp) != 2 or not all(isinstance(x, (int, float)) for x in hp) or not 0 < hp[0] < hp[1]:
                err("half_period", f"must be [low, high] with 0 < low < high, got {list(hp)}")
        elif not (isinstance(hp, (int, float)) and hp > 0):
            err("half_period", f"must be a positive number, [low, high] or 'clip', got {hp!r}")
        if hp == "clip" and self.warm_start.source != "clip":
            err("half_period", "'clip' needs warm_start.source: clip")
        for sub in (self.mesh, self.solver, self.warm_start, self.limits, self.cost, self.replay):
            sub.check(err)
        if (self.cost.tracking or self.cost.period) and not self.warm_start.clip:
            err("cost", "tracking and period need a clip (warm_start.clip)")

    def travel_velocity(self) -> tuple[float, float]:
        """(vx, vy) [m/s] in the heading frame: ``velocity``, else ``(speed, 0)``, else (1.2, 0)"""
        if self.velocity is not None:
            return float(self.velocity[0]), float(self.velocity[1])
        return (DEFAULT_SPEED if self.speed is None else float(self.speed)), 0.0

    def travel_speed(self) -> float:
        """|velocity| [m/s]"""
        return math.hypot(*self.travel_velocity())

    def mirrored(self) -> bool:
        """whether the problem is a half cycle and its mirror image (``symmetry``; null: mirror
        unless the velocity has a sideways part)"""
        if self.symmetry is None:
            return self.travel_velocity()[1] == 0
        return self.symmetry == "mirror"

    def clip_reversed(self) -> bool:
        """whether the warm start clip is played backwards in time (``warm_start.reverse``;
        null: when the velocity points backwards)"""
        if self.warm_start.reverse is None:
            return self.travel_velocity()[0] < 0
        return bool(self.warm_start.reverse)

    def clip_path(self) -> Path | None:
        if not self.warm_start.clip:
            return None
        p = Path(self.warm_start.clip)
        return p if p.is_absolute() else Path(self.base_dir) / p

    def replace(self, **changes) -> "GaitProblem":
        """a copy with fields replaced; nested ones by 'mesh.intervals'-style keys"""
        return replace_nested(self, changes)


def replace_nested(obj, changes: dict):
    """a copy of the frozen dataclass ``obj`` with fields replaced; nested ones by
    'section.key'-style keys (both problem schemas)"""
    top, nested = {}, {}
    for k, v in changes.items():
        if "." in k:
            a, b = k.split(".", 1)
            nested.setdefault(a, {})[b] = v
        else:
            top[k] = v
    for a, kv in nested.items():
        top[a] = dataclasses.replace(getattr(obj, a), **kv)
    return dataclasses.replace(obj, **top)


# ------------------------------------------------------------------------------------ loading


def _type_ok(value, tp) -> bool:
    if tp is typing.Any:
        return True
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if tp is bool:
        return isinstance(value, bool)
    if tp is dict:
        return isinstance(value, dict) and all(isinstance(k, str) for k in value)
    if tp is tuple:
        return isinstance(value, (list, tuple))
    if origin is tuple:
        args = typing.get_args(tp)
        return isinstance(value, (list, tuple)) and len(value) == len(args) and all(
            _type_ok(v, a) for v, a in zip(value, args))
    return isinstance(value, tp)


def _from_dict(cls, data, where: str, path: str):
    if not isinstance(data, dict):
        raise ProblemError(f"{where}: {path or 'the file'} must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    internal = ("source", "base_dir") if not path else ()
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in internal}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = f"{path}.{unknown[0]}" if path else unknown[0]
        raise ProblemError(f"{where}: unknown key {key!r}; known keys{' of ' + path if path else ''}: "
                           f"{', '.join(sorted(fields))}")
    kw = {}
    for name, value in data.items():
        tp = hints[name]
        key = f"{path}.{name}" if path else name
        if dataclasses.is_dataclass(tp):
            kw[name] = _from_dict(tp, value if value is not None else {}, where, key)
            continue
        if isinstance(value, str) and tp in (float, typing.Optional[float]):
            try:  # YAML reads 1e-6 as a string
                value = float(value)
            except ValueError:
                pass
        if not _type_ok(value, tp):
            raise ProblemError(f"{where}: {key} must be {_type_name(tp)}, got {_brief(value)}")
        if not _finite_numbers(value):
            raise ProblemError(f"{where}: {key} has a number that is not finite or too large: {_brief(value)}")
        if tp is tuple:
            value = tuple(value)
        elif typing.get_origin(tp) is tuple:
            value = tuple(float(v) for v in value)
        if tp is float:
            value = float(value)
        kw[name] = value
    return cls(**kw)


def _brief(value) -> str:
    from ..textfiles import brief

    return brief(value)


def _finite_numbers(value, depth: int = 0) -> bool:
    """every number in ``value`` (nested lists and mappings) converts to a finite float"""
    if depth > 64:
        return False
    if isinstance(value, bool):
        return True
    if isinstance(value, (int, float)):
        try:
            return math.isfinite(float(value))
        except OverflowError:
            return False
    if isinstance(value, (list, tuple)):
        return all(_finite_numbers(v, depth + 1) for v in value)
    if isinstance(value, dict):
        return all(_finite_numbers(v, depth + 1) for v in value.values())
    return True


def _type_name(tp) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if typing.get_origin(tp) is tuple:
        return f"a list of {len(typing.get_args(tp))} numbers"
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp) if a is not type(None)) + " or null"
    return getattr(tp, "__name__", str(tp))


def problem_from_dict(data: dict, where: str = "<problem>", base_dir: str | os.PathLike = ".") -> GaitProblem:
    """a GaitProblem from a parsed mapping; ProblemError names ``where`` and the key"""
    prob = _from_dict(GaitProblem, data, where, "")
    prob = dataclasses.replace(prob, source=str(where), base_dir=str(base_dir))
    hp = prob.half_period
    if isinstance(hp, list):
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in hp):
            raise ProblemError(f"{where}: half_period must be a number, [low, high] or 'clip', got {_brief(hp)}")
        prob = dataclasses.replace(prob, half_period=tuple(float(x) for x in hp))
    if isinstance(prob.velocity, list):
        prob = dataclasses.replace(prob, velocity=tuple(float(x) for x in prob.velocity))

    def err(key, msg):
        raise ProblemError(f"{where}: {key} {msg}")

    prob.check(err)
    return prob


METHODS_ALL = ("collocation", "shooting", "multiple_shooting")


def load_problem(path: str | os.PathLike):
    """read and check a trajectory-optimization problem file: its ``method`` picks the schema
    (collocation, the default: :class:`GaitProblem`; shooting | multiple_shooting:
    :class:`diffwalk.trajopt.shooting.problem.ShootingProblem`)"""
    from ..problems import kind_of, read_data

    path = Path(path)
    data = read_data(path, ProblemError)
    if kind_of(data) == "learn":
        raise ProblemError(f"{path}: a learning problem (task: {data['task']!r}): run it with `diffwalk train {path}`")
    method = data.get("method", "collocation") if isinstance(data, dict) else "collocation"
    if method not in METHODS_ALL:
        raise ProblemError(f"{path}: method must be one of {', '.join(METHODS_ALL)}, got {method!r}")
    if method != "collocation":
        from .shooting.problem import shooting_problem_from_dict

        return shooting_problem_from_dict(data, str(path), path.parent)
    return problem_from_dict(data, str(path), path.parent)
