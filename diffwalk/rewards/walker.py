"""The thesis' walker rewards (its appendix B.2 and B.7), batched and differentiable.

* velocity matching ``r_v`` with the 0.1 m/s floor of the tolerance,
* look direction ``r_look`` with the head's forward flattened (vertical part zeroed, not
  renormalised: a character looking at the floor dodges it),
* the head-tilt penalty that closed that loophole,
* the demo's per-step reward ``r_v * r_look``,
* the thesis' pose reward (B.7), kept for comparison; it did not work.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .config import HeadTiltConfig, LookConfig, ThesisPoseConfig, VelocityConfig, WalkerDemoConfig
from .quat import axis_tensor, local_rotations, quat_diff_angle, quat_rotate, rotate_z
from .state import PoseState, RewardInputError, RewardInputs

_LOOK_ANGLE = {"forward": 0.0, "left": 0.5 * math.pi, "right": -0.5 * math.pi, "back": math.pi}


def average_velocity(state: PoseState, cfg: VelocityConfig = VelocityConfig()) -> Tensor:
    """The velocity ``r_v`` compares, (B, 3): the unweighted mean of the body velocities
    (the demo's ``GetAvgVelocity``) or the centre-of-mass velocity."""
    if cfg.average == "com":
        return state.need("com_vel", "average_velocity")
    return state.need("body_vel", "average_velocity").mean(1)


def velocity_matching_reward(avg_vel: Tensor, goal_vel: Tensor, target_speed: Tensor,
                             cfg: VelocityConfig = VelocityConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """``u = max(floor, target_speed)``; ``d = clamp(|avg_vel - goal_vel|, 0, u)``;
    ``r_v = (1 - (d/u)^2)^2`` in [0, 1], (B,).

    avg_vel, goal_vel: (B, 3) [m/s]; target_speed: (B,) [m/s].
    """
    u = torch.clamp(target_speed, min=cfg.floor)
    dist = torch.linalg.vector_norm(avg_vel - goal_vel, dim=-1)
    d = torch.minimum(torch.clamp(dist, min=0.0), u)
    r = (1.0 - (d / u) ** 2) ** 2
    return r, {"velocity_error": dist, "tolerance": u}


def look_direction(goal_dir: Tensor, mode: str) -> Tensor:
    """The look direction for a walking mode: the goal direction turned about +z by 0
    (forward), +90 deg (left), -90 deg (right) or 180 deg (back), (B, 3)."""
    if mode not in _LOOK_ANGLE:
        raise RewardInputError(f"look_direction: mode must be one of {', '.join(_LOOK_ANGLE)}, got {mode!r}")
    angle = _LOOK_ANGLE[mode]
    return goal_dir if angle == 0.0 else rotate_z(goal_dir, angle)


def head_forward(head_quat: Tensor, axis) -> Tensor:
    """The head's unit forward axis in the world, (B, 3)."""
    a = axis_tensor(axis, head_quat).expand(head_quat.shape[:-1] + (3,))
    return quat_rotate(head_quat, a)


def look_reward(head_quat: Tensor, look_dir: Tensor,
                cfg: LookConfig = LookConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """``r_look = (dot(look_dir, head_forward_flat) + 1) / 2``, (B,), with
    ``head_forward_flat`` the head's forward with its vertical part zeroed and not
    renormalised (the demo's code): 1 facing ``look_dir``, 0.5 perpendicular, 0 opposite; a
    tilted head (shorter flattened forward) earns less, and looking straight down 0.5.

    head_quat: (B, 4) world orientation of the head; look_dir: (B, 3) unit horizontal.
    """
    f = head_forward(head_quat, cfg.head_forward_axis)
    flat = f * torch.tensor((1.0, 1.0, 0.0), dtype=f.dtype, device=f.device)
    r = ((look_dir * flat).sum(-1) + 1.0) * 0.5
    return r, {"head_forward_flat_norm": torch.linalg.vector_norm(flat, dim=-1)}


def head_tilt_penalty(head_quat: Tensor,
                      cfg: HeadTiltConfig = HeadTiltConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """The head-tilt penalty ``-scale * f_z^2`` in [-scale, 0], (B,), with ``f_z`` the
    vertical component of the head's unit forward: 0 with the head level, -scale looking
    straight down or up.  The thesis describes the penalty ("Kopfneigungsbestrafung") but
    does not print its code; this form penalises exactly what the flattened look reward
    lets through (``f_z^2 = 1 - |head_forward_flat|^2``) and is smooth."""
    f = head_forward(head_quat, cfg.head_forward_axis)
    fz2 = f[..., 2] * f[..., 2]
    return -cfg.scale * fz2, {"head_tilt": fz2}


def walker_demo_reward(avg_vel: Tensor, goal_dir: Tensor, target_speed: Tensor, head_quat: Tensor,
                       look_dir: Tensor | None = None,
                       cfg: WalkerDemoConfig = WalkerDemoConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """The demo's per-step reward ``r_v * r_look`` plus the head-tilt penalty (scale 0 by
    default, i.e. exactly the demo), (B,).  ``goal_vel = goal_dir * target_speed``."""
    goal_vel = goal_dir * target_speed[..., None]
    r_v, tv = velocity_matching_reward(avg_vel, goal_vel, target_speed, cfg.velocity)
    if look_dir is None:
        look_dir = look_direction(goal_dir, cfg.look.mode)
    r_look, tl = look_reward(head_quat, look_dir, cfg.look)
    r_tilt, tt = head_tilt_penalty(head_quat, cfg.head_tilt)
    terms = {"velocity": r_v, "look": r_look, "head_tilt_penalty": r_tilt, **tv, **tl, **tt}
    return r_v * r_look + r_tilt, terms


def _unity_normalize(v: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    """Unity's ``Vector3.Normalize``: ``v / |v|`` if ``|v| > eps`` else the zero vector;
    also returns the mask of non-zero results.  Gradient 0 where the result is zero."""
    n2 = (v * v).sum(-1)
    ok = n2 > eps * eps
    n = torch.sqrt(torch.where(ok, n2, torch.ones_like(n2)))
    return torch.where(ok[..., None], v / n[..., None], torch.zeros_like(v)), ok


def _vector_angle(a: Tensor, b: Tensor, ok: Tensor) -> Tensor:
    """Angle between unit vectors [rad] where ``ok``, else 0 (Unity's ``Vector3.Angle`` of a
    zero vector)."""
    cross = torch.linalg.vector_norm(torch.cross(a, b, dim=-1), dim=-1)
    dot = (a * b).sum(-1)
    safe_dot = torch.where(ok, dot, torch.ones_like(dot))
    return torch.where(ok, torch.atan2(cross, safe_dot), torch.zeros_like(dot))


def thesis_pose_reward(sim_body_quat: Tensor, ref_body_quat: Tensor, body_parent, root: int = 0,
                       cfg: ThesisPoseConfig = ThesisPoseConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """The thesis' pose reward (listing B.7), (B,): for every body but the root the angle
    [deg] between the simulated and reference local rotations (Unity's
    ``Quaternion.Angle``); for the root the angle between the two up vectors with their
    vertical part zeroed and then normalised (``Vector3.Angle``; 0 if one is the zero
    vector); the sum divided by ``nb - 1`` (as the thesis divides; the root is in the sum);
    ``reward = -mean / 180``.

    Differences from Unity that change no value beyond float noise: angles via ``atan2``
    (Unity: ``acos``), and Quaternion.Angle's snap to 0 below 1e-6 in cos is left out.
    """
    nb = sim_body_quat.shape[1]
    if nb < 2:
        raise RewardInputError("thesis_pose_reward: needs at least 2 bodies")
    parent = torch.as_tensor(body_parent, dtype=torch.long, device=sim_body_quat.device)
    ang = quat_diff_angle(local_rotations(sim_body_quat, parent), local_rotations(ref_body_quat, parent))
    up = axis_tensor(cfg.root_up_axis, sim_body_quat).expand(sim_body_quat.shape[0], 3)
    flat = torch.tensor((1.0, 1.0, 0.0), dtype=sim_body_quat.dtype, device=sim_body_quat.device)
    u0, ok0 = _unity_normalize(quat_rotate(sim_body_quat[:, root], up) * flat, cfg.normalize_eps)
    u1, ok1 = _unity_normalize(quat_rotate(ref_body_quat[:, root], up) * flat, cfg.normalize_eps)
    root_angle = _vector_angle(u1, u0, ok0 & ok1)
    is_root = (torch.arange(nb, device=ang.device) == root)[None, :]
    ang = torch.where(is_root, root_angle[:, None], ang)
    deg = ang * (180.0 / math.pi)
    mean_deg = deg.sum(-1) / (nb - 1)
    return -mean_deg / 180.0, {"mean_angle_deg": mean_deg, "root_angle_deg": deg[:, root]}


# registry adapters -------------------------------------------------------------------


def _look_dir(inputs: RewardInputs, mode: str, who: str) -> Tensor:
    if inputs.look_dir is not None:
        return inputs.look_dir
    return look_direction(inputs.need("goal_dir", who), mode)


def _head_quat(inputs: RewardInputs, who: str) -> Tensor:
    return inputs.sim.body_quat[:, inputs.skeleton.need("head", who)]


def walker_velocity_from_inputs(inputs: RewardInputs, cfg: VelocityConfig):
    who = "walker_velocity"
    speed = inputs.need("target_speed", who)
    goal_vel = inputs.need("goal_dir", who) * speed[..., None]
    return velocity_matching_reward(average_velocity(inputs.sim, cfg), goal_vel, speed, cfg)


def look_from_inputs(inputs: RewardInputs, cfg: LookConfig):
    who = "look_direction"
    return look_reward(_head_quat(inputs, who), _look_dir(inputs, cfg.mode, who), cfg)


def head_tilt_from_inputs(inputs: RewardInputs, cfg: HeadTiltConfig):
    return head_tilt_penalty(_head_quat(inputs, "head_tilt"), cfg)


def walker_demo_from_inputs(inputs: RewardInputs, cfg: WalkerDemoConfig):
    who = "walker_demo"
    return walker_demo_reward(
        average_velocity(inputs.sim, cfg.velocity), inputs.need("goal_dir", who),
        inputs.need("target_speed", who), _head_quat(inputs, who), inputs.look_dir, cfg)


def thesis_pose_from_inputs(inputs: RewardInputs, cfg: ThesisPoseConfig):
    ref = inputs.need("ref", "thesis_pose")
    return thesis_pose_reward(inputs.sim.body_quat, ref.body_quat, inputs.skeleton.body_parent,
                              inputs.skeleton.root, cfg)
