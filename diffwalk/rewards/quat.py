"""Batched, differentiable quaternion and vector helpers in torch, (x, y, z, w) order.

None of them modifies its input.  Angles are computed with ``atan2`` rather than ``acos``
so that the gradient stays finite at zero error; norms of zero vectors have gradient 0.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def quat_mul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a * b``, shape (..., 4)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        dim=-1,
    )


def quat_conj(q: Tensor) -> Tensor:
    """Conjugate (the inverse of a unit quaternion), shape (..., 4)."""
    return torch.cat((-q[..., :3], q[..., 3:]), dim=-1)


def quat_rotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    u = q[..., :3]
    w = q[..., 3:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_rotate_inv(q: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors ``v`` by the inverse of unit quaternions ``q``."""
    return quat_rotate(quat_conj(q), v)


def quat_from_axis_angle(axis: Tensor, angle: Tensor) -> Tensor:
    """Unit quaternion of a rotation by ``angle`` (...) [rad] about unit ``axis`` (..., 3)."""
    half = 0.5 * angle
    return torch.cat((axis * torch.sin(half)[..., None], torch.cos(half)[..., None]), dim=-1)


def quat_angle(q: Tensor) -> Tensor:
    """Rotation angle in [0, pi] of unit quaternions (the shorter way round), shape (...).

    ``2 * atan2(|xyz|, |w|)`` equals ``2 * acos(|w|)`` (DeepMimic's ``QuatTheta`` after
    ``NormalizeAngle``, Unity's ``Quaternion.Angle``) for unit quaternions.
    """
    return 2.0 * torch.atan2(torch.linalg.vector_norm(q[..., :3], dim=-1), q[..., 3].abs())


def quat_diff_angle(q0: Tensor, q1: Tensor) -> Tensor:
    """Angle of the rotation between ``q0`` and ``q1`` [rad], shape (...)."""
    return quat_angle(quat_mul(quat_conj(q0), q1))


def local_rotations(body_quat: Tensor, body_parent) -> Tensor:
    """Local joint rotations ``conj(q[parent]) * q[b]``; the root keeps its world rotation.

    body_quat: (B, nb, 4) world orientations; body_parent: (nb,) ints, -1 for the root.
    """
    parent = torch.as_tensor(body_parent, dtype=torch.long, device=body_quat.device)
    is_root = parent < 0
    pq = body_quat[:, parent.clamp(min=0)]
    local = quat_mul(quat_conj(pq), body_quat)
    return torch.where(is_root[None, :, None], body_quat, local)


def axis_tensor(axis, like: Tensor) -> Tensor:
    """A config axis (3 floats) as a unit tensor of ``like``'s dtype and device."""
    a = torch.as_tensor(axis, dtype=like.dtype, device=like.device)
    return a / torch.linalg.vector_norm(a)


def heading_frame(root_quat: Tensor, forward_axis) -> tuple[Tensor, Tensor]:
    """Cosine and sine of the heading (yaw of the root's forward axis about +z), each (B,).

    The heading is DeepMimic's ``CalcHeading`` in diffwalk's Z-up frame.  A forward axis
    pointing straight up has no heading; it is then taken as 0.
    """
    f = quat_rotate(root_quat, axis_tensor(forward_axis, root_quat).expand(root_quat.shape[:-1] + (3,)))
    fx, fy = f[..., 0], f[..., 1]
    n2 = fx * fx + fy * fy
    ok = n2 > 1e-24
    n = torch.sqrt(torch.where(ok, n2, torch.ones_like(n2)))
    c = torch.where(ok, fx / n, torch.ones_like(fx))
    s = torch.where(ok, fy / n, torch.zeros_like(fy))
    return c, s


def rotate_z_inv(c: Tensor, s: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors ``v`` (B, ..., 3) by minus the heading whose cos/sin are ``c, s`` (B,)."""
    while c.dim() < v.dim() - 1:
        c = c[..., None]
        s = s[..., None]
    x, y, z = v.unbind(-1)
    return torch.stack((c * x + s * y, -s * x + c * y, z), dim=-1)


def rotate_z(v: Tensor, angle: float) -> Tensor:
    """Rotate vectors ``v`` (..., 3) about +z by a fixed ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = v.unbind(-1)
    return torch.stack((c * x - s * y, s * x + c * y, z), dim=-1)
