"""Quaternion helpers on numpy arrays; quaternions are (x, y, z, w), angles in radians.

Every function broadcasts over leading dimensions.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack((aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz), axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate; the inverse of a unit quaternion."""
    return np.asarray(q) * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; the input must have no zero quaternion."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_axis_angle(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` [rad] (any shape) about the axis ``"X"``, ``"Y"`` or ``"Z"``."""
    angle = np.asarray(angle, dtype=float)
    q = np.zeros(angle.shape + (4,))
    q[..., AXIS_INDEX[axis]] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation matrix (..., 3, 3)."""
    m = np.asarray(m, dtype=float)
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(m.shape[:-2] + (4,))


def quat_change_basis(q: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Express rotations ``q`` given in one frame in a frame rotated by ``m``: ``M R M^T``.

    ``m`` (3, 3) maps vectors of the old frame to the new frame (a proper rotation).
    """
    qm = quat_from_matrix(m)
    return quat_mul(quat_mul(qm, q), quat_conj(qm))


def euler_to_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles [rad] (..., len(order)) to quaternions.

    ``order`` names the axes in the order they are written, e.g. ``"ZXY"``: the rotation is
    ``R_Z(a0) R_X(a1) R_Y(a2)``, the BVH meaning of a channel list.  An empty order gives the
    identity.
    """
    angles = np.asarray(angles, dtype=float)
    q = np.zeros(angles.shape[:-1] + (4,))
    q[..., 3] = 1.0
    for k, axis in enumerate(order):
        q = quat_mul(q, quat_from_axis_angle(axis, angles[..., k]))
    return q


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Unit quaternions to intrinsic Euler angles [rad] in ``order`` (three distinct axes).

    The inverse of :func:`euler_to_quat`.  At gimbal lock the decomposition is not unique; the
    one returned still gives the same rotation.
    """
    q = np.asarray(q, dtype=float)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        e = Rotation.from_quat(q.reshape(-1, 4)).as_euler(order.upper())
    return e.reshape(q.shape[:-1] + (3,))


def quat_slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation from ``a`` to ``b`` (unit quaternions) at ``t`` in [0, 1].

    ``t`` broadcasts against the leading dimensions of ``a`` and ``b``; the shorter arc is taken.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    t = np.asarray(t, dtype=float)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-9
    safe = np.where(small, 1.0, sin_theta)
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(small, t, np.sin(t * theta) / safe)
    return quat_normalize(wa * a + wb * b)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between unit quaternions ``a`` and ``b`` (sign-invariant)."""
    d = quat_mul(quat_conj(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., :3], axis=-1), np.abs(d[..., 3]))
