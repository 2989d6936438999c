"""A stand-in retargeter used by ``diffwalk imitate`` until ``diffwalk.motion.retarget`` lands.

It fits the character's generalized coordinates to the clip's joint positions frame by frame
(inverse kinematics by least squares, joint limits as bounds), after scaling the clip by the
ratio of leg lengths:

- markers: every character body whose name is a canonical joint (or an alias such as the Y
  Bot's ``spine1``/``spine3``) is matched, at its frame origin (= its joint), to the clip
  joint of that canonical name (``diffwalk.motion.convention``); the toe markers are the
  front of the sole; the head top is matched when the clip has an end site above the head;
- a small pull toward the previous frame's solution and toward zero for coordinates the
  markers do not determine (the walker's spine when the clip has none, foot roll);
- the whole motion is shifted vertically so that the feet touch the ground in stance.

``retarget_clip(clip, art)`` returns a :class:`~diffwalk.motion.reference.Reference` at the
clip's frame rate (resampled to at most 60 fps). :func:`diffwalk.learn.reference.load_reference`
uses the real ``diffwalk.motion.retarget.retarget`` whenever it is importable, this only
otherwise.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..character import Articulation, forward_kinematics
from ..character.articulation import GEOM_BOX, quat_to_matrix
from ..motion.clip import Clip
from ..motion.convention import canonical_joints
from ..motion.errors import MotionError
from ..motion.reference import Reference

ALIASES = {"spine1": "spine", "spine3": "chest"}
"""character body name -> canonical joint, where they differ (the Y Bot)"""
MARKER_WEIGHT = {"hips": 2.0, "thigh_l": 2.0, "thigh_r": 2.0, "foot_l": 2.0, "foot_r": 2.0,
                 "toe_l": 1.0, "toe_r": 1.0, "shin_l": 1.5, "shin_r": 1.5}
MAX_FPS = 60.0


def _sole_points(art: Articulation, body: int) -> np.ndarray:
    """corners of the lowest face of the body's boxes, in the body frame, (n, 3)"""
    pts = []
    for g in range(art.geom_count):
        if int(art.geom_body[g]) != body or int(art.geom_type[g]) != GEOM_BOX:
            continue
        R = quat_to_matrix(art.geom_quat[g])
        h = art.geom_size[g]
        for sx in (-1, 1):
            for sy in (-1, 1):
                pts.append(art.geom_pos[g] + R @ (h * np.array([sx, sy, -1.0])))
    return np.array(pts).reshape(-1, 3)


def _toe_point(art: Articulation, foot: int) -> np.ndarray:
    sole = _sole_points(art, foot)
    if len(sole) == 0:
        return np.zeros(3)
    front = sole[sole[:, 0] >= sole[:, 0].max() - 1e-9]
    return front.mean(0)


def _contact_points_world(art: Articulation, q: np.ndarray, bodies: list[int]) -> np.ndarray:
    """lowest point height of each given body per frame, (T, len(bodies))"""
    from ..sim.model import contact_points

    cb, cl, cr = contact_points(art)
    pos, rot = forward_kinematics(art, q)
    out = np.zeros((len(q), len(bodies)))
    for k, b in enumerate(bodies):
        sel = cb == b
        if not np.any(sel):
            out[:, k] = pos[:, b, 2]
            continue
        w = pos[:, b, None, :] + np.einsum("tij,pj->tpi", rot[:, b], cl[sel])
        out[:, k] = (w[..., 2] - cr[sel][None]).min(1)
    return out


def _hinge_bounds(art: Articulation) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(art.dof_lower[6:], dtype=float)
    hi = np.asarray(art.dof_upper[6:], dtype=float)
    return lo, hi


def _x_to_q(x: np.ndarray) -> np.ndarray:
    """[root pos, root rotvec, hinges] (..., 6 + nh) -> q (..., 7 + nh)"""
    x = np.atleast_2d(x)
    quat = Rotation.from_rotvec(x[:, 3:6]).as_quat()  # (x, y, z, w)
    return np.concatenate([x[:, :3], quat, x[:, 6:]], axis=1)


