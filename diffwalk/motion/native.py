"""Clips on a character's own skeleton: conversion to its coordinates without retargeting.

When a clip's skeleton *is* the character's -- every body of the character is a joint of the
clip with the same name, the same parent and the same rest offset (DeepMimic's motion files on
the ``humanoid3d`` character, a BVH written by ``diffwalk`` for a character) -- the clip's
local joint rotations are the character's joint rotations, and only their hinge angles have
to be read off: no key points, no fitting, no scale. Per body the rotation is decomposed into
its chain of hinges:

- one hinge: the twist about its axis (exact for a rotation about that axis);
- three mutually orthogonal hinges: Euler angles in the chain's order (exact away from the
  chain's singularity, the middle angle at +-90 degrees);
- other chains (two hinges, oblique axes): the angles that bring the chain's rotation closest
  to the clip's (least squares, started from the previous frame).

Angles are unwrapped over time. ``native_reference`` returns None where the skeletons differ,
and the caller retargets instead.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..character.articulation import Articulation, contact_points, forward_kinematics
from .clip import Clip
from .reference import Reference

OFFSET_TOLERANCE_M = 1e-3
"""rest offsets agree within this [m] for a clip to be on the character's own skeleton"""


def skeleton_matches(clip: Clip, art: Articulation) -> str | None:
    """None if ``clip`` is on ``art``'s own skeleton, else why not (one phrase)"""
    idx = {n: i for i, n in enumerate(clip.joint_names)}
    for b, name in enumerate(art.body_names):
        if name not in idx:
            return f"the clip has no joint {name!r}"
        j = idx[name]
        if b == 0:
            if clip.parents[j] != -1:
                return f"{name!r} is not the clip's root"
            continue
        parent = art.body_names[art.body_parent[b]]
        if clip.parents[j] < 0 or clip.joint_names[clip.parents[j]] != parent:
            return f"{name!r} has another parent in the clip"
        if np.linalg.norm(clip.offsets[j] - art.body_pos[b]) > OFFSET_TOLERANCE_M:
            return f"{name!r} has another rest offset in the clip"
        if not np.allclose(art.body_quat[b], (0, 0, 0, 1)):
            return f"{name!r} has a rotated rest frame"
        s, c = int(art.body_dof_start[b]), int(art.body_dof_count[b])
        if np.any(art.dof_anchor[s:s + c] != 0):
            return f"{name!r} has hinges away from its joint"
    names = set(art.body_names)
    ends = clip.end_sites
    for j, name in enumerate(clip.joint_names):
        if name not in names and not ends[j]:
            return f"the clip's joint {name!r} is not a part of the character"
    return None


def _chain_rotations(axes: np.ndarray, angles: np.ndarray) -> Rotation:
    r = Rotation.identity(len(angles))
    for k in range(axes.shape[0]):
        r = r * Rotation.from_rotvec(angles[:, k:k + 1] * axes[k][None])
    return r


