"""Configuration dataclasses of the rewards.

Every reward takes its weights, scales and breakpoints from one of these frozen dataclasses,
never from constants inside the function (DESIGN.md, example 6).  ``from_dict`` builds one
from a plain mapping (a problem file, a YAML section) and rejects unknown keys with the list
of the known ones, so a typo never passes silently.  Nested configuration sections are
dataclasses too and are built recursively.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Mapping


class ConfigError(ValueError):
    """A reward configuration has an unknown key or a bad value."""


class ConfigBase:
    """Mixin for frozen config dataclasses: strict ``from_dict`` / ``to_dict``."""

    @classmethod
    def known_keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None = None, *, where: str = ""):
        """Build from a mapping; unknown keys raise :class:`ConfigError` listing known keys."""
        where = where or cls.__name__
        if data is None:
            data = {}
        if isinstance(data, cls):
            return data
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
        known = cls.known_keys()
        unknown = [k for k in data if k not in known]
        if unknown:
            raise ConfigError(
                f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; "
                f"known keys are: {', '.join(known)}"
            )
        hints = typing.get_type_hints(cls)
        kwargs = {}
        for k, v in data.items():
            hint = hints.get(k)
            sub = _dataclass_type(hint)
            if sub is not None and not isinstance(v, sub):
                v = sub.from_dict(v, where=f"{where}.{k}")
            else:
                if isinstance(v, list):
                    v = tuple(v)
                _check_type(f"{where}.{k}", hint, v)
                if hint is float:
                    v = float(v)
            kwargs[k] = v
        try:
            return cls(**kwargs)  # type: ignore[call-arg]
        except ConfigError as e:  # a check of the section itself: name it by its place
            msg, name = str(e), cls.__name__
            if where != name and msg.startswith(name):
                raise ConfigError(where + msg[len(name):]) from None
            raise

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[arg-type]

    def replace(self, **changes):
        """A copy with some fields changed; unknown names raise like ``from_dict``."""
        known = self.known_keys()
        unknown = [k for k in changes if k not in known]
        if unknown:
            raise ConfigError(
                f"{type(self).__name__}: unknown key(s) {', '.join(map(repr, unknown))}; "
                f"known keys are: {', '.join(known)}"
            )
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


def _dataclass_type(tp) -> type | None:
    """The ConfigBase dataclass inside an annotation such as ``X`` or ``X | None``."""
    if tp is None:
        return None
    if isinstance(tp, type) and issubclass(tp, ConfigBase):
        return tp
    for a in typing.get_args(tp):
        if isinstance(a, type) and issubclass(a, ConfigBase):
            return a
    return None


def _check_type(where: str, hint, v) -> None:
    """Reject a value of the wrong scalar kind (a string for a number, a number for a flag)."""
    if hint is bool and not isinstance(v, bool):
        raise ConfigError(f"{where}: expected true or false, got {v!r}")
    if hint is float and (isinstance(v, bool) or not isinstance(v, (int, float))):
        raise ConfigError(f"{where}: expected a number, got {v!r}")
    if hint is str and not isinstance(v, str):
        raise ConfigError(f"{where}: expected a string, got {v!r}")


def _finite(owner: str, name: str, value, *, positive=False, nonneg=False) -> None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{owner}.{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{owner}.{name}: must be finite, got {value!r}")
    if positive and v <= 0:
        raise ConfigError(f"{owner}.{name}: must be > 0, got {value!r}")
    if nonneg and v < 0:
        raise ConfigError(f"{owner}.{name}: must be >= 0, got {value!r}")


def _axis(owner: str, name: str, value) -> None:
    if len(tuple(value)) != 3:
        raise ConfigError(f"{owner}.{name}: expected 3 numbers, got {value!r}")
    if sum(float(x) ** 2 for x in value) <= 0:
        raise ConfigError(f"{owner}.{name}: must not be the zero vector")


# --------------------------------------------------------------------------------------
# DeepMimic
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DeepMimicConfig(ConfigBase):
    """DeepMimic's imitation reward (``cSceneImitate::CalcRewardImitate``).

    ``reward = sum_i w_i exp(-err_scale * k_i * err_i)`` over the terms pose, vel, end_eff,
    root and com; the weights are divided by their sum when ``normalize_weights``.

    Defaults: the term weights of DeepMimic's released code (0.5, 0.05, 0.15, 0.2, 0.1, sum
    1) and the scales of the DeepMimic paper (pose 2, vel 0.1, end effector 40) with the
    released code's root 5 and com 10; per-body joint weights 1, not normalised.  That gives
    ``pose = exp(-2 * sum_j theta_j^2)`` exactly as the paper writes it.
    :meth:`released_code` returns the released C++ code's constants instead (pose and vel
    scales ``2/15 * J`` and ``0.1/15 * J`` with joint weights normalised to sum 1, end
    effector scale 10).
    """

    pose_weight: float = 0.5
    vel_weight: float = 0.05
    end_eff_weight: float = 0.15
    root_weight: float = 0.2
    com_weight: float = 0.1
    normalize_weights: bool = True
    """divide the five term weights by their sum (the released code does)"""

    pose_scale: float = 2.0
    vel_scale: float = 0.1
    end_eff_scale: float = 40.0
    root_scale: float = 5.0
    com_scale: float = 10.0
    err_scale: float = 1.0
    """global multiplier of every scale (the released code's ``err_scale``)"""

    root_pos_weight: float = 1.0
    """root error sub-weight of the squared root position error [1/m^2]"""
    root_rot_weight: float = 0.1
    """root error sub-weight of the squared root rotation angle [1/rad^2]"""
    root_vel_weight: float = 0.01
    """root error sub-weight of the squared root linear velocity error"""
    root_ang_vel_weight: float = 0.001
    """root error sub-weight of the squared root angular velocity error"""
    com_vel_weight: float = 0.1
    """the COM error is ``com_vel_weight * |com_vel_ref - com_vel_sim|^2``"""

    joint_weights: tuple[float, ...] | None = None
    """per-body weight of the pose and velocity errors (index = body, root included);
    None: 1 for every body (DeepMimic: each joint's ``DiffWeight``)"""
    normalize_joint_weights: bool = False
    """divide the joint weights by their sum (the released code does)"""

    root_forward_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    """the root's forward axis in its body frame; its horizontal direction is the heading
    (DeepMimic: the root's x axis)"""
    ground_height: float = 0.0
    """height of the flat ground [m]: end effector and root heights are measured from it"""

    def __post_init__(self):
        n = type(self).__name__
        for k in ("pose_weight", "vel_weight", "end_eff_weight", "root_weight", "com_weight",
                  "pose_scale", "vel_scale", "end_eff_scale", "root_scale", "com_scale",
                  "err_scale", "root_pos_weight", "root_rot_weight", "root_vel_weight",
                  "root_ang_vel_weight", "com_vel_weight"):
            _finite(n, k, getattr(self, k), nonneg=True)
        _finite(n, "ground_height", self.ground_height)
        if self.normalize_weights and self.total_weight <= 0:
            raise ConfigError(f"{n}: the term weights sum to 0")
        if self.joint_weights is not None:
            for i, w in enumerate(self.joint_weights):
                _finite(n, f"joint_weights[{i}]", w, nonneg=True)
            if self.normalize_joint_weights and sum(self.joint_weights) <= 0:
                raise ConfigError(f"{n}.joint_weights: sum to 0, cannot normalise")
        _axis(n, "root_forward_axis", self.root_forward_axis)

    @property
    def total_weight(self) -> float:
        return (self.pose_weight + self.vel_weight + self.end_eff_weight + self.root_weight
                + self.com_weight)

    @classmethod
    def released_code(cls, num_joints: int, joint_weights=None, **changes) -> "DeepMimicConfig":
        """The constants of DeepMimic's released ``CalcRewardImitate`` for a character of
        ``num_joints`` joints (root included; DeepMimic's humanoid has 15):
        ``pose_scale = 2/15 * J``, ``vel_scale = 0.1/15 * J``, end effector scale 10, joint
        weights normalised to sum 1."""
        if int(num_joints) < 1:
            raise ConfigError(f"DeepMimicConfig.released_code: num_joints must be >= 1, got {num_joints}")
        j = int(num_joints)
        base = dict(pose_scale=2.0 / 15.0 * j, vel_scale=0.1 / 15.0 * j, end_eff_scale=10.0,
                    normalize_joint_weights=True,
                    joint_weights=None if joint_weights is None else tuple(float(w) for w in joint_weights))
        base.update(changes)
        return cls.from_dict(base)


@dataclass(frozen=True)
class DiffMimicPoseConfig(ConfigBase):
    """DiffMimic's pose error metric as a reward: ``-scale * pose_error_m``."""

    scale: float = 1.0
    """[1/m]"""

    def __post_init__(self):
        _finite(type(self).__name__, "scale", self.scale, nonneg=True)


# --------------------------------------------------------------------------------------
# The thesis' walker rewards
# --------------------------------------------------------------------------------------

LOOK_MODES = ("forward", "left", "right", "back")


@dataclass(frozen=True)
class VelocityConfig(ConfigBase):
    """Velocity matching: ``u = max(floor, target_speed)``, ``d = clamp(|v_avg - v_goal|, 0, u)``,
    ``r_v = (1 - (d/u)^2)^2``."""

    floor: float = 0.1
    """lower bound of the tolerance u [m/s]: the thesis' fix for standing still"""
    average: str = "bodies"
    """``bodies``: unweighted mean of the body velocities (the demo's GetAvgVelocity);
    ``com``: the centre-of-mass velocity"""

    def __post_init__(self):
        _finite(type(self).__name__, "floor", self.floor, positive=True)
        if self.average not in ("bodies", "com"):
            raise ConfigError(f"VelocityConfig.average: expected 'bodies' or 'com', got {self.average!r}")


@dataclass(frozen=True)
class LookConfig(ConfigBase):
    """Look direction: ``r_look = (dot(look_dir, head_forward_flat) + 1) / 2`` with the head's
    forward's vertical part zeroed and not renormalised (the thesis' code)."""

    mode: str = "forward"
    """look direction relative to the goal direction: forward, left, right or back (the
    thesis' sidestep and backward walking); an explicit ``look_dir`` input overrides it"""
    head_forward_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    """the head's forward axis in its body frame (diffwalk characters: +x)"""

    def __post_init__(self):
        if self.mode not in LOOK_MODES:
            raise ConfigError(f"LookConfig.mode: expected one of {', '.join(LOOK_MODES)}, got {self.mode!r}")
        _axis(type(self).__name__, "head_forward_axis", self.head_forward_axis)


@dataclass(frozen=True)
class HeadTiltConfig(ConfigBase):
    """Head-tilt penalty (the thesis' "Kopfneigungsbestrafung", whose code it does not
    print): ``-scale * f_z^2`` with ``f_z`` the vertical component of the head's unit
    forward axis, i.e. ``-scale * sin^2(pitch) = -scale * (1 - |head_forward_flat|^2)``.
    Zero with the head level, ``-scale`` looking straight down or up: exactly the
    loophole of the flattened look reward, and smooth everywhere.  (Named ``scale`` so that
    it does not clash with a :class:`RewardConfig` term's ``weight``; as a registered term,
    its weight is that term weight.)"""

    scale: float = 1.0
    head_forward_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self):
        _finite(type(self).__name__, "scale", self.scale, nonneg=True)
        _axis(type(self).__name__, "head_forward_axis", self.head_forward_axis)


