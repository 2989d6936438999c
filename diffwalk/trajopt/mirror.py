"""Left/right mirroring of a character's coordinates in the sagittal (x-z) plane.

A half gait cycle ends where the mirrored start begins: ``x(T) = M x(0) + (stride, 0, ...)``.
With ``S = diag(1, -1, 1)`` the reflection of the world in the x-z plane, a body's rotation
``R`` becomes ``S R S``; a hinge rotation ``R(a, theta)`` about a body-frame axis ``a``
becomes ``R(-S a, theta)``, so each hinge maps to the same axis of the partner body (``_l`` <->
``_r``; unpaired bodies map to themselves) with the sign ``(-S a) . a'``: flexion axes (y) keep
their sign, abduction and twist axes (x, z) flip. For the root, Z-Y-X Euler angles map as
(yaw, pitch, roll) -> (-yaw, pitch, -roll), the world velocity as (vx, -vy, vz) and the body
angular velocity as (-wx, wy, -wz). :func:`mirror_maps` derives the hinge map from the
articulation and checks it on forward kinematics at random poses (a character whose left and
right sides are not mirror images fails loudly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..character.articulation import Articulation, forward_kinematics
from .gaitmodel import p_to_q

SWAPS = (("_l", "_r"), ("_left", "_right"), ("left_", "right_"), ("l_", "r_"))


def _partner(name: str, names: tuple[str, ...]) -> str:
    for a, b in SWAPS:
        for x, y in ((a, b), (b, a)):
            if name.endswith(x) and x.startswith("_"):
                cand = name[: -len(x)] + y
            elif name.startswith(x) and x.endswith("_"):
                cand = y + name[len(x):]
            else:
                continue
            if cand in names:
                return cand
    return name


@dataclass(frozen=True)
class MirrorMap:
    """``mirror(x) = sign * x[perm]`` for OCP coordinates ``p`` / velocities ``v`` (nv,) and
    hinge torques ``u`` (nh,)."""

    perm: np.ndarray
    """source index of each OCP coordinate, (nv,)"""
    sign_p: np.ndarray
    """(nv,) sign for p"""
    sign_v: np.ndarray
    """(nv,) sign for v (and a)"""

    def p(self, p):
        return self.sign_p * p[..., self.perm] if isinstance(p, np.ndarray) else _apply(p, self.perm, self.sign_p)

    def v(self, v):
        return self.sign_v * v[..., self.perm] if isinstance(v, np.ndarray) else _apply(v, self.perm, self.sign_v)

    def u(self, u):
        perm = self.perm[6:] - 6
        sign = self.sign_v[6:]
        return sign * u[..., perm] if isinstance(u, np.ndarray) else _apply(u, perm, sign)

    @classmethod
    def identity(cls, nv: int) -> "MirrorMap":
        """the map that changes nothing: the boundary map of a full-cycle (unmirrored) problem"""
        return cls(perm=np.arange(nv), sign_p=np.ones(nv), sign_v=np.ones(nv))

    @property
    def is_identity(self) -> bool:
        return bool(np.all(self.perm == np.arange(len(self.perm))) and np.all(self.sign_p == 1)
                    and np.all(self.sign_v == 1))

    def matrix_p(self) -> np.ndarray:
        return _matrix(self.perm, self.sign_p)

    def matrix_v(self) -> np.ndarray:
        return _matrix(self.perm, self.sign_v)

    def matrix_u(self) -> np.ndarray:
        return _matrix(self.perm[6:] - 6, self.sign_v[6:])


def _apply(x, perm, sign):
    import casadi as ca

    return ca.mtimes(ca.DM(_matrix(perm, sign)), x)


def _matrix(perm, sign):
    n = len(perm)
    m = np.zeros((n, n))
    m[np.arange(n), perm] = sign
    return m


def mirror_maps(art: Articulation, seed: int = 0) -> MirrorMap:
    """The mirror map of ``art`` (module docstring); raises ValueError if the character is not
    left/right symmetric."""
    nv = art.dof_count
    names = art.body_names
    perm = np.arange(nv)
    sign = np.ones(nv)
    S = np.diag([1.0, -1.0, 1.0])
    for d in range(6, nv):
        b = int(art.dof_body[d])
        pb = art.body_index(_partner(names[b], names))
        k = d - int(art.body_dof_start[b])
        if int(art.body_dof_count[pb]) != int(art.body_dof_count[b]):
            raise ValueError(f"{art.name}: {names[b]} and {names[pb]} have different joints; cannot mirror")
        d2 = int(art.body_dof_start[pb]) + k
        s = float(np.dot(-S @ art.dof_axis[d], art.dof_axis[d2]))
        if abs(abs(s) - 1.0) > 1e-9:
            raise ValueError(f"{art.name}: joint axis {art.dof_names[d]} has no mirror image {art.dof_names[d2]}")
        perm[d], sign[d] = d2, s
        lo, hi = art.dof_lower[d], art.dof_upper[d]
        lo2, hi2 = (art.dof_lower[d2], art.dof_upper[d2]) if s > 0 else (-art.dof_upper[d2], -art.dof_lower[d2])
        if not (np.isclose(lo, lo2) and np.isclose(hi, hi2)):
            raise ValueError(f"{art.name}: the limits of {art.dof_names[d]} are not the mirror image of "
                             f"{art.dof_names[d2]}'s; cannot mirror")
    sign_p, sign_v = sign.copy(), sign.copy()
    sign_p[:6] = [1, -1, 1, -1, 1, -1]   # x, y, z, yaw, pitch, roll
    sign_v[:6] = [1, -1, 1, -1, 1, -1]   # vx, vy, vz, wx, wy, wz (body)
    m = MirrorMap(perm=perm, sign_p=sign_p, sign_v=sign_v)
    # check on forward kinematics
    rng = np.random.default_rng(seed)
    body_perm = np.array([art.body_index(_partner(n, names)) for n in names])
    lo = np.where(np.isfinite(art.dof_lower), art.dof_lower, -0.3)
    hi = np.where(np.isfinite(art.dof_upper), art.dof_upper, 0.3)
    for _ in range(3):
        p = rng.uniform(lo, hi)
        p[:3] = rng.uniform(-1, 1, 3)
        pos, _ = forward_kinematics(art, p_to_q(p))
        pos_m, _ = forward_kinematics(art, p_to_q(m.p(p)))
        if not np.allclose(pos_m[body_perm], pos @ S, atol=1e-9):
            raise ValueError(f"{art.name}: the character is not left/right symmetric (mirrored pose check failed)")
    return m
