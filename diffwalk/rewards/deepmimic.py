"""DeepMimic's imitation reward and DiffMimic's pose error metric.

DeepMimic (Peng et al. 2018), as released in ``DeepMimicCore/scenes/SceneImitate.cpp``
(``cSceneImitate::CalcRewardImitate``) and ``anim/KinTree.cpp``::

    pose_err    = w_root * theta_root^2 + sum_j w_j * theta_j^2
                  theta: angle of the quaternion difference of the local joint rotations
                  (the root: its world rotation)
    vel_err     = w_root * |omega_root' - omega_root|^2 + sum_j w_j * |dq_j' - dq_j|^2
    end_eff_err = sum_e |p_e' - p_e|^2, p_e: end effector relative to the root, its height
                  measured from the ground, rotated into the character's own heading frame
    root_err    = |x_root' - x_root|^2 + 0.1 theta_root^2 + 0.01 |v_root' - v_root|^2
                  + 0.001 |omega_root' - omega_root|^2
    com_err     = 0.1 |v_com' - v_com|^2
    reward      = sum_i w_i exp(-err_scale * k_i * err_i),   w_i divided by sum_i w_i

(primes: the reference).  DeepMimic's joints are spherical, with the joint velocity being
the local angular velocity; diffwalk's joints are chains of hinges, and this module treats
every body's joint as DeepMimic treats a spherical one: the pose error from the local
rotation quaternions, the velocity error from the body's angular velocity relative to its
parent, expressed in the parent's frame.  Every weight and scale comes from
:class:`DeepMimicConfig`.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .config import DeepMimicConfig, DiffMimicPoseConfig
from .quat import heading_frame, local_rotations, quat_diff_angle, quat_rotate_inv, rotate_z_inv
from .state import PoseState, RewardInputError, RewardInputs, Skeleton


def _sqnorm(x: Tensor) -> Tensor:
    return (x * x).sum(-1)


def _joint_weights(cfg: DeepMimicConfig, nb: int, like: Tensor) -> Tensor:
    if cfg.joint_weights is None:
        w = torch.ones(nb, dtype=like.dtype, device=like.device)
    else:
        if len(cfg.joint_weights) != nb:
            raise RewardInputError(
                f"DeepMimicConfig.joint_weights: {len(cfg.joint_weights)} weights for {nb} bodies")
        w = torch.as_tensor(cfg.joint_weights, dtype=like.dtype, device=like.device)
    if cfg.normalize_joint_weights:
        w = w / w.sum()
    return w


def _relative_angvel(angvel: Tensor, body_quat: Tensor, parent: Tensor, is_root: Tensor) -> Tensor:
    """Each body's angular velocity relative to its parent, in the parent's frame; the
    root's world angular velocity, (B, nb, 3)."""
    p = parent.clamp(min=0)
    rel = quat_rotate_inv(body_quat[:, p], angvel - angvel[:, p])
    return torch.where(is_root[None, :, None], angvel, rel)


def _end_effector_rel(state: PoseState, skel: Skeleton, cfg: DeepMimicConfig) -> Tensor:
    """End effector positions relative to the root in the root's heading frame, their height
    measured from the ground, (B, ne, 3) (DeepMimic's ``pos_rel``)."""
    ee = list(skel.end_effectors)
    pos = state.body_pos[:, ee]
    root = state.body_pos[:, skel.root : skel.root + 1]
    rel = pos - root
    ground = torch.as_tensor(cfg.ground_height, dtype=pos.dtype, device=pos.device)
    rel = torch.cat((rel[..., :2], pos[..., 2:3] - ground), dim=-1)
    c, s = heading_frame(state.body_quat[:, skel.root], cfg.root_forward_axis)
    return rotate_z_inv(c, s, rel)


