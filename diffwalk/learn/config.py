"""Configuration of ``diffwalk imitate``: frozen dataclasses that reject unknown keys.

``ImitateConfig.from_dict`` builds the whole tree from a mapping (a YAML or JSON file, or the
command line's overrides); an unknown key anywhere raises :class:`ConfigError` naming the
path and listing the known keys (the rewards' :class:`~diffwalk.rewards.config.ConfigBase`).
``to_dict`` gives the resolved configuration that a run directory stores as ``config.yaml``
and ``config.json``.

Units: seconds, metres, radians. One *environment step* is one policy decision of one world:
``frame_skip`` physics steps (SPEC: 5 at 75 Hz, 1/15 s of simulated time) with the action held.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..evaluation.config import RobustnessConfig, quick_robustness
from ..rewards.config import ConfigBase, ConfigError
from ..sim.terrain_config import TerrainConfig, resolve_exr_path

__all__ = ["ConfigError", "EnvConfig", "LossConfig", "PolicyConfig", "GradientConfig", "PPOConfig", "EvalConfig",
           "RandomizeConfig", "RobustnessConfig", "ImitateConfig", "quick_config", "save_config"]


def _positive(owner, name, v, integer=False, allow_zero=False):
    if integer and (isinstance(v, bool) or not isinstance(v, int)):
        raise ConfigError(f"{owner}.{name}: expected an integer, got {v!r}")
    if not isinstance(v, (int, float)) or isinstance(v, bool) or v != v or (v < 0 if allow_zero else v <= 0):
        raise ConfigError(f"{owner}.{name}: must be {'>= 0' if allow_zero else '> 0'}, got {v!r}")


@dataclass(frozen=True)
class EnvConfig(ConfigBase):
    """The imitation environment: control, action mapping, resets and termination."""

    physics_hz: float | None = None
    """physics steps per second; None: from the character's control rate (``control_rate``)"""
    substeps: int | None = None
    """substeps per physics step; None: about 600 substeps per second"""
    frame_skip: int | None = None
    """physics steps per decision; None: from the character's control rate (SPEC: 5 at 75 Hz, a
    decision at 15 Hz; humanoid3d: 2 at 60 Hz, DeepMimic's 30 Hz)"""
    residual: bool = True
    """PD-target residual policy: drive target = reference pose + residual_scale * action
    (False: SPEC's absolute mapping of [-1, 1] to each axis' limits)"""
    residual_scale: float = 0.5
    """[rad] per unit of action around the reference pose"""
    target_lookahead: int = 10
    """the residual's base: the reference pose this many physics steps after the decision starts"""
    strength_base: float = 1.0
    """drive strength (0..1) at action 0 of a strength axis in the residual mapping"""
    reset_pose_error_m: float = 0.2
    """demonstration replay / early termination when the pose error exceeds this [m]
    (DiffMimic's walk threshold: 0.2 m)"""
    reset_root_height_m: float = 0.25
    """... or when the root height differs from the reference's by more [m]"""
    reset_root_offset_m: float = 2.0
    """... or when the root is farther than this from the reference's root horizontally [m]
    (beyond the observation's clip, so the policy learns to walk back to the path)"""
    terminate_on_contact: bool = True
    """SPEC's early termination: a part other than the allowed ones touches the ground"""
    contact_allowed: tuple[str, ...] | None = None
    """name fragments of the parts that may touch the ground; None: the character's own
    fall-contact flags (DeepMimic's ``EnableFallContact``) where it has them, else feet, shins
    and toes by name"""
    contact_height_m: float = 0.01
    """a part touches the ground when its lowest point is below this height [m]"""
    episode_seconds: float = 20.0
    """episodes are cut (truncated) after this much simulated time"""
    episode: str = "auto"
    """how the clip is played: ``loop`` (a cycle looped: the clip itself where it loops, else
    its best cycle), ``whole`` (the clip once from a random start frame, then its last pose held
    for ``hold_seconds``), ``auto`` (a loop where the clip is one or has a cycle that closes
    within ``cycle_tolerance_m`` and repeats; the whole clip where it says it does not loop or
    no cycle closes and repeats; ``diffwalk.learn.playback.choose_episode``)"""
    hold_seconds: float = 1.0
    """``whole`` episodes end this long after the clip's last frame (the last pose held)"""
    cycle_tolerance_m: float = 0.05
    """``auto``: a clip that does not loop is cut to its best cycle when that cycle's first and
    last poses differ by at most this [m] (mean over the parts, root-relative)"""
    cycle_min_repeats: float = 1.25
    """``auto``: that cycle is cut only where the clip repeats it, holding at least this many
    periods of it (poses within ``cycle_tolerance_m`` of the poses a period later; a walk's
    stride repeats, a performance whose ends happen to meet does not:
    ``diffwalk.learn.playback.cycle_repeats``); else the whole clip. At least 1"""
    contacts_from_clip: bool = True
    """besides ``contact_allowed``, the parts that the clip itself puts on the ground (lowest
    point within ``contacts_from_clip_m`` of it in some frame: a cartwheel's hands) may touch
    it without ending the episode or counting as a fall"""
    contacts_from_clip_m: float = 0.03
    """a part of the reference touches the ground when its lowest point is below this [m]"""
    random_start: bool = True
    """reference state initialisation: start at a random phase of the clip (False: phase 0)"""
    root_offset_clip_m: float = 0.5
    """the observed horizontal offset of the reference root is clipped to this length [m]"""
    track_root_xy: bool = True
    """follow the reference's horizontal root path: observe the offset to it, replay beyond
    ``reset_root_offset_m`` and weigh ``loss.root_xy``; False: the path is free (the pose
    error, which is root-relative, does not see it) and the offset observation is zero"""
    sim_threads: int = 2
    """threads (cores) that step the worlds in parallel chunks"""
    dtype: str = "float32"
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    """the ground (``diffwalk.sim.terrain_config``): the plane z = 0 by default, or a generated or
    EXR heightfield; the worlds start on it, and heights (root, contacts, falls) count from it"""
    terrain_scan: bool = True
    """on a terrain, the policy observes the ground around it (``diffwalk.learn.observations``:
    heights at 15 points ahead of and beside the root and under each body part, relative to the
    ground under the root); False: it walks blind, feeling the ground only by its contacts"""

    def __post_init__(self):
        n = type(self).__name__
        for k in ("residual_scale", "reset_pose_error_m", "reset_root_height_m", "reset_root_offset_m",
                  "episode_seconds", "contact_height_m", "root_offset_clip_m", "hold_seconds",
                  "cycle_tolerance_m", "contacts_from_clip_m"):
            _positive(n, k, getattr(self, k))
        if self.episode not in ("auto", "loop", "whole"):
            raise ConfigError(f"{n}.episode: expected auto, loop or whole, got {self.episode!r}")
        _positive(n, "cycle_min_repeats", self.cycle_min_repeats)
        if self.cycle_min_repeats < 1:
            raise ConfigError(f"{n}.cycle_min_repeats: must be at least 1 (one period), got {self.cycle_min_repeats!r}")
        if self.physics_hz is not None:
            _positive(n, "physics_hz", self.physics_hz)
        for k in ("substeps", "frame_skip"):
            if getattr(self, k) is not None:
                _positive(n, k, getattr(self, k), integer=True)
        _positive(n, "sim_threads", self.sim_threads, integer=True)
        if self.contact_allowed is not None and (isinstance(self.contact_allowed, str) or not all(
                isinstance(x, str) and x for x in self.contact_allowed)):
            raise ConfigError(f"{n}.contact_allowed: expected a list of name fragments or null, "
                              f"got {self.contact_allowed!r}")
        _positive(n, "target_lookahead", self.target_lookahead, integer=True, allow_zero=True)
        if not 0.0 <= self.strength_base <= 1.0:
            raise ConfigError(f"{n}.strength_base: must be in [0, 1], got {self.strength_base!r}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"{n}.dtype: expected float32 or float64, got {self.dtype!r}")

    @property
    def resolved(self) -> bool:
        return None not in (self.physics_hz, self.substeps, self.frame_skip)

    @property
    def decision_seconds(self) -> float:
        if not self.resolved:
            raise ConfigError("EnvConfig: the control rate is not resolved yet (EnvConfig.for_character)")
        return self.frame_skip / self.physics_hz

    def for_character(self, art) -> "EnvConfig":
        """the rates a character implies where this leaves them to it (see ``control_rate``)"""
        if self.resolved:
            return self
        hz, skip, sub = control_rate(art.control_hz)
        if self.physics_hz is not None and self.frame_skip is None:
            skip = max(1, int(round(self.physics_hz / (art.control_hz or 15.0))))
        if self.frame_skip is not None and self.physics_hz is None:
            hz = (art.control_hz or 15.0) * self.frame_skip
        hz = self.physics_hz if self.physics_hz is not None else hz
        skip = self.frame_skip if self.frame_skip is not None else skip
        sub = self.substeps if self.substeps is not None else max(1, int(round(SUBSTEP_HZ / hz)))
        return dataclasses.replace(self, physics_hz=float(hz), frame_skip=int(skip), substeps=int(sub))


SUBSTEP_HZ = 600.0
"""substeps per second the default rates aim at"""


def control_rate(control_hz: float | None) -> tuple[float, int, int]:
    """(physics_hz, frame_skip, substeps) for a decision rate: physics near 75 Hz with a whole
    number of physics steps per decision, about 600 substeps per second (SPEC's 15 Hz: 75 Hz x 5,
    8 substeps; DeepMimic's 30 Hz: 60 Hz x 2, 10 substeps)"""
    c = 15.0 if control_hz is None else float(control_hz)
    skip = max(1, int(round(75.0 / c)))
    hz = c * skip
    return hz, skip, max(1, int(round(SUBSTEP_HZ / hz)))


@dataclass(frozen=True)
class LossConfig(ConfigBase):
    """The differentiable imitation loss of the gradient method (per decision, per world).

    ``loss = pos * mean_b |d rel_b| + rot * mean_b (1 - <q_b, q_ref_b>^2) + vel * mean_b |d v_b|^2
    + root_height * |d h| + root_vel * |d v_root|^2 + root_xy * |d xy_root| + action * |a|^2
    + effort * mean_j (|tau_j| / limit_j)^2``,
    rel_b: body positions relative to the root (world axes, the pose error's quantity)."""

    pos: float = 1.0
    """[1/m] root-relative body position error (DiffMimic's pose error, smoothed at 0)"""
    rot: float = 0.2
    """body orientation error (1 - cos^2 of half the angle)"""
    vel: float = 0.005
    """[s^2/m^2] body centre-of-mass velocity error"""
    root_height: float = 1.0
    """[1/m]"""
    root_vel: float = 0.01
    """[s^2/m^2]"""
    root_xy: float = 0.2
    """[1/m] horizontal root position error (following the reference's path), smoothed at 0"""
    action: float = 0.001
    """squared action magnitude (residuals)"""
    effort: float = 0.0
    """mean over driven joints of (drive torque / the joint's torque limit)^2, the drive law's
    torque at the decision's end state (humans walk with a fraction of their strength)"""

    def __post_init__(self):
        for k in self.known_keys():
            _positive(type(self).__name__, k, getattr(self, k), allow_zero=True)


@dataclass(frozen=True)
class PolicyConfig(ConfigBase):
    """The MLP policy (both methods)."""

    hidden: tuple[int, ...] = (256, 256)
    activation: str = "elu"
    """elu, tanh or relu"""
    output_init_scale: float = 0.01
    """gain of the last layer's initial weights: the residual policy starts near the reference"""
    log_std_init: float = -1.0
    """PPO's initial log standard deviation of the Gaussian action"""
    obs_clip: float = 10.0
    """normalised observations are clipped to this many standard deviations"""

    def __post_init__(self):
        n = type(self).__name__
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or h <= 0 for h in self.hidden):
            raise ConfigError(f"{n}.hidden: expected a list of positive integers, got {self.hidden!r}")
        if self.activation not in ("elu", "tanh", "relu"):
            raise ConfigError(f"{n}.activation: expected elu, tanh or relu, got {self.activation!r}")
        _positive(n, "obs_clip", self.obs_clip)
        _positive(n, "output_init_scale", self.output_init_scale)


