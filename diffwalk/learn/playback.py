"""Playback of a Reference at the physics rate, as torch tables: looped, or the whole clip once.

A reference clip is one cycle of ``T`` frames whose last frame is taken to coincide with the
first frame of the next cycle (DeepMimic's convention for its looping walk: the period is
``(T - 1) / fps``). Mocap cycles never close exactly (``mocap/README.md``: the walk's last
frame differs from its first by 7 degrees at the root and 29 at a shoulder), so the seam is
blended: the mismatch of every coordinate but the horizontal root position -- hinge angles,
root height, root tilt and heading -- is spread linearly over the cycle, which makes the
looped motion continuous. Playback then repeats the blended cycle, each repetition moved by
the cycle's horizontal root displacement (no turning: the heading is the same every cycle).

A reference that is not flagged as a loop (a walk with a start, several steps and an end) is
first cut to its best cycle: the pair of frames, at least ``min_cycle_seconds`` apart, whose
poses (body positions relative to the root, in the root's heading frame, and their velocities)
differ least, of the shortest such length (one stride rather than two, see ``find_cycle``);
that segment is then blended and looped like a cycle.

The blended cycle is resampled to the physics rate (75 Hz) with an integer number of frames
``N`` (the period is stretched by less than half a physics step), and every quantity the
observations, losses and rewards read is tabulated once: ``q``, ``qd``, body positions,
orientations, centre-of-mass velocities, angular velocities and the phase. ``at(k)`` looks up
physics step ``k`` (an int tensor, any shape) of the endless looped playback.

**Whole clips** (``episode="whole"``, and ``"auto"`` for a clip that says it is not a loop, or
whose best cycle does not close, see ``choose_episode``): a one-off motion -- a kick, a punch,
a long performance -- is played once from its first frame to its last, resampled to the physics
rate without blending, and then *holds its last pose* (zero velocities) for ever: physics step
``k >= N`` is the held last pose. Episodes start at a random frame of the clip and end
``hold_seconds`` after its last frame (``ImitationEnv``); the test plays the clip's own length
plus the hold from 16 start frames (``diffwalk.evaluation``). The phase is ``k / N`` clipped to
[0, 1] (the observation encodes it on half a circle, so that the start and the held end differ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

from ..character import Articulation
from ..motion.reference import Reference
from ..sim.torch_bridge import TorchKinematics


def spread_starts(frames: int, n: int, offset: float = 0.0) -> np.ndarray:
    """physics steps of ``n`` phase starts spread evenly over a cycle of ``frames``"""
    return ((np.arange(n) + offset) * frames / n).astype(int) % frames


def _yaw(quat: np.ndarray) -> np.ndarray:
    """heading angle of the x axis of (x, y, z, w) quaternions, (...,)"""
    fwd = Rotation.from_quat(quat.reshape(-1, 4)).apply([1.0, 0.0, 0.0])
    return np.arctan2(fwd[:, 1], fwd[:, 0]).reshape(quat.shape[:-1])


def blend_cycle(ref: Reference) -> tuple[np.ndarray, np.ndarray, float]:
    """One closed cycle of generalized coordinates at the reference's frames.

    Returns (q (T, nq) with q[T-1] equal to the start of the next cycle, displacement (3,)
    of the root per cycle [m] with z = 0, period [s])."""
    q = np.array(ref.q, dtype=float)
    T = len(q)
    period = (T - 1) / ref.fps
    s = np.arange(T) / (T - 1)  # 0 at the first frame, 1 at the last
    rot = Rotation.from_quat(q[:, 3:7])
    yaw0, yaw1 = _yaw(q[0, 3:7]), _yaw(q[-1, 3:7])
    dyaw = np.arctan2(np.sin(yaw0 - yaw1), np.cos(yaw0 - yaw1))
    # heading: remove the cycle's net turn of the root orientation, spread over the cycle (the
    # path of the root is kept: a walk's heading wobbles while its path goes straight)
    turn = Rotation.from_euler("z", (s * dyaw)[:, None])
    root_xy = q[:, :3]
    rot = turn * rot
    # tilt of the root relative to its heading: blend the last frame's onto the first's
    def heading_free(r):
        y = _yaw(r.as_quat())
        return Rotation.from_euler("z", -y[:, None]) * r, y

    tilt, y = heading_free(rot)
    tilt_err = (tilt[0] * tilt[-1].inv()).as_rotvec()  # rotates the last tilt onto the first
    tilt = Rotation.from_rotvec(s[:, None] * tilt_err[None]) * tilt
    rot = Rotation.from_euler("z", y[:, None]) * tilt
    # heading of the last frame equals the first's; hinge angles and height are blended linearly
    out = q.copy()
    out[:, :3] = root_xy
    out[:, 3:7] = rot.as_quat()
    out[:, 2] = q[:, 2] + s * (q[0, 2] - q[-1, 2])
    out[:, 7:] = q[:, 7:] + s[:, None] * (q[0, 7:] - q[-1, 7:])[None]
    disp = out[-1, :3] - out[0, :3]
    disp[2] = 0.0
    out[-1, 2] = out[0, 2]
    for t in range(1, T):
        if np.dot(out[t, 3:7], out[t - 1, 3:7]) < 0:
            out[t, 3:7] *= -1
    return out, disp, period


def resample_cycle(q: np.ndarray, period: float, hz: float) -> tuple[np.ndarray, int]:
    """The closed cycle ``q`` (T, nq) resampled to N = round(period * hz) frames at ``hz``
    (the frame N, the next cycle's first, is left out). Returns (q (N, nq), N)."""
    T = len(q)
    N = max(2, int(round(period * hz)))
    src_t = np.linspace(0.0, 1.0, T)
    dst_t = np.arange(N) / N
    out = np.zeros((N, q.shape[1]))
    for i in (0, 1, 2):
        out[:, i] = np.interp(dst_t, src_t, q[:, i])
    out[:, 7:] = np.stack([np.interp(dst_t, src_t, q[:, 7 + j]) for j in range(q.shape[1] - 7)], 1) \
        if q.shape[1] > 7 else out[:, 7:]
    out[:, 3:7] = Slerp(src_t, Rotation.from_quat(q[:, 3:7]))(dst_t).as_quat()
    return out, N


@dataclass
class Playback:
    """Endless looped playback of a reference at the physics rate (torch tables)."""

    q: torch.Tensor
    """(N, nq) one cycle of generalized coordinates"""
    qd: torch.Tensor
    """(N, nv) their velocities (periodic central differences)"""
    body_pos: torch.Tensor
    """(N, nb, 3) body frame origins [m]"""
    body_quat: torch.Tensor
    """(N, nb, 4) body orientations (x, y, z, w)"""
    body_vel: torch.Tensor
    """(N, nb, 3) body centre-of-mass velocities [m/s]"""
    body_angvel: torch.Tensor
    """(N, nb, 3) body angular velocities [rad/s]"""
    com_vel: torch.Tensor
    """(N, 3) whole-body centre-of-mass velocity [m/s]"""
    displacement: torch.Tensor
    """(3,) root displacement per cycle [m]"""
    hz: float
    """frames per second of the tables (the physics rate)"""
    source: str = ""
    cycle: tuple[int, int] = (0, 0)
    """first and last frame of the reference that make the cycle"""
    raw_body_pos: torch.Tensor | None = None
    """(N, nb, 3) body frame origins of the cycle as the reference has it, before the seam is
    blended (for the pose error against the retargeted clip itself)"""
    once: bool = False
    """the whole clip played once, then its last pose held (the tables have N + 1 rows: the
    clip's N frames, then the held pose with zero velocities); False: a looped cycle"""
    why: str = ""
    """why the clip is played this way (``choose_episode``)"""

    @property
    def frames(self) -> int:
        """frames of the cycle (loop) or of the clip (once) at the physics rate"""
        return int(self.q.shape[0]) - (1 if self.once else 0)

    @property
    def period(self) -> float:
        """the cycle's (loop) or the clip's (once) duration [s]"""
        return self.frames / self.hz

    @property
    def episode(self) -> str:
        return "whole" if self.once else "loop"

    def phase(self, k: torch.Tensor) -> torch.Tensor:
        """phase of physics step k: in [0, 1) of the cycle; once: k / N clipped to [0, 1]"""
        if self.once:
            return k.clamp(0, self.frames).to(self.q.dtype) / self.frames
        return (k % self.frames).to(self.q.dtype) / self.frames

    def phase_angle(self, k: torch.Tensor) -> torch.Tensor:
        """the phase as the fraction of a turn the observation's sin and cos encode: the phase of
        a loop; once, half the phase (start and held end are distinct points)"""
        return self.phase(k) * 0.5 if self.once else self.phase(k)

    def ended(self, k: torch.Tensor, hold_steps: int) -> torch.Tensor:
        """(W,) bool: physics steps ``k`` past the end of an episode (a whole clip: ``hold_steps``
        after its last frame; a loop never ends)"""
        k = torch.as_tensor(k, dtype=torch.long)
        if self.once:
            return k >= self.frames + int(hold_steps)
        return torch.zeros(k.shape, dtype=torch.bool)

    def random_start(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """(n,) physics steps of random episode starts (reference state initialisation): any
        frame of the cycle or of the clip"""
        return torch.randint(0, self.frames, (int(n),), generator=generator)

    def spread(self, n: int, offset: float = 0.0) -> np.ndarray:
        """(n,) physics steps of ``n`` starts spread evenly over the cycle or the clip (``offset``
        in units of their spacing)"""
        return spread_starts(self.frames, n, offset)

    def reference_states(self) -> torch.Tensor:
        """(N, nq) every frame of the cycle or the clip (not the held pose)"""
        return self.q[:self.frames]

    def at(self, k: torch.Tensor) -> dict[str, torch.Tensor]:
        """The reference at physics steps ``k`` (int tensor (W,)): q, qd, body_pos, body_quat,
        body_vel, body_angvel, com_vel, each with a leading W; positions moved by whole cycles."""
        k = torch.as_tensor(k, dtype=torch.long)
        if self.once:
            i = k.clamp(0, self.frames)  # k >= N: the held last pose
            off = torch.zeros(k.shape + (3,), dtype=self.q.dtype)
        else:
            i = k % self.frames
            cyc = torch.div(k, self.frames, rounding_mode="floor").to(self.q.dtype)
            off = cyc[:, None] * self.displacement[None]
        q = self.q[i].clone()
        q[:, :3] = q[:, :3] + off
        out = {
            "q": q, "qd": self.qd[i], "body_pos": self.body_pos[i] + off[:, None], "body_quat": self.body_quat[i],
            "body_vel": self.body_vel[i], "body_angvel": self.body_angvel[i], "com_vel": self.com_vel[i],
        }
        if self.raw_body_pos is not None:
            out["raw_body_pos"] = self.raw_body_pos[i] + off[:, None]
        return out

    def q_numpy(self, steps: int, start: int = 0) -> np.ndarray:
        """(steps, nq) generalized coordinates of physics steps start..start+steps-1"""
        return self.at(torch.arange(start, start + steps))["q"].double().numpy()


def _pose_features(ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """(T, F) root-relative body positions in the heading frame and (T, F) their velocities"""
    bp = np.asarray(ref.body_pos, dtype=float)
    yaw = _yaw(np.asarray(ref.q[:, 3:7], dtype=float))
    c, s = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
    rel = bp - bp[:, :1]
    x = c * rel[..., 0] - s * rel[..., 1]
    y = s * rel[..., 0] + c * rel[..., 1]
    f = np.concatenate([x, y, rel[..., 2], ref.q[:, 2:3]], 1)
    v = np.gradient(f, axis=0) * ref.fps
    return f, v


def find_cycle(ref: Reference, min_seconds: float = 0.8, velocity_weight: float = 0.01,
               shortest_within: float = 1.5, max_seconds: float = 6.0) -> tuple[int, int]:
    """(first, last) frames of the best cycle of a reference: at least ``min_seconds`` and at
    most ``max_seconds`` apart, with a small squared difference of poses (plus
    ``velocity_weight`` times that of their velocities [s^2]). Two strides close about as well
    as one, so the shortest length whose best pair is within ``shortest_within`` times the
    smallest difference (plus 1e-4) is found and the best pair up to a quarter longer than it is
    taken: a one-stride cycle gives the policy's worlds twice the phases per stride that a
    two-stride one does (bandai_namco walk_normal_001: 1.08 s instead of 2.13 s).

    Memory and time grow with the frames times the lags tried (not the frames squared): a
    10-minute clip at 120 fps needs tens of MB."""
    f, v = _pose_features(ref)
    g = np.concatenate([f, np.sqrt(velocity_weight) * v], 1)  # one squared distance for both
    T = len(g)
    gap = max(1, int(round(min_seconds * ref.fps)))
    if T <= gap + 1:
        return 0, T - 1
    top = min(T - 1, max(gap, int(round(max_seconds * ref.fps))))
    lags = np.arange(gap, top + 1)
    lag_min = np.empty(len(lags))
    lag_at = np.empty(len(lags), dtype=int)
    for k, L in enumerate(lags):  # per lag: the best pair (i, i + L)
        d = ((g[L:] - g[:-L]) ** 2).sum(1)
        lag_at[k] = int(np.argmin(d))
        lag_min[k] = d[lag_at[k]]
    best = float(lag_min.min())
    L = int(lags[np.flatnonzero(lag_min <= shortest_within * best + 1e-4)[0]])
    # the best pair among lengths near that one (up to a quarter longer: the same stride count)
    near = np.flatnonzero((lags >= L) & (lags <= 1.25 * L))
    k = int(near[np.argmin(lag_min[near])])
    a = int(lag_at[k])
    return a, a + int(lags[k])


def _segment(ref: Reference, a: int, b: int) -> Reference:
    import dataclasses

    sl = slice(a, b + 1)
    return dataclasses.replace(ref, q=ref.q[sl], qd=ref.qd[sl], body_pos=ref.body_pos[sl], contacts=ref.contacts[sl],
                               phase=None, loop=True)


EPISODES = ("auto", "loop", "whole")
"""``env.episode``: how a clip is played (see ``choose_episode``)"""


def cycle_seam_m(ref: Reference, cycle: tuple[int, int]) -> float:
    """the mean distance [m] between the root-relative body positions (heading frame) of a
    cycle's first and last frames: how well the cycle closes"""
    p = _part_positions(ref)
    a, b = cycle
    return float(np.linalg.norm(p[a] - p[b], axis=-1).mean())


def _part_positions(ref: Reference) -> np.ndarray:
    """(T, nb, 3) root-relative body positions in the heading frame (``_pose_features``' poses)"""
    f, _ = _pose_features(ref)
    nb = (f.shape[1] - 1) // 3
    return np.stack([f[:, :nb], f[:, nb:2 * nb], f[:, 2 * nb:3 * nb]], -1)


def cycle_repeats(ref: Reference, cycle: tuple[int, int], tolerance_m: float) -> float:
    """How many periods of the cycle the clip holds around it: 1 + R / L, where L is the
    cycle's length and R the longest run of consecutive frames t, through the cycle's first
    frame, whose pose is within ``tolerance_m`` of frame t + L's (the mean distance over the
    parts, root-relative, heading frame: ``cycle_seam_m``'s measure). A walk's stride repeats
    for as many strides as it walks (1.3-6 on the start-walk-stop clips measured); a performance
    whose first and last poses merely happen to meet closes once (CMU 131_01's 4.8 s "cycle" of
    a moonwalk and a lunge: 1.06)."""
    p = _part_positions(ref)
    a, b = cycle
    L = b - a
    if L < 1 or L >= len(p):
        return 1.0
    ok = np.linalg.norm(p[L:] - p[:-L], axis=-1).mean(1) <= tolerance_m
    if not ok[a]:
        return 1.0
    gaps = np.flatnonzero(~ok)  # the run of ok frames through a lies between two of these
    i = gaps[gaps < a].max(initial=-1) + 1
    j = gaps[gaps > a].min(initial=len(ok))
    return 1.0 + (j - i) / L


def choose_episode(ref: Reference, episode: str = "auto", min_cycle_seconds: float = 0.8,
                   cycle_tolerance_m: float = 0.05, cycle_min_repeats: float = 1.25
                   ) -> tuple[str, tuple[int, int], str]:
    """How to play a reference: ("loop" | "whole", (first, last) frame, why).

    ``loop``: a clip that loops is looped whole; one that does not is cut to its best cycle
    (``find_cycle``) and that is looped. ``whole``: the clip once, then its last pose held.
    ``auto``: a loop where the clip is one (declared, or its ends meet: the retargeter's
    ``loop``); the whole clip where the clip declares it is not a loop (DeepMimic's ``Loop:
    none``: a kick, a punch); otherwise the best cycle where that closes within
    ``cycle_tolerance_m`` and the clip repeats it, holding at least ``cycle_min_repeats``
    periods of it (``cycle_repeats``: a walk with a start and an end), else the whole clip (a
    performance that does not repeat)."""
    if episode not in EPISODES:
        raise ValueError(f"episode must be one of {', '.join(EPISODES)}, got {episode!r}")
    whole = (0, ref.frame_count - 1)
    if episode == "whole":
        return "whole", whole, "env.episode: whole"
    if ref.loop:
        return "loop", whole, "the clip is a loop"
    if episode == "auto" and ref.info.get("loop_declared") is False:
        return "whole", whole, "the clip says it does not loop"
    cycle = find_cycle(ref, min_cycle_seconds)
    if episode == "loop":
        return "loop", cycle, "env.episode: loop (its best cycle)"
    seam = cycle_seam_m(ref, cycle)
    if seam > cycle_tolerance_m:
        return "whole", whole, f"no cycle closes (best {seam:.3f} m > {cycle_tolerance_m:g} m)"
    repeats = cycle_repeats(ref, cycle, cycle_tolerance_m)
    period = (cycle[1] - cycle[0]) / ref.fps
    if repeats < cycle_min_repeats:
        return "whole", whole, (f"its best cycle ({period:.2f} s) closes within {seam:.3f} m but does not repeat "
                                f"({repeats:.2f} periods < {cycle_min_repeats:g}): a performance")
    return "loop", cycle, f"its best cycle closes within {seam:.3f} m and repeats ({repeats:.2f} periods)"


def _velocities(q: np.ndarray, dt: float, nv: int, nxt: np.ndarray, prv: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """generalized velocities (N, nv) from neighbours ``nxt``/``prv`` of each row, ``scale`` (N,)
    the inverse of their time apart (central: 1 / 2 dt; one-sided: 1 / dt)"""
    qd = np.zeros((len(q), nv))
    qd[:, :3] = (nxt[:, :3] - prv[:, :3]) * scale[:, None]
    qd[:, 6:] = (nxt[:, 7:] - prv[:, 7:]) * scale[:, None]
    r, rn, rp = Rotation.from_quat(q[:, 3:7]), Rotation.from_quat(nxt[:, 3:7]), Rotation.from_quat(prv[:, 3:7])
    qd[:, 3:6] = ((r.inv() * rn).as_rotvec() - (r.inv() * rp).as_rotvec()) * scale[:, None]  # body frame
    return qd


def make_playback(ref: Reference, art: Articulation, hz: float = 75.0, dtype=torch.float32,
                  min_cycle_seconds: float = 0.8, episode: str = "auto",
                  cycle_tolerance_m: float = 0.05, cycle_min_repeats: float = 1.25) -> Playback:
    """A looped cycle (cut from a non-looping reference, its seam blended) or the whole clip
    once, resampled to ``hz`` and tabulated (see the module docstring and ``choose_episode``)."""
    mode, cycle, why = choose_episode(ref, episode, min_cycle_seconds, cycle_tolerance_m, cycle_min_repeats)
    if mode == "whole":
        return _whole_playback(ref, art, hz, dtype, why)
    if cycle != (0, ref.frame_count - 1) or not ref.loop:
        ref = _segment(ref, *cycle)
    qc, disp, period = blend_cycle(ref)
    q, N = resample_cycle(qc, period, hz)
    q_raw, _ = resample_cycle(np.array(ref.q, dtype=float), period, hz)
    q_raw[:, :2] += (q[0, :2] - q_raw[0, :2])[None]  # the same start of the path
    dt = 1.0 / hz
    nxt = np.roll(q, -1, 0)
    prv = np.roll(q, 1, 0)
    nxt[-1, :3] += disp
    prv[0, :3] -= disp
    qd = _velocities(q, dt, art.dof_count, nxt, prv, np.full(N, 1.0 / (2 * dt)))
    return _tabulate(art, q, qd, q_raw, disp, hz, dtype, ref.source, cycle, once=False, why=why)


def _whole_playback(ref: Reference, art: Articulation, hz: float, dtype, why: str = "") -> Playback:
    """the whole clip at ``hz`` (first to last frame), then one row of its last pose held still"""
    q0 = np.array(ref.q, dtype=float)
    T = len(q0)
    duration = (T - 1) / ref.fps
    N = max(2, int(round(duration * hz)) + 1)
    src_t = np.linspace(0.0, 1.0, T)
    dst_t = np.linspace(0.0, 1.0, N)
    q = np.zeros((N, q0.shape[1]))
    for i in range(q0.shape[1]):
        if not 3 <= i < 7:
            q[:, i] = np.interp(dst_t, src_t, q0[:, i])
    for t in range(1, T):  # one hemisphere, so that Slerp takes the short way
        if np.dot(q0[t, 3:7], q0[t - 1, 3:7]) < 0:
            q0[t, 3:7] *= -1
    q[:, 3:7] = Slerp(src_t, Rotation.from_quat(q0[:, 3:7]))(dst_t).as_quat()
    dt = 1.0 / hz  # the rows are physics steps apart (the clip stretched by under half a step)
    nxt = np.concatenate([q[1:], q[-1:]])
    prv = np.concatenate([q[:1], q[:-1]])
    scale = np.full(N, 1.0 / (2 * dt))
    scale[0] = scale[-1] = 1.0 / dt
    qd = _velocities(q, dt, art.dof_count, nxt, prv, scale)
    q = np.concatenate([q, q[-1:]])  # the held last pose ...
    qd = np.concatenate([qd, np.zeros((1, qd.shape[1]))])  # ... standing still
    disp = q[-1, :3] - q[0, :3]
    disp[2] = 0.0
    return _tabulate(art, q, qd, q.copy(), disp, hz, dtype, ref.source, (0, T - 1), once=True, why=why)


def _tabulate(art, q, qd, q_raw, disp, hz, dtype, source, cycle, *, once: bool, why: str = "") -> Playback:
    kin = TorchKinematics(art, dtype=torch.float64)
    qt, qdt = torch.tensor(q), torch.tensor(qd)
    k = kin(qt, qdt)
    mass = torch.tensor(np.asarray(art.body_mass), dtype=torch.float64)
    com_vel = (k["com_vel"] * mass[None, :, None]).sum(1) / mass.sum()
    t = lambda x: x.to(dtype).contiguous()  # noqa: E731
    raw = kin(torch.tensor(q_raw))["body_pos"]
    return Playback(q=t(qt), qd=t(qdt), body_pos=t(k["body_pos"]), body_quat=t(k["body_quat"]),
                    body_vel=t(k["com_vel"]), body_angvel=t(k["body_angvel"]), com_vel=t(com_vel),
                    displacement=torch.tensor(disp, dtype=dtype), hz=hz, source=source, cycle=cycle,
                    raw_body_pos=t(raw), once=once, why=why)