def deepmimic_errors(sim: PoseState, ref: PoseState, skel: Skeleton,
                     cfg: DeepMimicConfig = DeepMimicConfig()) -> dict[str, Tensor]:
    """DeepMimic's five errors and the root error's parts, each (B,)."""
    who = "deepmimic"
    nb = sim.body_count
    if ref.body_count != nb or skel.body_count != nb:
        raise RewardInputError(
            f"{who}: body counts differ: sim {nb}, reference {ref.body_count}, skeleton {skel.body_count}")
    like = sim.body_pos
    parent = torch.as_tensor(skel.body_parent, dtype=torch.long, device=like.device)
    is_root = parent < 0
    r = skel.root
    w = _joint_weights(cfg, nb, like)

    # pose: quaternion-difference angle of the local rotations (root: world rotation)
    theta = quat_diff_angle(local_rotations(sim.body_quat, parent), local_rotations(ref.body_quat, parent))
    pose_err = (w * theta * theta).sum(-1)

    # velocity: root world angular velocity, joints' relative angular velocity
    av0 = _relative_angvel(sim.need("body_angvel", who), sim.body_quat, parent, is_root)
    av1 = _relative_angvel(ref.need("body_angvel", who), ref.body_quat, parent, is_root)
    vel_err = (w * _sqnorm(av1 - av0)).sum(-1)

    # end effectors
    if skel.end_effectors:
        end_eff_err = _sqnorm(_end_effector_rel(ref, skel, cfg) - _end_effector_rel(sim, skel, cfg)).sum(-1)
    else:
        end_eff_err = torch.zeros_like(pose_err)

    # root: position (height from the ground), rotation, velocities
    root_pos_err = _sqnorm(ref.body_pos[:, r] - sim.body_pos[:, r])
    root_rot_err = theta[:, r] * theta[:, r]
    root_vel_err = _sqnorm(ref.root_lin_vel(r) - sim.root_lin_vel(r))
    root_ang_vel_err = _sqnorm(ref.root_ang_vel(r) - sim.root_ang_vel(r))
    root_err = (cfg.root_pos_weight * root_pos_err + cfg.root_rot_weight * root_rot_err
                + cfg.root_vel_weight * root_vel_err + cfg.root_ang_vel_weight * root_ang_vel_err)

    # centre of mass velocity
    com_err = cfg.com_vel_weight * _sqnorm(ref.need("com_vel", who) - sim.need("com_vel", who))

    return {
        "pose_error": pose_err, "vel_error": vel_err, "end_eff_error": end_eff_err,
        "root_error": root_err, "com_error": com_err,
        "root_pos_error": root_pos_err, "root_rot_error": root_rot_err,
        "root_vel_error": root_vel_err, "root_ang_vel_error": root_ang_vel_err,
    }


def deepmimic_reward(sim: PoseState, ref: PoseState, skel: Skeleton,
                     cfg: DeepMimicConfig = DeepMimicConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """DeepMimic's imitation reward in [0, 1], (B,), and its terms: for each of pose, vel,
    end_eff, root, com the term's value ``exp(-err_scale * k * err)`` and its error
    ``<name>_error``, plus the root error's parts."""
    errs = deepmimic_errors(sim, ref, skel, cfg)
    total = cfg.total_weight if cfg.normalize_weights else 1.0
    reward = torch.zeros_like(errs["pose_error"])
    terms: dict[str, Tensor] = {}
    for name in ("pose", "vel", "end_eff", "root", "com"):
        k = cfg.err_scale * getattr(cfg, f"{name}_scale")
        value = torch.exp(-k * errs[f"{name}_error"])
        reward = reward + (getattr(cfg, f"{name}_weight") / total) * value
        terms[name] = value
    terms.update(errs)
    return reward, terms


def pose_error_m(sim_body_pos: Tensor, ref_body_pos: Tensor, root_index: int = 0) -> Tensor:
    """DiffMimic's pose error [m], (B,): the mean over the non-root bodies of the L2
    distance between root-relative body positions (``loss_l2_relpos``).  DiffMimic calls
    below 0.15 m high quality."""
    if sim_body_pos.shape != ref_body_pos.shape or sim_body_pos.dim() != 3:
        raise RewardInputError(
            f"pose_error_m: expected two (B, nb, 3) tensors of one shape, got "
            f"{tuple(sim_body_pos.shape)} and {tuple(ref_body_pos.shape)}")
    nb = sim_body_pos.shape[1]
    if nb < 2:
        raise RewardInputError("pose_error_m: needs at least 2 bodies")
    keep = [i for i in range(nb) if i != root_index]
    rel0 = sim_body_pos[:, keep] - sim_body_pos[:, root_index : root_index + 1]
    rel1 = ref_body_pos[:, keep] - ref_body_pos[:, root_index : root_index + 1]
    return torch.linalg.vector_norm(rel0 - rel1, dim=-1).mean(-1)


# registry adapters -------------------------------------------------------------------


def deepmimic_from_inputs(inputs: RewardInputs, cfg: DeepMimicConfig):
    return deepmimic_reward(inputs.sim, inputs.need("ref", "deepmimic"), inputs.skeleton, cfg)


def diffmimic_pose_from_inputs(inputs: RewardInputs, cfg: DiffMimicPoseConfig):
    ref = inputs.need("ref", "diffmimic_pose")
    err = pose_error_m(inputs.sim.body_pos, ref.body_pos, inputs.skeleton.root)
    return -cfg.scale * err, {"pose_error_m": err}