@dataclass(frozen=True)
class GradientConfig(ConfigBase):
    """Trajectory gradients through the simulator with demonstration replay (DiffMimic-style,
    in windows of about a second that continue the worlds' state, as SHAC's do)."""

    worlds: int = 32
    """worlds per gradient window"""
    horizon: int | None = None
    """decisions per gradient window (each window continues the worlds' previous state); None:
    about one second (the walker at 15 Hz: 15; humanoid3d at 30 Hz: 30). Measured on humanoid3d's
    walk (human-strength drives): windows of 4, 8, 16, 32 decisions first walked every validation
    start after -, -, 102k, 45k environment steps; 32 kept it for every validation from 184k on"""
    lr: float = 1e-3
    lr_final: float = 1e-4
    """cosine decay of the learning rate to this over ``lr_decay_steps``, then held"""
    lr_decay_steps: int | None = 400_000
    """environment steps of the decay (None: ``max_env_steps``). Fixed rather than the budget's
    cap: over a 2M-step cap the rate stays near ``lr`` for long and late validations alternate
    between walking and falling"""
    grad_clip: float = 1.0
    """global norm to which the policy gradient is clipped"""
    max_env_steps: int = 2_000_000
    """stop after this many environment steps (decisions of all worlds) at the latest"""
    max_minutes: float = 45.0
    """... or after this much wall time"""
    extend_env_steps: int = 2_000_000
    """a budget that adapts: once ``max_env_steps`` or ``max_minutes`` is spent, training goes
    on by up to this many more environment steps ...  (0: no extension)"""
    extend_minutes: float = 45.0
    """... and this much more wall time (0: no extension), as long as the validation still
    improves: a new best score, by at least ``extend_min_gain``, among the last
    ``extend_window`` validations (a hard clip that is still learning; one that is already good
    and stable has stopped by ``stop_after`` before)"""
    extend_window: int = 10
    """the validations in which a new best must have come for training to go on (10: about 100k
    environment steps at the default 32 worlds)"""
    extend_min_gain: float = 0.01
    """how much better than every earlier validation's score that best must be (the score: the
    share of starts without a fall, minus 0.1 x the pose error plus a tenth of the root error)"""
    stop_after: int = 10
    """stop earlier once this many validations in a row had every start walking with a pose
    error of at most ``stop_pose_error_m`` (0: train the whole budget)"""
    stop_pose_error_m: float = 0.03
    """the pose error [m] those validations stay within"""
    eval_every: int = 20
    """iterations between validations (``diffwalk.evaluation``: 16 phase starts with action noise)"""
    eval_seconds: float = 10.0
    """simulated seconds of the validation rollouts (the test uses ``eval.seconds``)"""
    checkpoint_every: int = 25
    """iterations between checkpoints"""
    weight_decay: float = 0.0
    action_noise: float = 0.1
    """standard deviation of Gaussian noise on the training worlds' actions (robustness; the
    residual policy's action unit is ``env.residual_scale`` rad)"""
    ema: float = 0.0
    """Polyak averaging of the policy's weights: after every iteration avg <- ema avg + (1 -
    ema) weights; the average is what is validated, kept and saved (0: off)"""
    critic: bool = False
    """SHAC's terminal value: a critic of the loss-to-go closes every window (gamma 0.95)"""

    def __post_init__(self):
        n = type(self).__name__
        _positive(n, "action_noise", self.action_noise, allow_zero=True)
        if isinstance(self.ema, bool) or not isinstance(self.ema, (int, float)) or not 0.0 <= self.ema < 1.0:
            raise ConfigError(f"{n}.ema: must be in [0, 1), got {self.ema!r}")
        for k in ("worlds", "max_env_steps", "eval_every", "checkpoint_every"):
            _positive(n, k, getattr(self, k), integer=True)
        _positive(n, "stop_after", self.stop_after, integer=True, allow_zero=True)
        _positive(n, "stop_pose_error_m", self.stop_pose_error_m)
        _positive(n, "extend_env_steps", self.extend_env_steps, integer=True, allow_zero=True)
        _positive(n, "extend_minutes", self.extend_minutes, allow_zero=True)
        _positive(n, "extend_window", self.extend_window, integer=True)
        _positive(n, "extend_min_gain", self.extend_min_gain, allow_zero=True)
        if self.horizon is not None:
            _positive(n, "horizon", self.horizon, integer=True)
        if self.lr_decay_steps is not None:
            _positive(n, "lr_decay_steps", self.lr_decay_steps, integer=True)
        for k in ("lr", "lr_final", "grad_clip", "max_minutes", "eval_seconds"):
            _positive(n, k, getattr(self, k))
        _positive(n, "weight_decay", self.weight_decay, allow_zero=True)

    def for_env(self, env: EnvConfig) -> "GradientConfig":
        """the window length a control rate implies where this leaves it to it (about 1 s)"""
        if self.horizon is not None:
            return self
        return dataclasses.replace(self, horizon=max(1, int(round(1.0 / env.decision_seconds))))


