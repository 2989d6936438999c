"""Learning problems: the files ``diffwalk train`` reads (``problems/*.yaml`` with a ``task:``).

One family with the trajectory-optimisation problems (``diffwalk.problems.load`` reads both):
a file with ``task: steer`` poses a steering problem (:class:`SteerProblem`), one with ``task:
imitate`` an imitation problem (the keys of ``diffwalk imitate``'s configuration,
:class:`diffwalk.learn.config.ImitateConfig`, beside ``task``). Every key of every section is
a field of a frozen dataclass below (or of the imitation configuration's sections, which a
steering problem shares: env, loss, policy, gradient, ppo, randomize); an unknown key or a bad
value is one line naming the file and the key path, and the CLI exits with status 2.

A steering problem, in short (``problems/steer_all.yaml`` has every section)::

    task: steer
    character: walker
    commands:                       # the command distribution of training
      modes: {forward: 0.4, backward: 0.15, left: 0.15, right: 0.15, stand: 0.15}
      speed: {forward: [0.5, 2.0], backward: [0.3, 0.8], left: [0.2, 0.5], right: [0.2, 0.5]}
      switch_seconds: [2, 6]
    style:                          # the gaits the commanded reference blends
      gaits: [{clip: ../mocap/walk.bvh, reverse: backward}]
      weight: 1.0
    rewards: {walker_velocity: 0.5} # registered rewards (diffwalk.rewards), weights
    gradient: {max_env_steps: 3000000}
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..learn.config import (EnvConfig, GradientConfig, LossConfig, PolicyConfig, PPOConfig, RandomizeConfig,
                            _positive)
from ..rewards.config import ConfigBase, ConfigError
from .commands import MODES


def _range(owner: str, name: str, v, lo: float = 0.0, allow_equal: bool = True) -> None:
    if not (isinstance(v, tuple) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise ConfigError(f"{owner}.{name}: expected [low, high], got {v!r}")
    if v[0] < lo or v[1] < v[0] or (not allow_equal and v[1] == v[0]):
        raise ConfigError(f"{owner}.{name}: expected {lo:g} <= low <= high, got {list(v)!r}")


@dataclass(frozen=True)
class CommandConfig(ConfigBase):
    """The command distribution of training (``diffwalk.tasks.commands``)."""

    modes: Mapping[str, float] = field(default_factory=lambda: {"forward": 1.0})
    """probability of each mode: stand, forward, backward, left, right (sidesteps), look (walk
    to the target facing a separate direction); normalised"""
    speed: Mapping[str, tuple] = field(default_factory=lambda: {"forward": (0.5, 2.0), "backward": (0.3, 0.8),
                                                                "left": (0.2, 0.5), "right": (0.2, 0.5),
                                                                "look": (0.5, 1.2)})
    """[low, high] speed [m/s] per mode (a mode not listed takes forward's range)"""
    look_deg: tuple[float, float] = (90.0, 90.0)
    """look mode: the facing's offset from the direction of travel is uniform in +-look_deg[1]
    (with ``curriculum_steps``: the bound grows from look_deg[0], the thesis' 5 -> 90 degrees)"""
    curriculum_steps: int = 0
    """environment steps over which the look bound grows (0: no curriculum)"""
    target_distance_m: tuple[float, float] = (3.0, 10.0)
    """a new walk target lies this far from the path, in a random direction"""
    reach_m: float = 0.5
    """a target closer than this to the path is reached and moves (the thesis' respawn)"""
    switch_seconds: tuple[float, float] = (3.0, 8.0)
    """a world's command changes after a uniform time in this range (training)"""

    def __post_init__(self):
        n = type(self).__name__
        if not isinstance(self.modes, Mapping) or not self.modes:
            raise ConfigError(f"{n}.modes: expected a mapping of mode -> probability, got {self.modes!r}")
        for k, v in self.modes.items():
            if k not in MODES:
                raise ConfigError(f"{n}.modes: unknown mode {k!r}; modes are: {', '.join(MODES)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{n}.modes.{k}: expected a probability >= 0, got {v!r}")
        if sum(self.modes.values()) <= 0:
            raise ConfigError(f"{n}.modes: the probabilities sum to 0")
        if not isinstance(self.speed, Mapping):
            raise ConfigError(f"{n}.speed: expected a mapping of mode -> [low, high], got {self.speed!r}")
        sp = {}
        for k, v in self.speed.items():
            if k not in MODES or k == "stand":
                raise ConfigError(f"{n}.speed: unknown moving mode {k!r}; modes are: "
                                  f"{', '.join(m for m in MODES if m != 'stand')}")
            v = tuple(v) if isinstance(v, list) else v
            _range(n, f"speed.{k}", v, lo=0.0)
            if v[1] > 10:
                raise ConfigError(f"{n}.speed.{k}: at most 10 m/s, got {list(v)!r}")
            sp[k] = v
        if "forward" not in sp:
            raise ConfigError(f"{n}.speed: needs forward's range (the default of modes not listed)")
        object.__setattr__(self, "speed", sp)
        object.__setattr__(self, "modes", {k: float(v) for k, v in self.modes.items()})
        _range(n, "look_deg", self.look_deg)
        if self.look_deg[1] > 180:
            raise ConfigError(f"{n}.look_deg: at most 180, got {list(self.look_deg)!r}")
        _positive(n, "curriculum_steps", self.curriculum_steps, integer=True, allow_zero=True)
        _range(n, "target_distance_m", self.target_distance_m, lo=1e-3)
        _positive(n, "reach_m", self.reach_m)
        _range(n, "switch_seconds", self.switch_seconds, lo=1e-3)
        if self.reach_m >= self.target_distance_m[0]:
            raise ConfigError(f"{n}.reach_m: must be below target_distance_m's low end")


@dataclass(frozen=True)
class GaitSource(ConfigBase):
    """One gait of the library: a clip (BVH, DeepMimic motion or a saved reference ``.npz``,
    e.g. ``diffwalk trajopt``'s), cut to its best cycle; ``reverse`` also adds the cycle played
    backwards under that name"""

    clip: str = ""
    name: str = ""
    """the gait's name (default: its direction of travel: forward, backward, left, right)"""
    reverse: str = ""
    """also add the reversed cycle under this name ('' : no)"""

    def __post_init__(self):
        n = type(self).__name__
        if not isinstance(self.clip, str) or not self.clip:
            raise ConfigError(f"{n}.clip: expected the path of a clip")


@dataclass(frozen=True)
class StyleConfig(ConfigBase):
    """The commanded reference (``diffwalk.tasks.reference``) and how much it is imitated."""

    gaits: tuple[GaitSource, ...] = ()
    """the gait library; empty: no style (the rewards alone; the reference stands)"""
    standing: bool = True
    """add a standing pose to the library (the first gait's mean upper body, legs straight)"""
    weight: float = 1.0
    """factor of the imitation loss (gradient) and of DeepMimic's reward (PPO) towards the
    commanded reference (0: no style term)"""
    accel_m_s2: float = 2.0
    """the reference's acceleration limit [m/s^2]"""
    turn_rate_deg_s: float = 120.0
    """the reference's turning rate limit [deg/s]"""
    blend_seconds: float = 0.4
    """time constant of the blend between gaits after a change of command [s]"""
    cadence: tuple[float, float] = (0.6, 1.5)
    """a gait's cadence is scaled by speed / its speed, clamped to this range"""
    max_angle_deg: float = 60.0
    """a direction of travel farther than this from every gait of the library takes the standing pose"""
    speed_blend: str = "blend"
    """between the gaits of one direction: ``blend`` the two either side of the commanded speed
    (weighted by it), ``nearest`` only the one nearest in speed, its cadence scaled (two gaits
    blended at one phase slide their stance feet where their strides differ)"""
    follow_seconds: float = 0.0
    """the reference's path is pulled towards the character's root with this time constant [s]
    after every decision, so that a character that lags or strays is asked to walk on from where
    it is rather than to catch up (0: the path runs free and the offset grows until the
    replay's ``env.reset_root_offset_m``)"""

    @classmethod
    def from_dict(cls, data=None, *, where: str = ""):
        data = dict(data or {})
        where = where or cls.__name__
        g = data.get("gaits", ())
        if not isinstance(g, (list, tuple)):
            raise ConfigError(f"{where}.gaits: expected a list of {{clip: PATH}}, got {g!r}")
        gaits = tuple(GaitSource.from_dict(x, where=f"{where}.gaits[{i}]") for i, x in enumerate(g))
        data.pop("gaits", None)
        return dataclasses.replace(super().from_dict(data, where=where), gaits=gaits)

    def __post_init__(self):
        n = type(self).__name__
        _positive(n, "weight", self.weight, allow_zero=True)
        _positive(n, "follow_seconds", self.follow_seconds, allow_zero=True)
        if self.speed_blend not in ("blend", "nearest"):
            raise ConfigError(f"{n}.speed_blend: expected 'blend' or 'nearest', got {self.speed_blend!r}")
        for k in ("accel_m_s2", "turn_rate_deg_s", "blend_seconds", "max_angle_deg"):
            _positive(n, k, getattr(self, k))
        _range(n, "cadence", self.cadence, lo=1e-3)


@dataclass(frozen=True)
class SteerEvalConfig(ConfigBase):
    """Validation during training and the test after it: random command schedules."""

    test_schedules: int = 32
    """random schedules of the test (seeds 1000, 1001, ...; never trained on)"""
    test_seconds: float = 20.0
    validation_schedules: int = 8
    """random schedules of the validations (their own seeds), on which the kept policy is chosen"""
    validation_seconds: float = 10.0
    eval_every: int = 20
    """iterations between validations"""
    segment_seconds: tuple[float, float] = (3.0, 6.0)
    """length of a schedule's segments"""
    settle_seconds: float = 1.5
    """errors of a segment are measured after this much time into it (the switch itself is
    judged by falls)"""
    fall_window_seconds: float = 2.0
    """a fall this soon after a switch is a fall at the switch"""
    stand_seconds: float = 10.0
    """the standing-drift test: this long standing still"""
    preview_frames: int = 6

    def __post_init__(self):
        n = type(self).__name__
        for k in ("test_schedules", "validation_schedules", "eval_every", "preview_frames"):
            _positive(n, k, getattr(self, k), integer=True)
        for k in ("test_seconds", "validation_seconds", "fall_window_seconds", "stand_seconds"):
            _positive(n, k, getattr(self, k))
        _positive(n, "settle_seconds", self.settle_seconds, allow_zero=True)
        _range(n, "segment_seconds", self.segment_seconds, lo=0.5)


IMITATION_ONLY_ENV_KEYS = ("episode", "hold_seconds", "cycle_tolerance_m", "cycle_min_repeats", "contacts_from_clip", "contacts_from_clip_m")
"""``env`` keys of how a clip is played, which a steering problem refuses (it has no clip)"""


@dataclass(frozen=True)
class SteerProblem(ConfigBase):
    """A steering problem (see the module docstring)."""

    task: str = "steer"
    character: str = "walker"
    strength: str = "auto"
    """drive preset: human, thesis, file or auto (as ``diffwalk imitate --strength``)"""
    method: str = "gradient"
    """gradient | ppo | both"""
    seed: int = 0
    threads: int = 1
    commands: CommandConfig = field(default_factory=CommandConfig)
    style: StyleConfig = field(default_factory=StyleConfig)
    rewards: Mapping[str, Any] = field(default_factory=dict)
    """registered rewards (``diffwalk.rewards.REWARDS``) by name: a weight or {weight, keys of
    the reward's configuration}; the gradient method minimises minus their weighted sum, PPO
    maximises it (plus the style term)"""
    env: EnvConfig = field(default_factory=EnvConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    gradient: GradientConfig = field(default_factory=GradientConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    randomize: RandomizeConfig = field(default_factory=RandomizeConfig)
    evaluation: SteerEvalConfig = field(default_factory=SteerEvalConfig)
    source: str = ""
    """the file this came from (set by the loader; relative paths inside it are relative to it)"""

    def __post_init__(self):
        n = type(self).__name__
        if self.task != "steer":
            raise ConfigError(f"{n}.task: expected steer, got {self.task!r}")
        if self.method not in ("gradient", "ppo", "both"):
            raise ConfigError(f"{n}.method: expected gradient, ppo or both, got {self.method!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError(f"{n}.seed: expected an integer, got {self.seed!r}")
        _positive(n, "threads", self.threads, integer=True)
        if not isinstance(self.rewards, Mapping):
            raise ConfigError(f"{n}.rewards: expected a mapping of reward names, got {self.rewards!r}")
        if self.rewards:
            from ..rewards import RewardConfig

            try:
                RewardConfig.from_dict(self.rewards, where=f"{n}.rewards")
            except KeyError as e:
                raise ConfigError(f"{n}.rewards: {e.args[0]}") from None
        if not self.style.gaits and not self.rewards:
            raise ConfigError(f"{n}: neither style.gaits nor rewards: nothing to learn")
        base = EnvConfig()
        for key in IMITATION_ONLY_ENV_KEYS:  # how a clip is played: a steering problem has no clip
            if getattr(self.env, key) != getattr(base, key):
                raise ConfigError(f"{n}.env.{key}: applies to imitating a clip, not to a steering problem")

    def reward_config(self):
        if not self.rewards:
            return None
        from ..rewards import RewardConfig

        return RewardConfig.from_dict(self.rewards)

    def to_dict(self) -> dict[str, Any]:
        def conv(x):
            if isinstance(x, tuple):
                return [conv(v) for v in x]
            if isinstance(x, Mapping):
                return {k: conv(v) for k, v in x.items()}
            return x

        return conv(dataclasses.asdict(self))

    def override(self, changes: Mapping[str, Any]) -> "SteerProblem":
        """a copy with dotted-key changes (``{"gradient.lr": 3e-4}``), checked like from_dict"""
        d = self.to_dict()
        for key, value in changes.items():
            parts = key.split(".")
            cur = d
            for p in parts[:-1]:
                if p not in cur or not isinstance(cur[p], dict):
                    raise ConfigError(f"SteerProblem: unknown section {key!r}")
                cur = cur[p]
            if parts[-1] not in cur and parts[0] not in ("rewards",):
                raise ConfigError(f"SteerProblem: unknown key {key!r}; known keys there: {', '.join(cur)}")
            cur[parts[-1]] = value
        return SteerProblem.from_dict(d, where=self.source or "SteerProblem")

    def path(self, p: str) -> Path:
        """a path of the file, relative to the file"""
        q = Path(p)
        if q.is_absolute() or not self.source:
            return q
        return Path(self.source).parent / q


def quick_problem(p: SteerProblem) -> SteerProblem:
    """``--quick``: a small run that writes every output within a few minutes"""
    return p.override({
        "gradient.worlds": 8, "gradient.horizon": 6, "gradient.max_env_steps": 2_400,
        "gradient.lr_decay_steps": 2_400, "gradient.max_minutes": 2.0, "gradient.checkpoint_every": 20,
        "ppo.worlds": 8, "ppo.n_steps": 16, "ppo.batch_size": 64, "ppo.n_epochs": 2, "ppo.max_env_steps": 1_024,
        "ppo.max_minutes": 1.0, "ppo.eval_every_steps": 512,
        "evaluation.test_schedules": 4, "evaluation.test_seconds": 8.0, "evaluation.validation_schedules": 2,
        "evaluation.validation_seconds": 4.0, "evaluation.eval_every": 20, "evaluation.stand_seconds": 4.0,
    })
