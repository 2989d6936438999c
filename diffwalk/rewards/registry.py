"""The string-keyed reward registry and the composition of named, weighted terms.

Every registered reward is ``fn(inputs: RewardInputs, cfg) -> (reward (B,), terms)`` with
``cfg`` an instance of its config dataclass.  :class:`RewardConfig` sums several of them
with weights, e.g. the thesis' Y Bot with gait priors::

    RewardConfig.from_dict({
        "walker_demo": 1.0,
        "gait_prior": {"weight": 1.0, "arm_swing": False},
    })
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from torch import Tensor

from . import deepmimic, gait, walker
from .config import (
    ArmSwingConfig,
    ConfigBase,
    ConfigError,
    DeepMimicConfig,
    DiffMimicPoseConfig,
    EnergyConfig,
    FootSwitchConfig,
    GaitPriorConfig,
    HeadTiltConfig,
    LookConfig,
    ThesisPoseConfig,
    VelocityConfig,
    WalkerDemoConfig,
)
from .state import RewardInputs


@dataclass(frozen=True)
class RewardSpec:
    """One registered reward."""

    name: str
    fn: Callable[[RewardInputs, Any], tuple[Tensor, dict[str, Tensor]]]
    config_cls: type
    doc: str

    def __call__(self, inputs: RewardInputs, cfg=None):
        """Evaluate with ``cfg`` (an instance, a mapping, or None for the defaults)."""
        return self.fn(inputs, self.make_config(cfg))

    def make_config(self, cfg=None):
        if isinstance(cfg, self.config_cls):
            return cfg
        if cfg is None or isinstance(cfg, Mapping):
            return self.config_cls.from_dict(cfg or {}, where=f"reward {self.name!r}")
        raise ConfigError(f"reward {self.name!r}: expected a {self.config_cls.__name__} or a mapping, got {type(cfg).__name__}")


def _spec(name, fn, cls, doc) -> tuple[str, RewardSpec]:
    return name, RewardSpec(name, fn, cls, doc)


REWARDS: dict[str, RewardSpec] = dict((
    _spec("deepmimic", deepmimic.deepmimic_from_inputs, DeepMimicConfig,
          "DeepMimic imitation: pose, joint velocity, end effectors, root, COM velocity"),
    _spec("diffmimic_pose", deepmimic.diffmimic_pose_from_inputs, DiffMimicPoseConfig,
          "minus DiffMimic's pose error [m] (mean root-relative body position distance)"),
    _spec("walker_velocity", walker.walker_velocity_from_inputs, VelocityConfig,
          "velocity matching r_v with the 0.1 m/s tolerance floor"),
    _spec("look_direction", walker.look_from_inputs, LookConfig,
          "look direction r_look with the head forward flattened, not renormalised"),
    _spec("head_tilt", walker.head_tilt_from_inputs, HeadTiltConfig,
          "head-tilt penalty -scale * (vertical part of the head forward)^2"),
    _spec("walker_demo", walker.walker_demo_from_inputs, WalkerDemoConfig,
          "the Walker demo's per-step reward r_v * r_look (+ optional head tilt)"),
    _spec("thesis_pose", walker.thesis_pose_from_inputs, ThesisPoseConfig,
          "the thesis' pose reward (B.7): -mean angle / 180, for comparison"),
    _spec("foot_switch", gait.foot_switch_from_inputs, FootSwitchConfig,
          "foot switching prior: 0 up to 1.2 s, -1 at 5.2 s since the leading foot changed"),
    _spec("energy", gait.energy_from_inputs, EnergyConfig,
          "energy prior: 0 below 150 W, -1 at 3150 W of summed joint power"),
    _spec("arm_swing", gait.arm_swing_from_inputs, ArmSwingConfig,
          "arm swing prior: the hand opposite the leading foot ahead"),
    _spec("gait_prior", gait.gait_prior_from_inputs, GaitPriorConfig,
          "min(r_fs, r_e, r_arm) over the enabled gait priors"),
))


def reward_names() -> tuple[str, ...]:
    return tuple(REWARDS)


def get_reward(name: str) -> RewardSpec:
    """The registered reward ``name``; an unknown name raises ``KeyError`` listing the known."""
    try:
        return REWARDS[name]
    except (KeyError, TypeError):
        raise KeyError(f"unknown reward {name!r}; known rewards are: {', '.join(REWARDS)}") from None


@dataclass(frozen=True)
class RewardTerm:
    """One weighted term of a :class:`RewardConfig`."""

    name: str
    weight: float = 1.0
    config: ConfigBase | None = None
    """the reward's config; None: its defaults"""

    def __post_init__(self):
        spec = get_reward(self.name)
        try:
            w = float(self.weight)
        except (TypeError, ValueError):
            raise ConfigError(f"RewardConfig.{self.name}.weight: expected a number, got {self.weight!r}") from None
        if not math.isfinite(w):
            raise ConfigError(f"RewardConfig.{self.name}.weight: must be finite, got {self.weight!r}")
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "config", spec.make_config(self.config))


@dataclass(frozen=True)
class RewardConfig:
    """A weighted sum of named registered rewards."""

    terms: tuple[RewardTerm, ...] = field(default_factory=tuple)

    def __post_init__(self):
        names = [t.name for t in self.terms]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"RewardConfig: term(s) {', '.join(dup)} given twice")
        if not self.terms:
            raise ConfigError(f"RewardConfig: no terms; known rewards are: {', '.join(REWARDS)}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "RewardConfig") -> "RewardConfig":
        """``{name: weight}`` or ``{name: {"weight": w, <keys of the reward's config>}}``.
        An unknown reward name raises ``KeyError`` listing the known rewards; an unknown key
        in a term raises :class:`ConfigError` listing the known keys."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where}: expected a mapping of reward names, got {type(data).__name__}")
        terms = []
        for name, value in data.items():
            spec = get_reward(name)
            if isinstance(value, Mapping):
                known = ("weight",) + spec.config_cls.known_keys()
                unknown = [k for k in value if k not in known]
                if unknown:
                    raise ConfigError(
                        f"{where}.{name}: unknown key(s) {', '.join(map(repr, unknown))}; "
                        f"known keys are: {', '.join(known)}")
                rest = {k: v for k, v in value.items() if k != "weight"}
                terms.append(RewardTerm(name, value.get("weight", 1.0),
                                        spec.config_cls.from_dict(rest, where=f"{where}.{name}")))
            else:
                terms.append(RewardTerm(name, value))
        return cls(tuple(terms))

    def __call__(self, inputs: RewardInputs) -> tuple[Tensor, dict[str, Tensor]]:
        return compute_reward(inputs, self)


def compute_reward(inputs: RewardInputs, cfg: RewardConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """``sum_i weight_i * reward_i``, (B,), and the terms: ``<name>`` (the unweighted
    reward) and ``<name>/<term>`` for each reward's own terms."""
    total: Tensor | None = None
    out: dict[str, Tensor] = {}
    for term in cfg.terms:
        r, t = get_reward(term.name).fn(inputs, term.config)
        total = term.weight * r if total is None else total + term.weight * r
        out[term.name] = r
        for k, v in t.items():
            out[f"{term.name}/{k}"] = v
    assert total is not None
    return total, out


__all__ = ["REWARDS", "RewardConfig", "RewardSpec", "RewardTerm", "compute_reward", "get_reward",
           "reward_names"]
