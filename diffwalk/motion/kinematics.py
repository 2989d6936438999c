"""Single-pose forward kinematics of a character with exact Jacobians, for per-frame inverse
kinematics (:mod:`diffwalk.motion.retarget`).

The free variables of a pose are ``x = [p (3), e (3), hinge angles (nh)]``: the root position
[m], three root rotation angles [rad] about the world X, Y and Z axes applied on top of a given
base rotation ``R0`` (``R_root = Rx(e0) Ry(e1) Rz(e2) R0``; small angles around a warm start,
so no gimbal lock), and the hinge angles in the articulation's dof order.  The layout is that of
``qd`` (root linear, root angular, hinges), so ``x[6:] == q[7:]``.

Treating the root rotation as three hinges with world axes makes every Jacobian column the
same expression: a point ``p`` moves with ``w_d x (p - a_d)`` and a body-fixed direction ``v``
with ``w_d x v``, where ``w_d`` is dof ``d``'s world axis and ``a_d`` a point on it; the root
translation moves every point by the identity.  Gradients are exact, which gradient-based
solvers (nlopt's L-BFGS) need for clean line searches.
"""

from __future__ import annotations

import math

import numpy as np

from ..character.articulation import Articulation, quat_to_matrix


def rotation_xyz(e: np.ndarray) -> np.ndarray:
    """``Rx(e0) Ry(e1) Rz(e2)``, shape (3, 3)."""
    cx, cy, cz = np.cos(e)
    sx, sy, sz = np.sin(e)
    return np.array([[cy * cz, -cy * sz, sy],
                     [cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy],
                     [sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (faster than np.cross for small arrays)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class PoseKinematics:
    """Forward kinematics of one pose and the gradient of a function of chosen body points and
    directions.

    ``points``: (body index, point in the body frame [m]) pairs; ``directions``: (body index,
    unit vector in the body frame) pairs.  :meth:`evaluate` computes the world points
    :attr:`P` (np, 3) and directions :attr:`D` (nd, 3) (and the body frames :attr:`body_R`,
    :attr:`body_X`) of a pose ``x`` on a base root rotation ``R0``; :meth:`gradient` turns the
    gradient of a scalar with respect to ``P`` and ``D`` into its gradient with respect to ``x``
    (reverse mode: ``dE/dx_d = w_d . sum_k [p_k x g_k - a_d x g_k]`` over the points that dof
    ``d`` moves, so no Jacobian matrix is ever formed).
    """

    def __init__(self, art: Articulation, points: list[tuple[int, np.ndarray]],
                 directions: list[tuple[int, np.ndarray]] = ()):
        self.art = art
        nb, nv = art.body_count, art.dof_count
        self.nv = nv
        self.nh = nv - 6
        self.parent = [int(p) for p in art.body_parent]
        self.offset = [np.asarray(p, dtype=float) for p in art.body_pos]
        self.rest_rot = [None if np.allclose(q, (0, 0, 0, 1)) else quat_to_matrix(q)
                         for q in art.body_quat]
        self.body_dofs = [list(range(int(s), int(s) + int(c)))
                          for s, c in zip(art.body_dof_start, art.body_dof_count)]
        self.body_dofs[0] = []
        self.axis = np.asarray(art.dof_axis, dtype=float)
        self.has_anchor = bool(np.any(np.asarray(art.dof_anchor)[6:]))
        self.anchor = np.asarray(art.dof_anchor, dtype=float)
        hinge_axes = self.axis[6:]
        self._K = np.array([_skew(a) for a in hinge_axes]).reshape(-1, 3, 3)
        self._KK = self._K @ self._K
        self.dof_body = np.asarray(art.dof_body, dtype=int)[6:]
        # hinge chains grouped by length, for batched local rotations: body -> hinges (k = 1..3)
        self._groups = []
        for k in (1, 2, 3):
            bodies = [b for b, ds in enumerate(self.body_dofs) if len(ds) == k]
            if bodies:
                self._groups.append((np.array(bodies), np.array([[d - 6 for d in self.body_dofs[b]]
                                                                  for b in bodies])))
        if any(len(ds) > 3 for ds in self.body_dofs):
            self.has_anchor = True  # the general path handles any chain length
        depth = [0] * nb
        for b in range(1, nb):
            depth[b] = depth[self.parent[b]] + 1
        self._levels = []
        for lv in range(1, max(depth) + 1 if nb > 1 else 1):
            idx = np.array([b for b in range(nb) if depth[b] == lv], dtype=int)
            par = np.array([self.parent[b] for b in idx], dtype=int)
            off = np.array([self.offset[b] for b in idx]).reshape(-1, 3)
            rest = None
            if any(self.rest_rot[b] is not None for b in idx):
                rest = np.array([np.eye(3) if self.rest_rot[b] is None else self.rest_rot[b] for b in idx])
            self._levels.append((idx, par, off, rest))
        self._pre_axis = np.zeros((nv - 6, 3))
        # which dofs move which body: the dofs of the body and of all its ancestors
        moves = np.zeros((nb, nv), dtype=bool)
        for b in range(nb):
            moves[b, :6] = True
            a = b
            while a > 0:
                for d in self.body_dofs[a]:
                    moves[b, d] = True
                a = self.parent[a]
        self.moves = moves
        self.point_body = np.array([int(b) for b, _ in points], dtype=int)
        self.point_local = np.array([np.asarray(p, dtype=float) for _, p in points]).reshape(-1, 3)
        self.dir_body = np.array([int(b) for b, _ in directions], dtype=int)
        self.dir_local = np.array([np.asarray(v, dtype=float) for _, v in directions]).reshape(-1, 3)
        # (nrot, np): whether rotational dof (root angles, then hinges) moves point k
        self.point_mask_T = moves[self.point_body][:, 3:].T.astype(float).copy()
        self.dir_mask_T = moves[self.dir_body][:, 3:].T.astype(float).copy()
        self._mask_all_T = np.concatenate((self.point_mask_T, self.dir_mask_T), axis=1)
        # world (T) and local (L) homogeneous transforms of the bodies; body_R, body_X are views
        self._T = np.tile(np.eye(4), (nb, 1, 1))
        self._L = np.tile(np.eye(4), (nb, 1, 1))
        self._rest_all = np.array([np.eye(3) if r is None else r for r in self.rest_rot])
        self._has_rest = any(r is not None for r in self.rest_rot[1:])
        self._L[:, :3, :3] = self._rest_all
        self._L[1:, :3, 3] = np.array(self.offset[1:]).reshape(-1, 3)
        self._level_index = [(idx, par) for idx, par, _, _ in self._levels]
        self._dof_parent = np.array([self.parent[b] for b in np.asarray(art.dof_body, dtype=int)[6:]],
                                    dtype=int)
        self.body_R = self._T[:, :3, :3]
        self.body_X = self._T[:, :3, 3]
        self.W = np.zeros((nv - 3, 3))  # world axis of every rotational dof (root angles first)
        self.A = np.zeros((nv - 3, 3))  # a world point on it
        self.P = np.zeros((len(points), 3))
        self.D = np.zeros((len(directions), 3))

    def _hinge_local(self, th: np.ndarray):
        """Each body's local rotation (product of its hinges) and each hinge's axis in the
        frame before the body's first hinge."""
        Rh = np.eye(3)[None] + np.sin(th)[:, None, None] * self._K \
            + (1.0 - np.cos(th))[:, None, None] * self._KK
        return Rh

    def evaluate(self, x: np.ndarray, R0: np.ndarray) -> None:
        """FK of pose ``x`` on base root rotation ``R0`` (3, 3); fills P, D, body_R, body_X."""
        x = np.asarray(x, dtype=float)
        ex, ey, ez = (float(v) for v in x[3:6])
        cx, sx = math.cos(ex), math.sin(ex)
        cy, sy = math.cos(ey), math.sin(ey)
        cz, sz = math.cos(ez), math.sin(ez)
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
        Rxy = np.array([[cy, 0.0, sy], [sx * sy, cx, -sx * cy], [-cx * sy, sx, cx * cy]])
        Rxyz = np.array([[cy * cz, -cy * sz, sy],
                         [cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy],
                         [sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy]])
        W, A, R, X = self.W, self.A, self.body_R, self.body_X
        p0 = x[0:3]
        W[0] = (1.0, 0.0, 0.0)
        W[1] = Rx[:, 1]
        W[2] = Rxy[:, 2]
        A[0:3] = p0
        R[0] = Rxyz @ R0
        X[0] = p0
        Rh = self._hinge_local(x[6:])
        parent, offset, rest_rot, body_dofs = self.parent, self.offset, self.rest_rot, self.body_dofs
        if not self.has_anchor:
            # local rotation of each body = (rest rotation) x product of its hinge rotations;
            # hinge k's axis in the body's pre-hinge frame = (product of the hinges before it) @ axis
            L, u = self._L, self._pre_axis
            ax = self.axis[6:]
            for bodies, h in self._groups:
                M = Rh[h[:, 0]]
                u[h[:, 0]] = ax[h[:, 0]]
                for k in range(1, h.shape[1]):
                    u[h[:, k]] = (M @ ax[h[:, k]][:, :, None])[:, :, 0]
                    M = M @ Rh[h[:, k]]
                L[bodies, :3, :3] = self._rest_all[bodies] @ M if self._has_rest else M
            T = self._T  # its root row is R[0], X[0]
            for idx, par in self._level_index:
                T[idx] = T[par] @ L[idx]
            # world axes: R_pre(body) @ pre(hinge) @ axis, R_pre = parent frame @ rest rotation;
            # the anchor is the body origin
            db = self.dof_body
            Rpre = T[self._dof_parent, :3, :3]
            if self._has_rest:
                Rpre = Rpre @ self._rest_all[db]
            W[3:] = (Rpre @ u[:, :, None])[:, :, 0]
            A[3:] = X[db]
        else:
            axis, anchor = self.axis, self.anchor
            for b in range(1, len(parent)):
                pa = parent[b]
                Rp = R[pa]
                xb = X[pa] + Rp @ offset[b]
                Rb = Rp if rest_rot[b] is None else Rp @ rest_rot[b]
                for d in body_dofs[b]:
                    W[d - 3] = Rb @ axis[d]
                    A[d - 3] = xb + Rb @ anchor[d]
                    Rb = Rb @ Rh[d - 6]
                    xb = A[d - 3] - Rb @ anchor[d]
                R[b] = Rb
                X[b] = xb
        pb = self.point_body
        self.P = X[pb] + (R[pb] @ self.point_local[:, :, None])[:, :, 0]
        db = self.dir_body
        self.D = (R[db] @ self.dir_local[:, :, None])[:, :, 0]

    def jacobian(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of the points (np, nv, 3) and directions (nd, nv, 3) of the last
        :meth:`evaluate` with respect to ``x``.  With ``rows`` (point indices), only those points'
        rows are computed; the others are zero."""
        Wr, Ar = self.W, self.A
        P = self.P if rows is None else self.P[rows]
        mask = self.point_mask_T.T if rows is None else self.point_mask_T.T[rows]
        rel = P[:, None, :] - Ar[None, :, :]  # (n, nrot, 3)
        w = np.broadcast_to(Wr[None], rel.shape)
        JPr = _cross(w.reshape(-1, 3), rel.reshape(-1, 3)).reshape(rel.shape)
        JPr *= mask[:, :, None]
        if rows is None:
            JP = np.empty((self.P.shape[0], self.nv, 3))
            JP[:, :3, :] = np.eye(3)[None]
            JP[:, 3:, :] = JPr
        else:
            JP = np.zeros((self.P.shape[0], self.nv, 3))
            JP[rows, :3, :] = np.eye(3)[None]
            JP[rows, 3:, :] = JPr
        wd = np.broadcast_to(Wr[None], (self.D.shape[0],) + Wr.shape).reshape(-1, 3)
        dd = np.broadcast_to(self.D[:, None, :], (self.D.shape[0],) + Wr.shape).reshape(-1, 3)
        JDr = _cross(wd, dd).reshape(self.D.shape[0], -1, 3) * self.dir_mask_T.T[:, :, None]
        JD = np.zeros((self.D.shape[0], self.nv, 3))
        JD[:, 3:, :] = JDr
        return JP, JD

    def gradient(self, GP: np.ndarray, GD: np.ndarray | None = None) -> np.ndarray:
        """Gradient with respect to ``x`` (nv,) of a scalar whose gradients with respect to the
        points of the last :meth:`evaluate` are ``GP`` (np, 3) and to its directions ``GD``
        (nd, 3)."""
        g = np.empty(self.nv)
        g[0:3] = GP.sum(axis=0)
        if GD is not None and len(GD):
            M1 = self._mask_all_T @ _cross(np.concatenate((self.P, self.D)), np.concatenate((GP, GD)))
        else:
            M1 = self.point_mask_T @ _cross(self.P, GP)  # (nrot, 3): sum_k p_k x g_k
        M2 = self.point_mask_T @ GP  # sum_k g_k
        T = M1 - _cross(self.A, M2)
        g[3:] = np.einsum("ni,ni->n", self.W, T)
        return g


def root_matrix(x: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """The root rotation matrix of pose ``x`` on base rotation ``R0``."""
    return rotation_xyz(np.asarray(x[3:6], dtype=float)) @ R0