def hinge_angles(rot: Rotation, axes: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Angles (T, n) of the hinge chain ``axes`` (n, 3) whose product is closest to ``rot`` (T)."""
    T, n = len(rot), axes.shape[0]
    if n == 0:
        return np.zeros((T, 0))
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    q = rot.as_quat()
    if n == 1:
        ang = 2.0 * np.arctan2(q[:, :3] @ axes[0], q[:, 3])
        ang = np.arctan2(np.sin(ang), np.cos(ang))[:, None]
    elif n == 3 and np.allclose(axes @ axes.T, np.eye(3), atol=1e-9):
        sign = np.sign(np.linalg.det(axes.T))
        B = np.stack([axes[0], axes[1], sign * axes[2]], axis=1)  # columns, right-handed
        local = Rotation.from_matrix(np.einsum("ji,tjk,kl->til", B, rot.as_matrix(), B))
        e = local.as_euler("XYZ")
        ang = np.stack([e[:, 0], e[:, 1], sign * e[:, 2]], axis=1)
    else:
        ang = np.zeros((T, n))
        x = np.clip(np.zeros(n), lower, upper)
        target = rot.as_matrix()
        for t in range(T):
            def res(a, t=t):
                return (_chain_rotations(axes, a[None]).as_matrix()[0] - target[t]).ravel()

            x = least_squares(res, x, xtol=1e-12, ftol=1e-12).x
            ang[t] = x
    ang = np.unwrap(ang, axis=0)
    # the turn of 2 pi nearest the middle of the limits (the first frame decides)
    mid = np.where(np.isfinite(lower) & np.isfinite(upper), 0.5 * (lower + upper), 0.0)
    ang -= 2 * np.pi * np.round((ang[0] - mid) / (2 * np.pi))[None]
    return ang


def native_coordinates(clip: Clip, art: Articulation) -> np.ndarray:
    """generalized coordinates (T, nq) of a clip on ``art``'s own skeleton (see the module
    docstring; check with ``skeleton_matches`` first)"""
    idx = {n: i for i, n in enumerate(clip.joint_names)}
    T = clip.frame_count
    q = np.zeros((T, art.coord_count))
    r0 = idx[art.body_names[0]]
    q[:, 0:3] = clip.local_pos[:, r0]
    quat = clip.local_rot[:, r0].copy()
    for t in range(1, T):
        if quat[t] @ quat[t - 1] < 0:
            quat[t] = -quat[t]
    q[:, 3:7] = quat
    for b in range(1, art.body_count):
        s, c = int(art.body_dof_start[b]), int(art.body_dof_count[b])
        if c == 0:
            continue
        rot = Rotation.from_quat(clip.local_rot[:, idx[art.body_names[b]]])
        q[:, 1 + s:1 + s + c] = hinge_angles(rot, np.asarray(art.dof_axis[s:s + c]), art.dof_lower[s:s + c],
                                             art.dof_upper[s:s + c])
    return q


def native_reference(clip: Clip, art: Articulation) -> Reference | None:
    """The clip as a Reference of ``art`` without retargeting, or None if the skeletons differ.

    ``info`` holds what a retargeted reference's does where it applies: ``keypoint_error_m``
    (the largest distance between the clip's joints and the character's bodies: rotations that
    the hinge chain cannot express), ``limit_violations``, ``penetration_m``, and
    ``convention: native``."""
    from .retarget import velocities

    why = skeleton_matches(clip, art)
    if why is not None:
        return None
    q = native_coordinates(clip, art)
    qd = velocities(q, clip.fps)
    body_pos, body_rot = forward_kinematics(art, q)
    P = clip.world_positions()
    idx = [clip.joint_names.index(n) for n in art.body_names]
    err = np.linalg.norm(body_pos - P[:, idx], axis=-1)
    lo, hi = art.dof_lower[6:], art.dof_upper[6:]
    violations = int(np.sum((q[:, 7:] < lo - 1e-9) | (q[:, 7:] > hi + 1e-9)))
    cb, cl, cr = contact_points(art)
    pts = body_pos[:, cb] + np.einsum("tnij,nj->tni", body_rot[:, cb], cl)
    z = pts[..., 2] - cr
    penetration = float(max(0.0, -z.min()))
    lift = floor_lift(pts, cr, clip.fps)
    if lift > 0.0:  # the clip stands in the floor: up onto it
        q[:, 2] += lift
        body_pos = body_pos.copy()
        body_pos[..., 2] += lift
        z = z + lift
    feet = _feet(art)
    contacts = np.stack([np.min(np.where(cb[None] == f, z, np.inf), axis=1) < 0.02 for f in feet], axis=1)
    info = {"convention": "native", "keypoint_error_m": {"mean": float(err.mean()), "max": float(err.max())},
            "limit_violations": violations, "penetration_m": float(max(0.0, -z.min())),
            "penetration_before_lift_m": penetration, "floor_lift_m": lift,
            "frames": int(clip.frame_count), "fps": float(clip.fps), "loop": bool(clip.loop),
            "loop_declared": clip.loop, "character": art.name, "scale": 1.0}
    loop = bool(clip.loop) if clip.loop is not None else False
    return Reference(character=art.name, q=q, qd=qd, body_pos=body_pos, contacts=contacts,
                     contact_bodies=tuple(art.body_names[f] for f in feet), fps=clip.fps,
                     phase=np.arange(clip.frame_count) / clip.frame_count, loop=loop,
                     source=str(clip.source), info=info)


def floor_lift(points: np.ndarray, radius: np.ndarray, fps: float, still_m_s: float = 0.3) -> float:
    """How far up a clip must move so that it stands on the floor rather than in it [m]: minus
    its stance level where that is below the floor, else 0. ``points`` (T, n, 3): the
    character's contact points per frame (``radius`` (n,) their spheres); the stance level is
    the median, over the frames whose lowest point is still (horizontal speed below
    ``still_m_s``: a foot planted, not swinging or landing), of that point's height (all frames
    where none is). DeepMimic's punch stands 3.4 cm in the floor, its stealthy walk and run
    1.3-1.5 cm (lifted by that), its walk 7 mm above it (left as it is: the simulated feet sink
    into the soft ground by about that)."""
    P = np.asarray(points, dtype=float)
    z = P[..., 2] - np.asarray(radius, dtype=float)[None]
    lowest = z.argmin(axis=1)
    t = np.arange(len(z))
    low = z[t, lowest]
    if len(P) > 1:
        speed = np.linalg.norm(np.gradient(P[..., :2], axis=0), axis=-1)[t, lowest] * float(fps)
        still = low[speed < still_m_s]
    else:
        still = low
    level = np.median(still if len(still) else low)
    return float(max(0.0, -level))


def _feet(art: Articulation) -> list[int]:
    """the leaf bodies of the legs: the lowest bodies at rest on either side"""
    X, _ = forward_kinematics(art, art.rest_q())
    children = {b: art.children(b) for b in range(art.body_count)}
    leaves = [b for b in range(1, art.body_count) if not children[b]]
    leaves.sort(key=lambda b: X[b, 2])
    low = [b for b in leaves if X[b, 2] < X[0, 2] - 0.3] or leaves[:2]
    return sorted(low[:2], key=lambda b: -X[b, 1])  # left (+y) first