@dataclass(frozen=True)
class PPOConfig(ConfigBase):
    """The PPO baseline (stable-baselines3) on the same simulator, observations and actions;
    reward: DeepMimic's imitation reward per decision (-1 at early termination)."""

    worlds: int = 64
    n_steps: int = 32
    """decisions per world per rollout"""
    batch_size: int = 512
    n_epochs: int = 5
    lr: float = 3e-4
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    max_env_steps: int = 2_000_000
    max_minutes: float = 30.0
    eval_every_steps: int = 10_000

    def __post_init__(self):
        n = type(self).__name__
        for k in ("worlds", "n_steps", "batch_size", "n_epochs", "max_env_steps", "eval_every_steps"):
            _positive(n, k, getattr(self, k), integer=True)
        for k in ("lr", "gamma", "gae_lambda", "clip_range", "max_grad_norm", "max_minutes"):
            _positive(n, k, getattr(self, k))
        _positive(n, "ent_coef", self.ent_coef, allow_zero=True)


@dataclass(frozen=True)
class EvalConfig(ConfigBase):
    """The evaluations (``diffwalk.evaluation``): validation rollouts during training, on which
    the checkpoint is chosen, and the test rollouts that are reported (looped playback,
    deterministic policy, no resets; errors averaged over every physics step)."""

    seconds: float = 20.0
    """simulated seconds of each test rollout"""
    starts: int = 16
    """phase starts of the test (spread over the cycle, the first at the clip's start) and of
    the validation (placed between the test's)"""
    validation_noise: float = 0.05
    """Gaussian action noise of the validation rollouts (their own seed)"""
    validation_push_n_per_kg: float = 0.0
    """a push of this force per kg of the character for 0.2 s, in a random horizontal direction at
    a random time, in every validation rollout (0: none): the kept policy is then the one that
    survives pushes too"""
    fall_height_m: float | None = None
    """a fall: the root below this height [m] (None: half its rest height) or a part that may
    not touch the ground on it"""
    robustness: bool = True
    """run the robustness tests (``diffwalk evaluate``) at the end of the run"""
    preview_frames: int = 6
    video: str = "mp4"
    """the video of the test's first start beside the reference: ``mp4`` (preview.mp4), ``gif``
    (preview.gif) or ``none``"""
    video_camera: str = "follow"
    """``follow`` (the view moves with the character) or ``fixed`` (one view over the whole path)"""
    video_seconds: float = 10.0
    """the video's length [s] (at most the test's)"""

    def __post_init__(self):
        n = type(self).__name__
        _positive(n, "seconds", self.seconds)
        _positive(n, "preview_frames", self.preview_frames, integer=True)
        if self.video not in ("mp4", "gif", "none"):
            raise ConfigError(f"{n}.video: expected mp4, gif or none, got {self.video!r}")
        if self.video_camera not in ("follow", "fixed"):
            raise ConfigError(f"{n}.video_camera: expected follow or fixed, got {self.video_camera!r}")
        _positive(n, "video_seconds", self.video_seconds)
        _positive(n, "starts", self.starts, integer=True)
        _positive(n, "validation_noise", self.validation_noise, allow_zero=True)
        _positive(n, "validation_push_n_per_kg", self.validation_push_n_per_kg, allow_zero=True)
        if self.fall_height_m is not None:
            _positive(n, "fall_height_m", self.fall_height_m)


