"""The thesis' gait priors (its section 4.4 and listing B.6): foot switching, energy saving,
arm swing, and their combination ``min(r_fs, r_e, r_arm)``.

Each prior is a penalty in [-1, 0].  The foot-switch prior needs the time since the leading
foot last changed, which is state across steps: :func:`foot_switch_step` is the pure update,
:class:`FootSwitchTracker` a small holder of that state with an explicit ``reset(mask)``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .config import ArmSwingConfig, EnergyConfig, FootSwitchConfig, GaitPriorConfig
from .state import RewardInputError, RewardInputs


def _dist(a: Tensor, b: Tensor) -> Tensor:
    return torch.linalg.vector_norm(a - b, dim=-1)


# foot switching ----------------------------------------------------------------------


def foot_switch_reward(time_since_switch: Tensor,
                       cfg: FootSwitchConfig = FootSwitchConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """``r_fs = -clamp(t / time_scale - offset, 0, 1)``, (B,): 0 up to 1.2 s, -1 from 5.2 s,
    linear between (defaults).  ``time_since_switch``: (B,) [s]."""
    r = -torch.clamp(time_since_switch / cfg.time_scale - cfg.offset, 0.0, 1.0)
    return r, {"time_since_switch": time_since_switch}


def leading_foot(foot_l_pos: Tensor, foot_r_pos: Tensor, target_pos: Tensor,
                 prev_left: Tensor | None = None) -> Tensor:
    """Whether the left foot leads (is closer to the target), bool (B,).  As the thesis'
    code: the leading foot changes only when the other one is strictly closer, so a tie
    keeps ``prev_left`` (None: a tie counts as the right foot leading, the thesis' initial
    ``leftForward = false``)."""
    dl = _dist(foot_l_pos, target_pos)
    dr = _dist(foot_r_pos, target_pos)
    if prev_left is None:
        prev_left = torch.zeros_like(dl, dtype=torch.bool)
    return torch.where(dl < dr, torch.ones_like(prev_left), torch.where(dr < dl, torch.zeros_like(prev_left), prev_left))


def foot_switch_step(time_since_switch: Tensor, prev_left: Tensor, left_now: Tensor,
                     dt: float | Tensor) -> tuple[Tensor, Tensor]:
    """One step of the switch timer (pure): ``t' = 0`` where the leading foot changed, else
    ``t + dt`` (the thesis: ``Time.fixedTime - switchTime`` after the update).  Returns
    ``(t', left_now)``."""
    changed = left_now != prev_left
    t = torch.where(changed, torch.zeros_like(time_since_switch), time_since_switch + dt)
    return t, left_now


class FootSwitchTracker:
    """Time since the leading foot last changed, per environment.

    ``update`` replaces its tensors with new ones (it never writes into a tensor it has
    handed out); the arithmetic is :func:`foot_switch_step`.
    """

    def __init__(self, batch_size: int, *, dtype: torch.dtype = torch.float32,
                 device: torch.device | str | None = None):
        self.time = torch.zeros(batch_size, dtype=dtype, device=device)
        """time since the last switch [s], (B,)"""
        self.left_leading = torch.zeros(batch_size, dtype=torch.bool, device=device)
        """bool (B,): the left foot leads"""

    def reset(self, mask: Tensor | None = None) -> None:
        """Restart the timer (0 s, right foot leading as in the thesis) where ``mask`` (bool
        (B,)) is true; everywhere when ``mask`` is None."""
        if mask is None:
            mask = torch.ones_like(self.left_leading)
        mask = torch.as_tensor(mask, dtype=torch.bool, device=self.time.device)
        if mask.shape != self.time.shape:
            raise RewardInputError(f"FootSwitchTracker.reset: mask shape {tuple(mask.shape)}, expected {tuple(self.time.shape)}")
        self.time = torch.where(mask, torch.zeros_like(self.time), self.time)
        self.left_leading = torch.where(mask, torch.zeros_like(self.left_leading), self.left_leading)

    def update(self, dt: float | Tensor, leading_foot: Tensor) -> Tensor:
        """Advance by ``dt`` [s] with the current leading foot (bool (B,), True = left);
        returns the new time since switch, (B,)."""
        leading_foot = torch.as_tensor(leading_foot, dtype=torch.bool, device=self.time.device)
        if leading_foot.shape != self.time.shape:
            raise RewardInputError(
                f"FootSwitchTracker.update: leading_foot shape {tuple(leading_foot.shape)}, expected {tuple(self.time.shape)}")
        self.time, self.left_leading = foot_switch_step(self.time, self.left_leading, leading_foot, dt)
        return self.time


# energy ------------------------------------------------------------------------------


def joint_power(joint_torque: Tensor, joint_angvel: Tensor) -> Tensor:
    """Total power [W], (B,): ``sum_j |tau_j . omega_j|`` (the thesis' ``GetTotalPower``,
    each part's ``|Dot(joint.currentTorque, rb.angularVelocity)|``).

    joint_torque, joint_angvel: (B, nj, 3) [N m], [rad/s]; per-axis scalars can be passed
    as (B, n, 1).
    """
    if joint_torque.shape != joint_angvel.shape:
        raise RewardInputError(
            f"joint_power: torque {tuple(joint_torque.shape)} and angular velocity "
            f"{tuple(joint_angvel.shape)} differ in shape")
    return (joint_torque * joint_angvel).sum(-1).abs().sum(-1)


def energy_reward(power: Tensor, cfg: EnergyConfig = EnergyConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """``r_e = -clamp(P / power_scale - offset, 0, 1)``, (B,): 0 below 150 W, -1 from
    3150 W, linear between (defaults).  ``power``: (B,) [W]."""
    r = -torch.clamp(power / cfg.power_scale - cfg.offset, 0.0, 1.0)
    return r, {"power": power}


# arm swing ---------------------------------------------------------------------------


def arm_swing_sum(root_pos: Tensor, hand_l_pos: Tensor, hand_r_pos: Tensor, target_pos: Tensor,
                  left_leading: Tensor) -> Tensor:
    """The thesis' pendulum sum [m], (B,): with the left foot leading
    ``(d_root - d_handR) + (d_handL - d_root)``, with the right foot leading the hands
    swapped; ``d`` are distances to the target.  Positive when the hand opposite the
    leading foot is ahead."""
    d_root = _dist(root_pos, target_pos)
    d_l = _dist(hand_l_pos, target_pos)
    d_r = _dist(hand_r_pos, target_pos)
    left = (d_root - d_r) + (d_l - d_root)
    right = (d_root - d_l) + (d_r - d_root)
    return torch.where(left_leading, left, right)


def arm_swing_reward(pendulum_sum: Tensor,
                     cfg: ArmSwingConfig = ArmSwingConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """``r_arm = clamp(s / scale - offset, -1, 0)``, (B,): 0 for ``s >= 1`` m, -0.5 at 0,
    -1 for ``s <= -1`` m (defaults)."""
    r = torch.clamp(pendulum_sum / cfg.scale - cfg.offset, -1.0, 0.0)
    return r, {"pendulum_sum": pendulum_sum}


# combination -------------------------------------------------------------------------


def gait_prior(r_fs: Tensor | None, r_e: Tensor | None, r_arm: Tensor | None,
               cfg: GaitPriorConfig = GaitPriorConfig()) -> Tensor:
    """``min`` over the enabled priors (the thesis adds ``min(r_fs, r_e, r_arm)``), (B,)."""
    parts = []
    for enabled, value, name in ((cfg.foot_switch, r_fs, "r_fs"), (cfg.energy, r_e, "r_e"),
                                 (cfg.arm_swing, r_arm, "r_arm")):
        if enabled:
            if value is None:
                raise RewardInputError(f"gait_prior: {name} is enabled but was not given")
            parts.append(value)
    out = parts[0]
    for p in parts[1:]:
        out = torch.minimum(out, p)
    return out


# registry adapters -------------------------------------------------------------------


def _left_leading(inputs: RewardInputs, who: str) -> Tensor:
    if inputs.left_leading is not None:
        return inputs.left_leading
    sk, bp = inputs.skeleton, inputs.sim.body_pos
    return leading_foot(bp[:, sk.need("foot_l", who)], bp[:, sk.need("foot_r", who)],
                        inputs.need("target_pos", who))


def foot_switch_from_inputs(inputs: RewardInputs, cfg: FootSwitchConfig):
    return foot_switch_reward(inputs.need("time_since_switch", "foot_switch"), cfg)


def energy_from_inputs(inputs: RewardInputs, cfg: EnergyConfig):
    who = "energy"
    tau = inputs.need("joint_torque", who)
    omega = inputs.joint_angvel
    if omega is None:
        omega = inputs.sim.need("body_angvel", who)[:, list(inputs.skeleton.driven_bodies())]
    return energy_reward(joint_power(tau, omega), cfg)


def arm_swing_from_inputs(inputs: RewardInputs, cfg: ArmSwingConfig):
    who = "arm_swing"
    sk, bp = inputs.skeleton, inputs.sim.body_pos
    s = arm_swing_sum(bp[:, sk.root], bp[:, sk.need("hand_l", who)], bp[:, sk.need("hand_r", who)],
                      inputs.need("target_pos", who), _left_leading(inputs, who))
    return arm_swing_reward(s, cfg)


def gait_prior_from_inputs(inputs: RewardInputs, cfg: GaitPriorConfig):
    terms: dict[str, Tensor] = {}
    r_fs = r_e = r_arm = None
    if cfg.foot_switch:
        r_fs, t = foot_switch_from_inputs(inputs, cfg.foot_switch_config)
        terms.update(t, foot_switch=r_fs)
    if cfg.energy:
        r_e, t = energy_from_inputs(inputs, cfg.energy_config)
        terms.update(t, energy=r_e)
    if cfg.arm_swing:
        r_arm, t = arm_swing_from_inputs(inputs, cfg.arm_swing_config)
        terms.update(t, arm_swing=r_arm)
    return gait_prior(r_fs, r_e, r_arm, cfg), terms
