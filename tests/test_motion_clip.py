"""Clip, axes and rotation helpers."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from diffwalk.motion import FILE_FRAMES, Clip, MotionError, file_to_world
from diffwalk.motion.rotations import (euler_to_quat, quat_angle, quat_change_basis,
                                       quat_slerp, quat_to_euler)


def chain_clip(frames: int = 5, fps: float = 10.0) -> Clip:
    """A root moving along +X at 1 m/s, a child 1 m above it turning about Z at 90 deg/s,
    and an end site 0.5 m along the child's +X."""
    t = np.arange(frames) / fps
    rot = np.zeros((frames, 3, 4))
    rot[..., 3] = 1.0
    rot[:, 1] = Rotation.from_euler("z", 0.5 * np.pi * t[:, None]).as_quat()
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.0, 0.0]])
    pos = np.repeat(offsets[None], frames, axis=0)
    pos[:, 0, 0] = t
    return Clip(("root", "spine", "spine_end"), np.array([-1, 0, 1]), offsets, rot, pos, fps,
                source="chain", end_sites=np.array([False, False, True]))


def test_file_frames_are_proper_rotations():
    for frame in FILE_FRAMES:
        m = file_to_world(frame)
        assert np.allclose(m @ m.T, np.eye(3))
        assert np.linalg.det(m) == pytest.approx(1.0)
    y_up = file_to_world("y")
    assert np.allclose(y_up @ [0, 0, 1], [1, 0, 0])  # BVH forward +Z -> world forward +X
    assert np.allclose(y_up @ [0, 1, 0], [0, 0, 1])  # BVH up +Y -> world up +Z
    deepmimic = file_to_world("deepmimic")
    assert np.allclose(deepmimic @ [1, 0, 0], [1, 0, 0])  # DeepMimic forward +X stays +X
    assert np.allclose(deepmimic @ [0, 0, 1], [0, -1, 0])  # its right +Z -> world -Y
    with pytest.raises(ValueError, match="unknown file frame"):
        file_to_world("x")


def test_world_positions_and_rotations():
    clip = chain_clip()
    world = clip.world_positions()
    t = np.arange(5) / 10.0
    angle = 0.5 * np.pi * t
    assert np.allclose(world[:, 1], np.stack([t, 0 * t, 1 + 0 * t], axis=1))
    assert np.allclose(world[:, 2], np.stack([t + 0.5 * np.cos(angle), 0.5 * np.sin(angle),
                                              1 + 0 * t], axis=1))
    assert np.allclose(quat_angle(clip.world_rotations()[:, 2], clip.local_rot[:, 1]), 0.0)
    assert clip.frame_count == 5 and clip.joint_count == 3
    assert clip.duration == pytest.approx(0.4)
    assert clip.joint_index("spine") == 1
    with pytest.raises(MotionError, match="no joint 'head'"):
        clip.joint_index("head")


def test_arrays_are_read_only_copies():
    rot = chain_clip().local_rot.copy()
    clip = dataclasses.replace(chain_clip(), local_rot=rot)
    rot[:] = 0.0
    assert np.allclose(np.linalg.norm(clip.local_rot, axis=-1), 1.0)
    for name in ("parents", "offsets", "local_rot", "local_pos", "end_sites"):
        with pytest.raises(ValueError):
            getattr(clip, name)[0] = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        clip.fps = 1.0


@pytest.mark.parametrize("change,match", [
    (dict(parents=np.array([-1, 2, 1])), "parent must come before"),
    (dict(parents=np.array([-1, -1, 1])), "only root"),
    (dict(joint_names=("a", "a", "b")), "duplicate joint names"),
    (dict(fps=0.0), "fps must be"),
    (dict(end_sites=np.array([False, True, False])), "end sites cannot have children"),
    (dict(offsets=np.zeros((2, 3))), "shapes"),
    (dict(local_rot=np.zeros((0, 3, 4)), local_pos=np.zeros((0, 3, 3))), "at least one frame"),
    (dict(local_pos=np.full((5, 3, 3), np.nan)), "not finite"),
    (dict(up_axis="x"), "up_axis"),
])
def test_invalid_clips_are_rejected(change, match):
    with pytest.raises(MotionError, match=match):
        dataclasses.replace(chain_clip(), **change)


def test_subclip():
    clip = chain_clip(frames=10)
    sub = clip.subclip(2, 6)
    assert sub.frame_count == 4
    assert np.array_equal(sub.local_pos, clip.local_pos[2:6])
    assert clip.subclip(-3).frame_count == 3
    with pytest.raises(MotionError, match="empty"):
        clip.subclip(5, 5)


def test_resample():
    clip = chain_clip(frames=11, fps=10.0)
    same = clip.resample(10.0)
    assert np.allclose(same.local_rot, clip.local_rot) and same.frame_count == 11
    fine = clip.resample(40.0)
    assert fine.frame_count == 41 and fine.fps == 40.0
    assert np.allclose(fine.local_pos[::4], clip.local_pos)
    assert quat_angle(fine.local_rot[::4], clip.local_rot).max() < 1e-9
    # constant angular velocity: slerp is exact in between
    t = np.arange(41) / 40.0
    expected = Rotation.from_euler("z", 0.5 * np.pi * t[:, None]).as_quat()
    assert quat_angle(fine.local_rot[:, 1], expected).max() < 1e-9
    coarse = clip.resample(4.0)  # 0, 0.25, ..., 1.0 s
    assert coarse.frame_count == 5
    assert np.allclose(coarse.world_positions()[:, 0, 0], np.arange(5) / 4.0)
    with pytest.raises(MotionError, match="positive"):
        clip.resample(-1.0)


@pytest.mark.parametrize("order", ["".join(p) for p in itertools.permutations("XYZ")])
def test_euler_conversions_match_scipy(order):
    rng = np.random.default_rng(0)
    angles = rng.uniform(-np.pi, np.pi, (100, 3))
    q = euler_to_quat(angles, order)
    assert quat_angle(q, Rotation.from_euler(order, angles).as_quat()).max() < 1e-12
    assert quat_angle(euler_to_quat(quat_to_euler(q, order), order), q).max() < 1e-7
    assert np.allclose(euler_to_quat(np.zeros((2, 0)), ""), [[0, 0, 0, 1]] * 2)


def test_slerp_and_change_of_basis():
    a = Rotation.from_rotvec([0, 0, 0.2]).as_quat()
    b = -Rotation.from_rotvec([0, 0, 1.0]).as_quat()  # the other sign: the short arc is taken
    mid = quat_slerp(a, b, 0.5)
    assert quat_angle(mid, Rotation.from_rotvec([0, 0, 0.6]).as_quat()) < 1e-12
    m = file_to_world("y")
    q = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_quat()
    expected = m @ Rotation.from_quat(q).as_matrix() @ m.T
    assert np.allclose(Rotation.from_quat(quat_change_basis(q, m)).as_matrix(), expected)