@dataclass(frozen=True)
class RandomizeConfig(ConfigBase):
    """Domain randomisation of the training worlds (both methods): pushes, observation noise,
    and per-world factors of the model drawn at every episode start. Off where 0 / [1, 1].
    The defaults are the ones measured best for pushes and changed worlds on humanoid3d (README,
    Imitation): without them the posture is tracked a little closer and pushes of about half
    the force make the character fall."""

    push_rate: float = 0.5
    """pushes per second of simulated time per world (Poisson)"""
    push_max_n_per_kg: float = 14.0
    """largest push force per kg of the character [N/kg]; a push's force is uniform in [0, it]
    in a random horizontal direction"""
    push_seconds: float = 0.2
    observation_noise: float = 0.0
    """Gaussian noise on the training worlds' observations, in each one's standard deviation"""
    mass: tuple[float, float] = (0.8, 1.2)
    """range of the factor of every body's mass (uniform)"""
    contact_stiffness: tuple[float, float] = (0.3, 3.0)
    """range of the ground stiffness factor (log-uniform)"""
    contact_damping: tuple[float, float] = (0.3, 3.0)
    """range of the ground damping factor (log-uniform)"""
    friction: tuple[float, float] = (0.4, 1.2)
    """range of the friction factor (uniform)"""
    start_offset_m: float = 0.2
    """episodes start with the root moved horizontally by up to this much from the reference's
    (uniform in the disc), so that the policy learns to return to the path"""
    start_velocity_m_s: float = 0.3
    """... and with Gaussian noise of this standard deviation on the root's velocity"""

    def __post_init__(self):
        n = type(self).__name__
        for k in ("push_rate", "push_max_n_per_kg", "observation_noise", "start_offset_m", "start_velocity_m_s"):
            _positive(n, k, getattr(self, k), allow_zero=True)
        _positive(n, "push_seconds", self.push_seconds)
        for k in ("mass", "contact_stiffness", "contact_damping", "friction"):
            v = getattr(self, k)
            if not (isinstance(v, tuple) and len(v) == 2 and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in v) and v[0] <= v[1]):
                raise ConfigError(f"{n}.{k}: expected [low, high] with 0 < low <= high, got {v!r}")

    @property
    def scales(self) -> bool:
        return any(tuple(getattr(self, k)) != (1.0, 1.0) for k in ("mass", "contact_stiffness", "contact_damping",
                                                                      "friction"))

    @property
    def pushes(self) -> bool:
        return self.push_rate > 0 and self.push_max_n_per_kg > 0

    @property
    def starts(self) -> bool:
        return self.start_offset_m > 0 or self.start_velocity_m_s > 0