@dataclass(frozen=True)
class WalkerDemoConfig(ConfigBase):
    """The demo's per-step reward ``r_v * r_look`` (+ the optional head-tilt penalty,
    off by default as in the demo)."""

    velocity: VelocityConfig = field(default_factory=VelocityConfig)
    look: LookConfig = field(default_factory=LookConfig)
    head_tilt: HeadTiltConfig = field(default_factory=lambda: HeadTiltConfig(scale=0.0))
    """the head-tilt penalty added to the product; scale 0 (off) is the demo"""


@dataclass(frozen=True)
class ThesisPoseConfig(ConfigBase):
    """The thesis' pose reward (its listing B.7): ``-mean_angle_deg / 180``."""

    root_up_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """the root's up axis in its body frame (Unity's transform.up; diffwalk: +z)"""
    normalize_eps: float = 1e-5
    """a flattened up vector shorter than this is the zero vector (Unity's Normalize)"""

    def __post_init__(self):
        _axis(type(self).__name__, "root_up_axis", self.root_up_axis)
        _finite(type(self).__name__, "normalize_eps", self.normalize_eps, nonneg=True)


# --------------------------------------------------------------------------------------
# Gait priors
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FootSwitchConfig(ConfigBase):
    """``r_fs = -clamp(t / time_scale - offset, 0, 1)``: zero up to ``offset * time_scale``
    (1.2 s), -1 from ``(offset + 1) * time_scale`` (5.2 s)."""

    time_scale: float = 4.0
    """[s]"""
    offset: float = 0.3

    def __post_init__(self):
        _finite(type(self).__name__, "time_scale", self.time_scale, positive=True)
        _finite(type(self).__name__, "offset", self.offset)


