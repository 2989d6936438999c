"""The physics pass on the clip's own skeleton: the simulated motion retargeted back onto the
input clip's skeleton (``motion_source.bvh``), and foot contact measured on that skeleton.

How a simulated pose becomes a pose of the clip's skeleton (every frame; the clip's joint
names, parents, offsets, channel layout and frame rate are kept):

1. **Joint frames.**  Every clip joint that the retarget mapped to a character part (hips,
   spine, chest, neck, head, thighs, shins, feet, toes, arms; :func:`~diffwalk.motion.retarget.
   resolve_maps`) gets the simulated part's world rotation times a constant alignment ``C_j``:
   the mean over the clip of the rotation from the part's frame in the *reference* (the clip
   retargeted to the character) to the clip joint's frame at the same time.  Where the
   simulation follows the reference exactly, the mapped joints turn as the clip's did.
   Joints that no part drives (fingers, extra spine or neck joints, toes the character has
   not) keep the clip's own local rotation at the same phase of the cycle that the
   simulation performs.
2. **Root.**  The clip's world is the character's scaled back: ``x_clip = (x_char - d) / s``
   with ``s`` the retarget's leg-length scale and ``d`` the mean offset between the
   reference's mid-hip point and the scaled clip's (the retarget's floor shift).  The root's
   translation puts the clip's mid-hip point (between its hip joints) where the simulated one
   maps to.
3. **Feet.**  Per leg a two-bone IK (knee bent in its own plane, then the hip swung) puts the
   clip's ankle joint exactly where the simulated ankle maps to (clamped to the leg's reach),
   and the foot joint takes the simulated foot's rotation (step 1).  So a foot that stands
   still in the simulation stands still on the clip's skeleton, and the sole touches the floor
   where the simulated sole does; the ankle target is raised by the depth that the simulated
   foot's contact spheres are pressed into the ground (the simulator's ground is a soft
   penalty spring, 1e5 N/m: a standing walker's foot sinks a few millimetres into it), so that
   the clip's sole rests on the floor instead of in it (``lift``; the metrics report the
   simulated depth too).
4. **Foot lock.**  The simulated foot slides a little for a frame or two at heel strike and
   toe-off (a soft ground with friction). Where a foot is in contact in two consecutive frames
   of the carried motion, its ankle target is moved horizontally by what its lowest contact
   sphere moved since the frame before, accumulated over the contact, so that the standing
   foot stays where it was; after lift-off that offset returns to zero within about 0.1 s
   (:func:`lock_offsets`; at most 3 cm, and ``lock_max_m`` reports the largest used).

Time: the simulation performs the looped cycle of the clip from its start
(:mod:`diffwalk.learn.playback`); frame ``k`` of the output is simulated time ``k / fps`` (the
clip's frame rate), for as many frames as the clip has (fewer if the simulation is shorter); a
whole clip (``once``, played once and its last pose held) maps time to its frames directly.

Foot contact on a skeleton (:func:`foot_contact`), the same for the input clip and the output:
each foot joint carries the contact spheres of the character's foot (and toes) it was mapped
to, scaled by ``1 / s`` and turned by ``C_foot`` into the joint's frame (the sole that the
simulation stands on, attached to the clip's foot); the floor is the simulated ground mapped
to the clip (``z = -d_z / s``).  A foot is in contact in a frame where its lowest sphere is
within ``contact_height`` (2 cm) of the floor.  **Foot skate**: for each foot in contact in
two consecutive frames, the horizontal displacement between them of the sphere that is lowest
in the second, where that displacement is below ``contact_speed`` (0.5 m/s) times the frame
time (a swing foot passing low over the floor is not standing); ``mean`` and ``max`` [m per
frame] and ``mean_m_s`` (the mean times the frame rate).  **Penetration**: the deepest any
sphere goes below the floor (``max``), and the mean over frames and feet of the depth
(``mean``).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from ..character import Articulation
from ..character.articulation import contact_points, forward_kinematics
from .axes import file_to_world
from .clip import Clip
from .clip import forward_kinematics as clip_fk
from .errors import MotionError
from .rotations import (quat_change_basis, quat_conj, quat_from_matrix, quat_mul, quat_normalize, quat_rotate,
                        quat_to_euler)

CONTACT_HEIGHT_M = 0.02
"""a foot is in contact where its lowest sphere is within this of the floor [m] ..."""
CONTACT_SPEED_M_S = 0.5
"""... and moves horizontally slower than this [m/s] (a swing foot passing low over the floor
is no contact)"""


# ------------------------------------------------------------------------------ quaternions


def _qmean(q: np.ndarray) -> np.ndarray:
    """mean of unit quaternions (T, 4): sign-aligned to the first, summed, normalised"""
    q = q * np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    m = q.sum(axis=0)
    return m / np.linalg.norm(m)


def _nlerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    return quat_normalize((1.0 - w) * a + w * b)


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    q = np.zeros(axis.shape[:-1] + (4,))
    q[..., :3] = np.sin(0.5 * angle)[..., None] * axis
    q[..., 3] = np.cos(0.5 * angle)
    return q


def _arc(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """the shortest rotation taking directions u onto v (..., 3) -> (..., 4)"""
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    q = np.zeros(u.shape[:-1] + (4,))
    q[..., :3] = np.cross(u, v)
    q[..., 3] = 1.0 + np.sum(u * v, axis=-1)
    flip = q[..., 3] < 1e-9  # opposite: any perpendicular axis
    if np.any(flip):
        perp = np.cross(u[flip], np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[bad] = np.cross(u[flip][bad], np.array([0.0, 1.0, 0.0]))
        q[flip, :3] = perp
        q[flip, 3] = 0.0
    return quat_normalize(q)


def _fk(parents, L, T):
    return clip_fk(parents, L, T)


# ------------------------------------------------------------------------------------ mapping


def _time_to_clip_frame(t: np.ndarray, hz: float, cycle_frames: int, cycle: tuple[int, int], ref_fps: float,
                        clip_fps: float, once: bool = False) -> np.ndarray:
    """fractional clip frame at the same phase of the looped cycle as simulated time t [s]
    (``once``: of the whole clip played once, its last frame held after its end)"""
    u = t * hz
    if once:
        phase = np.clip(u / max(cycle_frames - 1, 1), 0.0, 1.0)
    else:
        phase = np.mod(u, cycle_frames) / cycle_frames
    ref_frame = cycle[0] + phase * (cycle[1] - cycle[0])
    return ref_frame / ref_fps * clip_fps


def _interp_clip(clip: Clip, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """local rotations and translations of ``clip`` at fractional frames ``f``"""
    f = np.clip(f, 0.0, clip.frame_count - 1)
    i0 = np.minimum(np.floor(f).astype(int), max(clip.frame_count - 2, 0))
    i1 = np.minimum(i0 + 1, clip.frame_count - 1)
    w = (f - i0)[:, None, None]
    rot = _nlerp(clip.local_rot[i0], clip.local_rot[i1], w)
    pos = (1.0 - w) * clip.local_pos[i0] + w * clip.local_pos[i1]
    return rot, pos


class SourceMap:
    """What carries the character's motion onto the clip's skeleton: the joint pairs, their
    alignments, the world map and the feet."""

    def __init__(self, clip: Clip, art: Articulation, ref):
        from .retarget import resolve_maps

        self.clip, self.art = clip, art
        _, cidx, parts = resolve_maps(clip, art)
        src = clip if abs(clip.fps - ref.fps) < 1e-9 else clip.resample(ref.fps)
        T = min(src.frame_count, len(ref.q))
        Qc, Pc = clip_fk(src.parents, src.local_rot[:T], src.local_pos[:T])
        Pr, Rr = forward_kinematics(art, np.asarray(ref.q[:T], dtype=float))
        qr = quat_from_matrix(Rr)  # (T, nb, 4)
        self.pairs: dict[int, int] = {}  # clip joint -> body
        self.canonical = {}
        for c, j in cidx.items():
            if c in parts and not clip.end_sites[j] and j not in self.pairs:
                self.pairs[j] = parts[c]
                self.canonical[c] = j
        self.align = {j: _qmean(quat_mul(quat_conj(qr[:, b]), Qc[:, j])) for j, b in self.pairs.items()}
        self.scale = float(ref.info.get("scale", 1.0)) if getattr(ref, "info", None) else 1.0
        self.hips = {s: (cidx[f"thigh_{s}"], parts[f"thigh_{s}"]) for s in "lr"}
        mid_char = 0.5 * (Pr[:, self.hips["l"][1]] + Pr[:, self.hips["r"][1]])
        mid_clip = 0.5 * (Pc[:, self.hips["l"][0]] + Pc[:, self.hips["r"][0]])
        self.offset = (mid_char - self.scale * mid_clip).mean(axis=0)
        self.floor_z = float(-self.offset[2] / self.scale)
        self.legs = {s: (cidx[f"thigh_{s}"], cidx[f"shin_{s}"], cidx[f"foot_{s}"], parts[f"shin_{s}"],
                         parts[f"foot_{s}"]) for s in "lr"}
        # the character's foot contact spheres, in the clip foot joint's frame, clip scale
        cb, cl, cr = contact_points(art)
        q_rest = art.rest_q()
        Xr, Rrest = forward_kinematics(art, q_rest)
        self.feet, self.sim_spheres = {}, {}
        for s in "lr":
            foot_b = parts[f"foot_{s}"]
            group = _subtree(art.body_parent, foot_b)
            ids = [i for i in range(len(cb)) if int(cb[i]) in group]
            if not ids:
                raise MotionError(f"{art.name}: part {art.body_names[foot_b]} has no contact shape")
            # points in the foot body's frame (toes at their rest pose)
            pf = np.stack([Rrest[foot_b].T @ (Xr[cb[i]] + Rrest[cb[i]] @ cl[i] - Xr[foot_b]) for i in ids])
            self.sim_spheres[s] = (np.asarray(cb[ids], dtype=int), np.asarray(cl[ids], dtype=float),
                                   np.asarray(cr[ids], dtype=float))
            j = cidx[f"foot_{s}"]
            local = quat_rotate(quat_conj(self.align[j]), pf / self.scale)
            self.feet[s] = (j, local, np.asarray(cr[ids], dtype=float) / self.scale)

    def sim_depth(self, P: np.ndarray, q: np.ndarray, side: str) -> np.ndarray:
        """how deep the simulated foot (and toes) of ``side`` is pressed into the ground per frame
        [m, the character's], from body positions (T, nb, 3) and orientations (T, nb, 4)"""
        cb, cl, cr = self.sim_spheres[side]
        z = (P[:, cb] + quat_rotate(q[:, cb], cl[None]))[..., 2] - cr[None]
        return np.maximum(0.0, -z.min(axis=1))

    def to_clip(self, x: np.ndarray) -> np.ndarray:
        return (x - self.offset) / self.scale


def _subtree(parents, root: int) -> set[int]:
    out = {root}
    for j in range(root + 1, len(parents)):
        if int(parents[j]) in out:
            out.add(j)
    return out


def source_motion(clip: Clip, art: Articulation, ref, q_sim: np.ndarray, hz: float, *, cycle: tuple[int, int],
                  cycle_frames: int, smap: SourceMap | None = None, lift: bool = True, once: bool = False,
                  foot_lock: bool = False, ankle_offset: dict | None = None) -> tuple[Clip, SourceMap]:
    """The simulated motion ``q_sim`` (nf, nq) at ``hz`` on the skeleton of ``clip`` (module
    docstring). ``ref``: the reference the run tracked (the clip on the character); ``cycle``
    and ``cycle_frames``: the playback's cycle (reference frames) and its length in physics
    steps; ``lift``: raise each ankle target by the depth its simulated foot's contact spheres
    are pressed into the soft ground (step 3); ``foot_lock``: step 4 (``lock_offsets``);
    ``ankle_offset``: per side ("l", "r") an offset (M, 3) added to the ankle targets. Returns
    the clip and the map used."""
    if foot_lock:
        first, sm = source_motion(clip, art, ref, q_sim, hz, cycle=cycle, cycle_frames=cycle_frames, smap=smap,
                                  lift=lift, once=once)
        return source_motion(clip, art, ref, q_sim, hz, cycle=cycle, cycle_frames=cycle_frames, smap=sm, lift=lift,
                             once=once, ankle_offset=lock_offsets(first, sm))
    sm = smap or SourceMap(clip, art, ref)
    q_sim = np.atleast_2d(np.asarray(q_sim, dtype=float))
    nf = len(q_sim)
    M = min(clip.frame_count, int(math.floor((nf - 1) / hz * clip.fps + 1e-9)) + 1)
    t = np.arange(M) / clip.fps
    # simulated body frames at the output times
    Ps, Rs = forward_kinematics(art, q_sim)
    qs = quat_from_matrix(Rs)
    u = t * hz
    i0 = np.minimum(np.floor(u).astype(int), nf - 1)
    i1 = np.minimum(i0 + 1, nf - 1)
    w = (u - i0)[:, None, None]
    P_sim = (1.0 - w) * Ps[i0] + w * Ps[i1]
    q_simb = _nlerp(qs[i0], qs[i1], w)
    # the clip's own local motion at the same phase
    f_in = _time_to_clip_frame(t, hz, cycle_frames, cycle, ref.fps, clip.fps, once)
    L, Tl = _interp_clip(clip, f_in)
    L, Tl = L.copy(), Tl.copy()
    parents = clip.parents
    nj = clip.joint_count
    target_world = {j: quat_mul(q_simb[:, b], sm.align[j]) for j, b in sm.pairs.items()}
    # 1. joint frames, top down
    W = np.zeros((M, nj, 4))
    for j in range(nj):
        p = int(parents[j])
        if j in target_world:
            W[:, j] = target_world[j]
            L[:, j] = W[:, j] if p < 0 else quat_mul(quat_conj(W[:, p]), W[:, j])
        else:
            W[:, j] = L[:, j] if p < 0 else quat_mul(W[:, p], L[:, j])
    # 2. root: the mid-hip point where the simulated one maps to
    Tl[:, 0] = 0.0
    _, P = _fk(parents, L, Tl)
    hl, hr = sm.hips["l"], sm.hips["r"]
    mid_target = sm.to_clip(0.5 * (P_sim[:, hl[1]] + P_sim[:, hr[1]]))
    Tl[:, 0] = mid_target - 0.5 * (P[:, hl[0]] + P[:, hr[0]])
    # 3. legs: two-bone IK to the simulated ankle, then the foot's own rotation
    for s in "lr":
        jt, js, jf, b_shin, b_foot = sm.legs[s]
        target = sm.to_clip(P_sim[:, b_foot])
        if lift:
            target[:, 2] += sm.sim_depth(P_sim, q_simb, s) / sm.scale
        if ankle_offset is not None:
            target = target + ankle_offset[s][:M]
        W, P = _fk(parents, L, Tl)
        H, K, A = P[:, jt], P[:, js], P[:, jf]
        uu, vv = H - K, A - K
        a, b = np.linalg.norm(uu, axis=-1), np.linalg.norm(vv, axis=-1)
        n = np.cross(uu, vv)
        nn = np.linalg.norm(n, axis=-1)
        # the simulated knee's bend plane where the clip's leg is straight
        hs = P_sim[:, sm.hips[s][1]] - P_sim[:, b_shin]
        fs = P_sim[:, b_foot] - P_sim[:, b_shin]
        n_sim = np.cross(hs, fs)
        fallback = quat_rotate(W[:, jt], np.array([1.0, 0.0, 0.0]))
        n_sim = np.where(np.linalg.norm(n_sim, axis=-1, keepdims=True) > 1e-9, n_sim, fallback)
        n = np.where((nn > 1e-6 * np.maximum(a * b, 1e-12))[:, None], n, n_sim)
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        theta = np.arctan2(np.sum(np.cross(uu, vv) * n, axis=-1), np.sum(uu * vv, axis=-1))
        c = np.linalg.norm(target - H, axis=-1)
        c = np.clip(c, np.abs(a - b) + 1e-7, a + b - 1e-7)
        want = np.arccos(np.clip((a * a + b * b - c * c) / np.maximum(2.0 * a * b, 1e-12), -1.0, 1.0))
        want = np.where(theta < 0, -want, want)
        bend = _axis_angle(n, want - theta)
        ps = int(parents[js])
        W_shin = quat_mul(bend, W[:, js])
        L[:, js] = quat_mul(quat_conj(W[:, ps]), W_shin)
        W, P = _fk(parents, L, Tl)
        swing = _arc(P[:, jf] - P[:, jt], target - P[:, jt])
        pt = int(parents[jt])
        W_thigh = quat_mul(swing, W[:, jt])
        L[:, jt] = W_thigh if pt < 0 else quat_mul(quat_conj(W[:, pt]), W_thigh)
        W, P = _fk(parents, L, Tl)
        pf = int(parents[jf])
        L[:, jf] = quat_mul(quat_conj(W[:, pf]), target_world[jf])
    out = Clip(joint_names=clip.joint_names, parents=clip.parents, offsets=clip.offsets, local_rot=L, local_pos=Tl,
               fps=clip.fps, source=f"{clip.source} (physics pass)", units_scale=clip.units_scale,
               up_axis=clip.up_axis, end_sites=clip.end_sites)
    return out, sm


# ------------------------------------------------------------------------------------ foot lock

LOCK_RELEASE_S = 0.05
"""the time constant [s] with which a foot's lock offset returns to zero once it lifts"""
LOCK_MAX_M = 0.03
"""the largest horizontal offset [m] by which a lock moves a foot away from the simulated one"""


def _foot_points(clip: Clip, smap: SourceMap, side: str, frames=None) -> tuple[np.ndarray, np.ndarray]:
    """(T, n, 3) world positions of a foot's contact spheres and (T, n) their heights above the
    floor (the lowest point of each sphere); ``frames``: the clip's (world rotations, world
    positions) if the caller has them"""
    W, P = frames if frames is not None else (clip.world_rotations(), clip.world_positions())
    j, local, radius = smap.feet[side]
    pts = P[:, j, None] + quat_rotate(W[:, j, None], local[None])
    return pts, pts[..., 2] - radius[None] - smap.floor_z


def _stance(clip: Clip, smap: SourceMap, contact_height: float, contact_speed: float) -> dict:
    """per foot ("l", "r"): ``h`` (T, n) heights of its contact spheres above the floor, ``step``
    (T, 2) the horizontal move since frame f - 1 of the sphere lowest at f (0 at f = 0), and
    ``held`` (T,) the frames where the foot stands: in contact there and the frame before, and
    that move slower than ``contact_speed`` (the skate's frames, see the module docstring)"""
    frames = clip.world_rotations(), clip.world_positions()
    out = {}
    for s in "lr":
        pts, h = _foot_points(clip, smap, s, frames)
        lowest = np.argmin(h, axis=1)
        step = np.zeros((len(h), 2))
        if len(h) > 1:
            k = np.arange(1, len(h))
            step[1:] = pts[k, lowest[1:], :2] - pts[k - 1, lowest[1:], :2]
        on = h.min(axis=1) < contact_height
        held = np.zeros(len(h), dtype=bool)
        held[1:] = on[1:] & on[:-1] & (np.linalg.norm(step[1:], axis=-1) * clip.fps < contact_speed)
        out[s] = {"h": h, "step": step, "held": held, "on": on}
    return out


def lock_offsets(clip: Clip, smap: SourceMap, contact_height: float = CONTACT_HEIGHT_M,
                 contact_speed: float = CONTACT_SPEED_M_S, release_s: float = LOCK_RELEASE_S,
                 max_m: float = LOCK_MAX_M) -> dict:
    """Step 4, foot locking: per foot a horizontal offset (T, 3) of the ankle target that holds
    a standing foot still. Where the foot is in contact in two consecutive frames (as
    ``foot_contact`` counts skate), the offset takes away the horizontal move of its lowest
    sphere since the frame before (it accumulates over the contact, so that sphere stays where
    it was; a heel-to-toe roll moves the lock to the new lowest sphere where it is); once the
    foot lifts, the offset returns to zero with the time constant ``release_s``. It is clipped
    to ``max_m``: a foot that really slides keeps the simulation's slide beyond that."""
    out = {}
    decay = math.exp(-1.0 / max(release_s * clip.fps, 1e-9))
    for s, st in _stance(clip, smap, contact_height, contact_speed).items():
        c = np.zeros((len(st["h"]), 3))
        for f in range(1, len(c)):  # sequential: each frame's offset builds on the last
            if st["held"][f]:
                c[f, :2] = c[f - 1, :2] - st["step"][f]
                n = np.linalg.norm(c[f, :2])
                if n > max_m:
                    c[f, :2] *= max_m / n
            else:
                c[f, :2] = c[f - 1, :2] * decay
        out[s] = c
    return out


# ------------------------------------------------------------------------------------ metrics


def foot_contact(clip: Clip, smap: SourceMap, contact_height: float = CONTACT_HEIGHT_M,
                 contact_speed: float = CONTACT_SPEED_M_S) -> dict:
    """foot skate and ground penetration of ``clip`` (on the skeleton ``smap`` was made for),
    as the module docstring defines them"""
    skate, depth_mean, contact_frames = [], [], 0
    deepest = 0.0
    for st in _stance(clip, smap, contact_height, contact_speed).values():
        low = st["h"].min(axis=1)
        deepest = max(deepest, float(max(0.0, -low.min())))
        depth_mean.append(np.maximum(0.0, -low))
        contact_frames += int(st["on"].sum())
        skate.extend(np.linalg.norm(st["step"][st["held"]], axis=-1).tolist())
    sk = np.array(skate) if skate else np.zeros(0)
    return {"foot_skate_m": {"mean": float(sk.mean()) if len(sk) else 0.0, "max": float(sk.max()) if len(sk) else 0.0,
                             "mean_m_s": float(sk.mean() * clip.fps) if len(sk) else 0.0, "foot_frames": int(len(sk))},
            "penetration_m": {"max": deepest, "mean": float(np.mean(np.concatenate(depth_mean)))},
            "contact_frames": contact_frames, "frames": int(clip.frame_count), "fps": float(clip.fps),
            "floor_z_m": smap.floor_z, "contact_height_m": float(contact_height),
            "contact_speed_m_s": float(contact_speed)}


# ------------------------------------------------------------------------------------ writing


def _bvh_layout(path: Path):
    """(the text before MOTION, the nodes with their channels, the frame time as written)"""
    from .bvh import _Tokens, _parse_joint, _read_lines

    lines = _read_lines(path)
    tok = _Tokens(lines, str(path))
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    nodes = []
    _parse_joint(tok, nodes, -1, {})
    text = "\n".join(lines)
    m = re.search(r"\bMOTION\b", text)
    ft = re.search(r"Frame\s+Time:\s*(\S+)", text[m.end():])
    if m is None or ft is None:
        raise MotionError(f"{path}: no MOTION section")
    return text[:m.start()].rstrip("\n\r\t ") + "\n", nodes, ft.group(1)


def write_bvh_like(template: str | os.PathLike, clip: Clip, path: str | os.PathLike) -> Path:
    """Write ``clip`` (on the skeleton of the BVH file ``template``, read by
    :func:`~diffwalk.motion.bvh.read_bvh`) as a BVH file whose hierarchy is the template's, text
    for text (joint names, offsets, channels and their order per joint), with the template's
    frame time, units and up axis; atomically."""
    from .bvh import _write_atomically

    template, path = Path(template), Path(path)
    head, nodes, frame_time = _bvh_layout(template)
    if len(nodes) != clip.joint_count:
        raise MotionError(f"{template}: {len(nodes)} joints, the clip has {clip.joint_count}")
    m = file_to_world(clip.up_axis)
    scale = clip.units_scale
    rot = quat_change_basis(clip.local_rot, m.T)
    pos = clip.local_pos @ m / scale
    pos_dec = max(0, math.ceil(math.log10(scale / 1e-8) - 1e-9))
    cols, decs = [], []
    for j, node in enumerate(nodes):
        if node.end_site:
            continue
        axes = "".join(a for k, a in node.channels if k == "rot")
        angles = None
        if axes:
            full = axes + "".join(a for a in "XYZ" if a not in axes)
            angles = np.degrees(quat_to_euler(rot[:, j], full))
        k_rot = 0
        for kind, a in node.channels:
            if kind == "pos":
                cols.append(pos[:, j, a])
                decs.append(pos_dec)
            else:
                cols.append(angles[:, k_rot])
                decs.append(6)
                k_rot += 1
    table = np.stack(cols, axis=1)
    rows = [" ".join(f"{round(float(v), d) + 0.0:.{d}f}" for v, d in zip(r, decs)) for r in table]
    text = head + "MOTION\n" + f"Frames: {clip.frame_count}\n" + f"Frame Time: {frame_time}\n" + "\n".join(rows) + "\n"
    _write_atomically(path, text)
    return path


def write_source_bvh(clip_path: str | os.PathLike, art: Articulation, ref, q_sim: np.ndarray, hz: float,
                     path: str | os.PathLike, *, cycle: tuple[int, int], cycle_frames: int,
                     once: bool = False) -> dict:
    """Read the input clip again, carry ``q_sim`` onto its skeleton, write it to ``path`` in the
    input's own layout and return the metrics: ``input`` and ``output`` foot contact on that
    skeleton (the whole input clip), ``output_without_lift`` (the same carried without step 3's
    lift and step 4's lock: the simulated feet as deep in the soft ground as they were),
    ``output_without_lock`` (lifted, not locked), ``lock_max_m`` (the largest horizontal offset
    step 4 gave a foot), the ratio of the output's and the input's skates, frames, and the map."""
    from .bvh import read_bvh

    clip_path = Path(clip_path)
    if clip_path.suffix.lower() != ".bvh":
        raise MotionError(f"{clip_path}: the physics pass on the clip's skeleton needs a BVH clip")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clip = read_bvh(clip_path)
    kw = dict(cycle=cycle, cycle_frames=cycle_frames, once=once)
    unlocked, sm = source_motion(clip, art, ref, q_sim, hz, **kw)
    offsets = lock_offsets(unlocked, sm)
    out, _ = source_motion(clip, art, ref, q_sim, hz, smap=sm, ankle_offset=offsets, **kw)
    write_bvh_like(clip_path, out, path)
    m_in = foot_contact(clip, sm)
    m_out = foot_contact(out, sm)
    unlifted, _ = source_motion(clip, art, ref, q_sim, hz, smap=sm, lift=False, **kw)
    m_sim = foot_contact(unlifted, sm)  # the simulated feet as they are, pressed into the soft ground
    m_unlocked = foot_contact(unlocked, sm)  # lifted, not locked
    ratio = (m_out["foot_skate_m"]["mean"] / m_in["foot_skate_m"]["mean"]) if m_in["foot_skate_m"]["mean"] > 0 else None
    lock = max(float(np.linalg.norm(o[:, :2], axis=-1).max()) if len(o) else 0.0 for o in offsets.values())
    return {"file": Path(path).name, "frames": out.frame_count, "fps": out.fps, "input": m_in, "output": m_out,
            "output_without_lift": m_sim, "output_without_lock": m_unlocked, "lock_max_m": lock,
            "skate_output_over_input": ratio, "scale": sm.scale,
            "floor_z_m": sm.floor_z, "mapped_joints": {c: clip.joint_names[j] for c, j in sorted(sm.canonical.items())}}
