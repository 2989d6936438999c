"""A few numbers that say what a clip does: how far and fast it travels, how much it turns."""

from __future__ import annotations

import numpy as np

from .clip import Clip
from .convention import canonical_joints
from .rotations import quat_rotate


def facing(clip: Clip, positions: np.ndarray, joints: dict[str, str]) -> np.ndarray:
    """Heading [rad] about world Z (0 along +X, positive to the left) per frame, shape (nf,).

    From the thighs when the skeleton's convention names them (forward is perpendicular to the
    right-to-left hip line: robust to rest poses that are not upright), else from the root's
    local +X axis.
    """
    if "thigh_l" in joints and "thigh_r" in joints:
        left = positions[:, clip.joint_index(joints["thigh_l"])] - \
            positions[:, clip.joint_index(joints["thigh_r"])]
        forward = np.stack([left[:, 1], -left[:, 0]], axis=-1)  # left x up
    else:
        forward = quat_rotate(clip.world_rotations()[:, 0], np.array([1.0, 0.0, 0.0]))[:, :2]
    return np.arctan2(forward[:, 1], forward[:, 0])


def motion_summary(clip: Clip) -> dict:
    """Travel, speed, turning and height of a clip's pelvis (the canonical hips, else the root).

    Keys: ``pelvis_joint``; ``path_length_m`` (horizontal path of the pelvis),
    ``net_displacement_m`` (horizontal, first to last frame), ``average_speed_mps`` (path length
    over duration), ``heading_start_deg`` and ``heading_change_deg`` (unwrapped, positive to
    the left, see :func:`facing`), ``pelvis_height_min_m`` / ``_max_m``, ``lowest_point_m`` and
    ``highest_point_m`` (all joints and frames).
    """
    positions = clip.world_positions()
    joints = canonical_joints(clip.joint_names)
    pelvis = clip.joint_index(joints["hips"]) if "hips" in joints else 0
    track = positions[:, pelvis]
    path = float(np.sum(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1)))
    heading = np.unwrap(facing(clip, positions, joints))
    return {
        "pelvis_joint": clip.joint_names[pelvis],
        "path_length_m": path,
        "net_displacement_m": float(np.linalg.norm(track[-1, :2] - track[0, :2])),
        "average_speed_mps": path / clip.duration if clip.duration > 0 else 0.0,
        "heading_start_deg": float(np.degrees(heading[0])),
        "heading_change_deg": float(np.degrees(heading[-1] - heading[0])),
        "pelvis_height_min_m": float(track[:, 2].min()),
        "pelvis_height_max_m": float(track[:, 2].max()),
        "lowest_point_m": float(positions[..., 2].min()),
        "highest_point_m": float(positions[..., 2].max()),
    }
