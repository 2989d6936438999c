"""Configuration of the evaluation: test rollouts, validation rollouts and robustness tests."""

from __future__ import annotations

from dataclasses import dataclass

from ..rewards.config import ConfigBase, ConfigError

PUSH_DIRECTIONS = ("forward", "backward", "left", "right")


def _pos(owner: str, name: str, v, integer: bool = False, zero: bool = False) -> None:
    if integer and (isinstance(v, bool) or not isinstance(v, int)):
        raise ConfigError(f"{owner}.{name}: expected an integer, got {v!r}")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or (v < 0 if zero else v <= 0):
        raise ConfigError(f"{owner}.{name}: must be {'>= 0' if zero else '> 0'}, got {v!r}")


@dataclass(frozen=True)
class RobustnessConfig(ConfigBase):
    """``diffwalk evaluate``: what a controller is tested against (all from the reference's
    looped playback, deterministic policy, no resets). Factors multiply the model's own value."""

    seconds: float = 20.0
    """simulated seconds of the noise and model-change tests"""
    starts: int = 16
    """phase starts (spread over the cycle) of each of those tests"""
    action_noise: tuple[float, ...] = (0.05, 0.1, 0.2)
    """standard deviations of Gaussian noise on the actions (residual policy: x residual_scale rad)"""
    obs_noise: tuple[float, ...] = (0.05, 0.1)
    """standard deviations of Gaussian noise on the observations, in each one's standard deviation"""
    contact_stiffness: tuple[float, ...] = (0.3, 3.0)
    contact_damping: tuple[float, ...] = (0.3, 3.0)
    friction: tuple[float, ...] = (0.3, 0.5, 3.0)
    mass: tuple[float, ...] = (0.8, 1.2)
    """factors of every body's mass (and inertia)"""
    push_directions: tuple[str, ...] = PUSH_DIRECTIONS
    """relative to the reference's walking direction"""
    push_seconds: float = 0.2
    """DeepMimic's protocol: a force on the pelvis for 0.2 s, raised in 10 N steps until a fall"""
    push_step_n: float = 10.0
    push_max_n: float = 1500.0
    push_phases: int = 4
    """random phases of the cycle at which each force is tried"""
    push_warmup_s: float = 1.0
    """seconds of walking before the push"""
    push_watch_s: float = 5.0
    """a fall within this long after the push's start fails the force"""
    push_batch: int = 40
    """force levels simulated at once"""
    mujoco: bool = True
    """the transfer test: the policy drives the exported MJCF in MuJoCo"""
    mujoco_starts: int = 4
    mujoco_seconds: float = 20.0
    seed: int = 2024
    """noise and push phases come from this seed (test rollouts)"""

    def __post_init__(self):
        n = type(self).__name__
        for k in ("seconds", "push_seconds", "push_step_n", "push_max_n", "push_watch_s", "mujoco_seconds"):
            _pos(n, k, getattr(self, k))
        _pos(n, "push_warmup_s", self.push_warmup_s, zero=True)
        for k in ("starts", "push_phases", "push_batch", "mujoco_starts"):
            _pos(n, k, getattr(self, k), integer=True)
        for k in ("action_noise", "obs_noise", "contact_stiffness", "contact_damping", "friction", "mass"):
            v = getattr(self, k)
            if not isinstance(v, tuple):
                raise ConfigError(f"{n}.{k}: expected a list of numbers, got {v!r}")
            for x in v:
                _pos(n, k, x)
        bad = [d for d in self.push_directions if d not in PUSH_DIRECTIONS]
        if bad or not isinstance(self.push_directions, tuple):
            raise ConfigError(f"{n}.push_directions: expected some of {', '.join(PUSH_DIRECTIONS)}, got {bad}")


def quick_robustness(cfg: RobustnessConfig) -> RobustnessConfig:
    """a short evaluation (``--quick``): fewer starts and forces, 5 s, one MuJoCo start"""
    return cfg.replace(seconds=5.0, starts=4, action_noise=(0.1,), obs_noise=(0.1,), contact_stiffness=(0.3, 3.0),
                       contact_damping=(), friction=(0.5,), mass=(1.2,), push_phases=2, push_batch=20,
                       push_step_n=50.0, push_max_n=1000.0, push_watch_s=3.0, mujoco_starts=1, mujoco_seconds=5.0)