def retarget_clip(clip: Clip, art: Articulation, *, source: str | None = None) -> Reference:
    """Fit ``art``'s coordinates to ``clip`` (see the module docstring)."""
    where = source or clip.source or "clip"
    if clip.fps > MAX_FPS + 1e-6:
        clip = clip.resample(MAX_FPS)
    cmap = canonical_joints(clip.joint_names)
    if not cmap:
        raise MotionError(f"{where}: unknown skeleton convention; cannot map its joints to {art.name}")
    wpos = clip.world_positions()  # (T, nj, 3)
    T = clip.frame_count

    def clip_joint(canon):
        n = cmap.get(canon)
        return None if n is None else clip.joint_index(n)

    # scale: leg length of the character over the clip's
    def leg_len_char(side):
        pos, _ = forward_kinematics(art, art.rest_q())
        t, s, f = (art.body_index(f"{p}_{side}") for p in ("thigh", "shin", "foot"))
        return np.linalg.norm(pos[s] - pos[t]) + np.linalg.norm(pos[f] - pos[s])

    legs = []
    for side in ("l", "r"):
        j = [clip_joint(f"{p}_{side}") for p in ("thigh", "shin", "foot")]
        if None in j:
            raise MotionError(f"{where}: the clip has no {side} leg (thigh, shin, foot) to retarget")
        legs.append((np.linalg.norm(wpos[:, j[1]] - wpos[:, j[0]], axis=-1)
                     + np.linalg.norm(wpos[:, j[2]] - wpos[:, j[1]], axis=-1)).mean())
    scale = np.mean([leg_len_char("l"), leg_len_char("r")]) / np.mean(legs)

    # markers: (body, point in the body frame, clip joint, weight)
    markers = []
    for b, name in enumerate(art.body_names):
        canon = ALIASES.get(name, name)
        j = clip_joint(canon)
        if j is None:
            continue
        if canon.startswith("toe") and art.body_parent[b] >= 0 and art.body_names[art.body_parent[b]].startswith("foot"):
            # a toe body: its origin is the ball of the foot; the clip's toe may be a tip
            markers.append((b, np.zeros(3), j, 0.5))
        else:
            markers.append((b, np.zeros(3), j, MARKER_WEIGHT.get(name, 1.0)))
    for side in ("l", "r"):
        foot = art.body_index(f"foot_{side}")
        has_toe_body = f"toe_{side}" in art.body_names
        j = clip_joint(f"toe_{side}")
        if j is not None and not has_toe_body:
            markers.append((foot, _toe_point(art, foot), j, 1.0))
    mb = np.array([m[0] for m in markers])
    mp = np.array([m[1] for m in markers])
    mj = np.array([m[2] for m in markers])
    mw = np.sqrt(np.array([m[3] for m in markers]))[:, None]
    target = scale * wpos[:, mj]  # (T, nm, 3)

    nh = art.hinge_count
    lo, hi = _hinge_bounds(art)
    lo_x = np.concatenate([np.full(6, -np.inf), lo])
    hi_x = np.concatenate([np.full(6, np.inf), hi])
    reg_zero = 0.05
    reg_prev = 0.1

    def markers_of(x):
        q = _x_to_q(x)
        pos, rot = forward_kinematics(art, q)
        return pos[:, mb] + np.einsum("nmij,mj->nmi", rot[:, mb], mp)

    def residual_batch(X, tgt, prev):
        m = markers_of(X)  # (n, nm, 3)
        r = [(mw[None] * (m - tgt[None])).reshape(len(X), -1), reg_zero * X[:, 6:]]
        if prev is not None:
            r.append(reg_prev * (X - prev[None]))
        return np.concatenate(r, axis=1)

    def solve(tgt, x0, prev):
        eps = 1e-6

        def fun(x):
            return residual_batch(x[None], tgt, prev)[0]

        def jac(x):
            X = np.concatenate([x[None], x[None] + eps * np.eye(len(x))], 0)
            R = residual_batch(X, tgt, prev)
            return (R[1:] - R[:1]).T / eps

        x0 = np.clip(x0, np.where(np.isfinite(lo_x), lo_x + 1e-9, -np.inf), np.where(np.isfinite(hi_x), hi_x - 1e-9, np.inf))
        return least_squares(fun, x0, jac=jac, bounds=(lo_x, hi_x), method="trf", max_nfev=50, xtol=1e-8).x

    # initial guess: root at the clip root, facing the clip's heading
    hips_j = clip_joint("hips")
    tl, tr = clip_joint("thigh_l"), clip_joint("thigh_r")
    left = wpos[0, tl] - wpos[0, tr]
    yaw = np.arctan2(left[1], left[0]) - np.pi / 2
    x = np.zeros(6 + nh)
    x[:3] = scale * wpos[0, hips_j]
    x[3:6] = np.array([0, 0, yaw])
    xs = []
    prev = None
    for t in range(T):
        x = solve(target[t], x, prev)
        prev = x.copy()
        xs.append(x)
    X = np.array(xs)
    # continuous rotation vectors -> quaternions with a consistent sign
    q = _x_to_q(X)
    for t in range(1, T):
        if np.dot(q[t, 3:7], q[t - 1, 3:7]) < 0:
            q[t, 3:7] *= -1
    feet = [art.body_index("foot_l"), art.body_index("foot_r")]
    low = _contact_points_world(art, q, feet)
    q[:, 2] -= np.percentile(low.min(1), 10)
    low = _contact_points_world(art, q, feet)
    pos, _ = forward_kinematics(art, q)
    fit = np.linalg.norm(markers_of(X) - target, axis=-1)
    dt = 1.0 / clip.fps
    qd = np.zeros((T, art.dof_count))
    qd[:, :3] = np.gradient(q[:, :3], dt, axis=0)
    qd[:, 6:] = np.gradient(q[:, 7:], dt, axis=0)
    rot = Rotation.from_quat(q[:, 3:7])
    rv = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt  # body-frame angular velocity
    qd[:-1, 3:6] = rv
    qd[-1, 3:6] = rv[-1]
    return Reference(
        character=art.name, q=q, qd=qd, body_pos=pos, contacts=low < 0.02,
        contact_bodies=("foot_l", "foot_r"), fps=clip.fps, loop=True, source=where,
        info={"retargeter": "diffwalk.learn.interim_retarget", "scale": float(scale),
              "marker_error_mean_m": float(fit.mean()), "marker_error_max_m": float(fit.max())},
    )