@dataclass(frozen=True)
class EnergyConfig(ConfigBase):
    """``r_e = -clamp(P / power_scale - offset, 0, 1)``, ``P = sum_j |tau_j . omega_j|``: zero
    below ``offset * power_scale`` (150 W), -1 from ``(offset + 1) * power_scale`` (3150 W)."""

    power_scale: float = 3000.0
    """[W]"""
    offset: float = 0.05

    def __post_init__(self):
        _finite(type(self).__name__, "power_scale", self.power_scale, positive=True)
        _finite(type(self).__name__, "offset", self.offset)


@dataclass(frozen=True)
class ArmSwingConfig(ConfigBase):
    """``r_arm = clamp(s / scale - offset, -1, 0)`` with the pendulum sum ``s`` [m]: zero for
    ``s >= 1`` m, -0.5 at 0, -1 for ``s <= -1`` m."""

    scale: float = 2.0
    """[m]"""
    offset: float = 0.5

    def __post_init__(self):
        _finite(type(self).__name__, "scale", self.scale, positive=True)
        _finite(type(self).__name__, "offset", self.offset)


@dataclass(frozen=True)
class GaitPriorConfig(ConfigBase):
    """Combined gait prior ``min(r_fs, r_e, r_arm)`` over the enabled priors."""

    foot_switch: bool = True
    energy: bool = True
    arm_swing: bool = True
    foot_switch_config: FootSwitchConfig = field(default_factory=FootSwitchConfig)
    energy_config: EnergyConfig = field(default_factory=EnergyConfig)
    arm_swing_config: ArmSwingConfig = field(default_factory=ArmSwingConfig)

    def __post_init__(self):
        if not (self.foot_switch or self.energy or self.arm_swing):
            raise ConfigError("GaitPriorConfig: enable at least one of foot_switch, energy, arm_swing")