@dataclass(frozen=True)
class ImitateConfig(ConfigBase):
    """Everything a run of ``diffwalk imitate`` depends on."""

    clip: str = "mocap/walk.bvh"
    character: str = "walker"
    strength: str = "auto"
    """the character's drive gains and torque limits: a preset of its file (walker, ybot:
    ``human``, ``thesis``), ``file`` (as its file writes them; humanoid3d: DeepMimic's), or
    ``auto`` (``human`` where the character has it, else ``file``)"""
    method: str = "gradient"
    """gradient, ppo or both"""
    seed: int = 0
    threads: int = 1
    """torch intra-op threads (the simulator's threads: env.sim_threads)"""
    env: EnvConfig = field(default_factory=EnvConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    gradient: GradientConfig = field(default_factory=GradientConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    randomize: RandomizeConfig = field(default_factory=RandomizeConfig)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)

    def __post_init__(self):
        n = type(self).__name__
        if not isinstance(self.strength, str) or not self.strength:
            raise ConfigError(f"{n}.strength: expected a preset name, got {self.strength!r}")
        if self.method not in ("gradient", "ppo", "both"):
            raise ConfigError(f"{n}.method: expected gradient, ppo or both, got {self.method!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError(f"{n}.seed: expected an integer, got {self.seed!r}")
        _positive(n, "threads", self.threads, integer=True)

    def to_dict(self) -> dict[str, Any]:
        def conv(x):
            if isinstance(x, tuple):
                return [conv(v) for v in x]
            if isinstance(x, dict):
                return {k: conv(v) for k, v in x.items()}
            return x

        return conv(dataclasses.asdict(self))

    @classmethod
    def from_run(cls, data: Mapping[str, Any], where: str = "config.json") -> "ImitateConfig":
        """A run directory's ``config.json``: as ``from_dict``, but a run written before
        ``env.terrain_scan`` existed trained blind on its terrain, and keeps doing so"""
        env = data.get("env") if isinstance(data, Mapping) else None
        if isinstance(env, Mapping) and "terrain_scan" not in env:
            data = {**data, "env": {**env, "terrain_scan": False}}
        return cls.from_dict(data, where=where)

    def override(self, changes: Mapping[str, Any]) -> "ImitateConfig":
        """A copy with dotted-key changes (``{"gradient.lr": 3e-4}``), checked like from_dict."""
        d = self.to_dict()
        for key, value in changes.items():
            parts = key.split(".")
            cur = d
            for p in parts[:-1]:
                if p not in cur or not isinstance(cur[p], dict):
                    raise ConfigError(f"ImitateConfig: unknown section {key!r}")
                cur = cur[p]
            if parts[-1] not in cur:
                raise ConfigError(f"ImitateConfig: unknown key {key!r}; known keys there: {', '.join(cur)}")
            cur[parts[-1]] = value
        return ImitateConfig.from_dict(d)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ImitateConfig":
        p = Path(path)
        from ..textfiles import ParseFailure, decode, load_yaml

        try:
            data = load_yaml(decode(p.read_bytes()))
        except OSError as e:
            raise ConfigError(f"{p}: cannot read the configuration: {e.strerror or e}") from None
        except ParseFailure as e:
            where = f"line {e.line}: " if e.line is not None else ""
            raise ConfigError(f"{p}: {where}not a valid YAML configuration: {e.reason}") from None
        return cls.from_dict(resolve_exr_path(data or {}, p.parent), where=str(p))


def quick_config(cfg: ImitateConfig) -> ImitateConfig:
    """``--quick``: a small run that finishes within a few minutes and writes every output."""
    return cfg.override({
        "gradient.worlds": 16, "gradient.horizon": 6, "gradient.max_env_steps": 6_000, "gradient.lr_decay_steps": 6_000,
        "gradient.max_minutes": 2.0, "gradient.eval_every": 20, "gradient.eval_seconds": 2.0,
        "gradient.extend_env_steps": 0, "gradient.extend_minutes": 0.0,
        "gradient.checkpoint_every": 20,
        "ppo.worlds": 16, "ppo.n_steps": 16, "ppo.batch_size": 128, "ppo.n_epochs": 2, "ppo.max_env_steps": 4_096,
        "ppo.max_minutes": 1.0, "ppo.eval_every_steps": 2_048,
        "eval.seconds": 20.0,
    }).replace(robustness=quick_robustness(cfg.robustness))


def save_config(cfg: ImitateConfig, out_dir: str | os.PathLike) -> None:
    """config.yaml and config.json (atomically)"""
    d = cfg.to_dict()
    out = Path(out_dir)
    from ..rundir import atomic_write_text

    for name, text in (("config.yaml", yaml.safe_dump(d, sort_keys=False)), ("config.json", json.dumps(d, indent=1))):
        atomic_write_text(out / name, text)
