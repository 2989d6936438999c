"""Rewards: DeepMimic's imitation terms, the thesis' walker rewards and gait priors.

Every reward is a batched, differentiable torch function returning ``(reward, terms)``
whose weights, scales and breakpoints come from a config dataclass (:mod:`.config`).  The
registry :data:`REWARDS` names them; :class:`RewardConfig` sums named terms with weights.

Low-level functions take plain tensors (leading batch dimension B)::

    velocity_matching_reward(avg_vel, goal_vel, target_speed, VelocityConfig())
    look_reward(head_quat, look_dir, LookConfig())
    head_tilt_penalty(head_quat, HeadTiltConfig())
    walker_demo_reward(avg_vel, goal_dir, target_speed, head_quat, look_dir, WalkerDemoConfig())
    foot_switch_reward(time_since_switch, FootSwitchConfig())
    energy_reward(joint_power(torque, angvel), EnergyConfig())
    arm_swing_reward(arm_swing_sum(root, hand_l, hand_r, target, left_leading), ArmSwingConfig())
    gait_prior(r_fs, r_e, r_arm, GaitPriorConfig())
    thesis_pose_reward(sim_body_quat, ref_body_quat, body_parent, root, ThesisPoseConfig())
    deepmimic_reward(sim: PoseState, ref: PoseState, skeleton: Skeleton, DeepMimicConfig())
    pose_error_m(sim_body_pos, ref_body_pos, root_index=0)

Registered rewards take one :class:`RewardInputs` bundle: ``get_reward(name)(inputs, cfg)``.
"""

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
from .deepmimic import deepmimic_errors, deepmimic_reward, pose_error_m
from .gait import (
    FootSwitchTracker,
    arm_swing_reward,
    arm_swing_sum,
    energy_reward,
    foot_switch_reward,
    foot_switch_step,
    gait_prior,
    joint_power,
    leading_foot,
)
from .registry import REWARDS, RewardConfig, RewardSpec, RewardTerm, compute_reward, get_reward, reward_names
from .state import PoseState, RewardInputError, RewardInputs, Skeleton
from .walker import (
    average_velocity,
    head_forward,
    head_tilt_penalty,
    look_direction,
    look_reward,
    thesis_pose_reward,
    velocity_matching_reward,
    walker_demo_reward,
)

__all__ = [
    "ArmSwingConfig", "ConfigBase", "ConfigError", "DeepMimicConfig", "DiffMimicPoseConfig",
    "EnergyConfig", "FootSwitchConfig", "GaitPriorConfig", "HeadTiltConfig", "LookConfig",
    "ThesisPoseConfig", "VelocityConfig", "WalkerDemoConfig",
    "deepmimic_errors", "deepmimic_reward", "pose_error_m",
    "FootSwitchTracker", "arm_swing_reward", "arm_swing_sum", "energy_reward",
    "foot_switch_reward", "foot_switch_step", "gait_prior", "joint_power", "leading_foot",
    "REWARDS", "RewardConfig", "RewardSpec", "RewardTerm", "compute_reward", "get_reward",
    "reward_names",
    "PoseState", "RewardInputError", "RewardInputs", "Skeleton",
    "average_velocity", "head_forward", "head_tilt_penalty", "look_direction", "look_reward",
    "thesis_pose_reward", "velocity_matching_reward", "walker_demo_reward",
]
