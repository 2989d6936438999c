"""The commanded reference: a kinematic motion generated per world from a live command.

Where imitation tracks a clip, steering tracks a reference that the *command* makes: per world
a mean path (position, velocity, facing) that follows the commanded velocity and facing with
limited acceleration and turning rate, and a pose from the gait library
(:mod:`diffwalk.tasks.gaits`) blended by the direction of travel relative to the facing
(forward, backward, sidesteps, standing), its phase advancing at the gait's cadence scaled to
the speed. A change of command blends the gaits over ``blend_seconds`` (no jump of the pose).

The reference has the interface of :class:`diffwalk.learn.playback.Playback` that the
environment reads: ``at(k)`` gives q, qd, body positions, orientations and velocities at
physics step ``k`` (per world, ``k`` at or after the committed step), so the imitation losses,
rewards and terminations apply to it unchanged. ``commit(k)`` advances every world's state to
its step ``k`` (the environment calls it after each decision); ``reset(mask, k)`` starts the
masked worlds' references at a given phase, position and facing.

Commands (per world, settable at any time): ``velocity`` (W, 2) in the frame of the commanded
facing [m/s] (x forward, y left), ``facing`` (W,) [rad], ``stand`` (W,) bool.
"""

from __future__ import annotations

import math

import torch

from ..rewards.quat import quat_mul
from ..sim.kinematics_op import WarpKinematics
from .gaits import GaitTables, _wrap


class CommandedReference:
    def __init__(self, art, tables: GaitTables, worlds: int, hz: float, *, accel: float = 2.0,
                 turn_rate: float = 2.0, blend_seconds: float = 0.4, cadence: tuple[float, float] = (0.6, 1.5),
                 max_angle_deg: float = 60.0, speed_blend: str = "blend",
                 dtype=torch.float32):
        self.art = art
        self.tables = tables if tables.dtype == dtype else GaitTables(tables.gaits, dtype=dtype)
        tables = self.tables
        self.W = int(worlds)
        self.hz = float(hz)
        self.dt = 1.0 / self.hz
        self.accel, self.turn_rate, self.blend_seconds = float(accel), float(turn_rate), float(blend_seconds)
        self.cadence = (float(cadence[0]), float(cadence[1]))
        self.max_angle_deg = float(max_angle_deg)
        self.speed_blend = str(speed_blend)
        self.dtype = dtype
        self.kin = WarpKinematics(art, dtype=dtype)
        self.mass = torch.tensor(art.body_mass, dtype=dtype)
        W, G = self.W, tables.count
        z = lambda *s: torch.zeros(*s, dtype=dtype)  # noqa: E731
        # committed state
        self.k = torch.zeros(W, dtype=torch.long)
        self.xy, self.vel, self.yaw, self.phase = z(W, 2), z(W, 2), z(W), z(W)
        self.w = z(W, G)
        # command
        self.cmd_velocity, self.cmd_facing = z(W, 2), z(W)
        self.cmd_stand = torch.zeros(W, dtype=torch.bool)
        self._cache: dict = {}
        self._traj: list[dict] = []
        self.frames = max(g.frames for g in tables.gaits)
        """phase resolution of ``reset`` (the longest gait's frames)"""

    @classmethod
    def for_style(cls, art, tables: GaitTables, worlds: int, hz: float, style, dtype=torch.float32):
        """the reference a problem's ``style`` section (:class:`diffwalk.tasks.problem.StyleConfig`)
        poses"""
        return cls(art, tables, worlds, hz, accel=style.accel_m_s2, turn_rate=math.radians(style.turn_rate_deg_s),
                   blend_seconds=style.blend_seconds, cadence=style.cadence, max_angle_deg=style.max_angle_deg,
                   speed_blend=style.speed_blend, dtype=dtype)

    # -- the Playback interface ------------------------------------------------------------
    @property
    def period(self) -> float:
        moving = [g.period for g in self.tables.gaits if g.period > 0]
        return max(moving) if moving else 1.0

    def state_dict(self) -> dict:
        return {n: getattr(self, n).clone() for n in ("k", "xy", "vel", "yaw", "phase", "w", "cmd_velocity",
                                                      "cmd_facing", "cmd_stand")}

    def load_state_dict(self, d: dict) -> None:
        for n, v in d.items():
            setattr(self, n, v.clone())
        self._changed()

    # -- commands -----------------------------------------------------------------------
    def command(self, mask: torch.Tensor, velocity=None, facing=None, stand=None) -> None:
        """set the masked worlds' command (any of the three)"""
        m = mask
        old = (self.cmd_velocity, self.cmd_facing, self.cmd_stand)
        if velocity is not None:
            self.cmd_velocity = torch.where(m[:, None], torch.as_tensor(velocity, dtype=self.dtype).expand(self.W, 2),
                                            self.cmd_velocity)
        if facing is not None:
            self.cmd_facing = torch.where(m, torch.as_tensor(facing, dtype=self.dtype).expand(self.W), self.cmd_facing)
        if stand is not None:
            self.cmd_stand = torch.where(m, torch.as_tensor(stand, dtype=torch.bool).expand(self.W), self.cmd_stand)
        if not all(torch.equal(a, b) for a, b in zip(old, (self.cmd_velocity, self.cmd_facing, self.cmd_stand))):
            self._changed()

    def target_world_velocity(self) -> torch.Tensor:
        """(W, 2) the commanded velocity in the world (zero when standing)"""
        c, s = torch.cos(self.cmd_facing), torch.sin(self.cmd_facing)
        v = self.cmd_velocity
        vw = torch.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], -1)
        return torch.where(self.cmd_stand[:, None], torch.zeros_like(vw), vw)

    def reset(self, mask: torch.Tensor, k: torch.Tensor, xy: torch.Tensor, phase: torch.Tensor | None = None,
              moving: bool = True) -> None:
        """start the masked worlds at step ``k`` at ``xy`` (W, 2), facing the commanded facing, at
        ``phase`` (W,) (None: 0), moving at the commanded velocity (``moving``) with the gaits'
        weights of the command (no blend)"""
        m = mask
        self.k = torch.where(m, torch.as_tensor(k, dtype=torch.long).expand(self.W), self.k)
        self.xy = torch.where(m[:, None], xy.to(self.dtype), self.xy)
        self.yaw = torch.where(m, self.cmd_facing, self.yaw)
        v = self.target_world_velocity() if moving else torch.zeros(self.W, 2, dtype=self.dtype)
        self.vel = torch.where(m[:, None], v, self.vel)
        ph = torch.zeros(self.W, dtype=self.dtype) if phase is None else phase.to(self.dtype)
        self.phase = torch.where(m, ph, self.phase)
        wt = self.tables.weights_for(self._local(self.vel, self.yaw), self.cmd_stand, self.max_angle_deg,
                                     self.speed_blend)
        self.w = torch.where(m[:, None], wt, self.w)
        self._changed()

    # -- dynamics of the reference --------------------------------------------------------
    @staticmethod
    def _local(v: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        c, s = torch.cos(yaw), torch.sin(yaw)
        return torch.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], -1)

    def _trajectory(self, n: int) -> list[dict]:
        """the reference states 0..n physics steps after the committed one (a pure function of the
        committed state and the command: ``commit`` goes the same way, so what ``at`` shows ahead
        is what comes), extended as needed and kept until the state or the command changes. The
        gaits' weights approach, over ``blend_seconds``, those of the path's velocity relative to
        its facing at every step"""
        traj = self._traj
        if not traj:
            traj.append({"xy": self.xy, "vel": self.vel, "yaw": self.yaw, "phase": self.phase, "w": self.w})
        if len(traj) > n:
            return traj
        vt = self.target_world_velocity()
        dv_max = self.accel * self.dt
        dyaw_max = self.turn_rate * self.dt
        alpha = min(1.0, self.dt / max(self.blend_seconds, 1e-9))
        st = traj[-1]
        xy, vel, yaw, phase, w = st["xy"], st["vel"], st["yaw"], st["phase"], st["w"]
        wt, seen = None, None
        while len(traj) <= n:
            dv = vt - vel
            nv = torch.linalg.vector_norm(dv, dim=-1, keepdim=True)
            vel = vel + dv * torch.clamp(dv_max / nv.clamp_min(1e-12), max=1.0)
            yaw = yaw + torch.clamp(_wrap(self.cmd_facing - yaw), -dyaw_max, dyaw_max)
            if wt is None or not (torch.equal(vel, seen[0]) and torch.equal(yaw, seen[1])):
                # (at the commanded velocity and facing the path's velocity stays put: the same weights)
                wt = self.tables.weights_for(self._local(vel, yaw), self.cmd_stand, self.max_angle_deg,
                                            self.speed_blend)
                seen = (vel, yaw)
            w = w + alpha * (wt - w)
            speed = torch.linalg.vector_norm(vel, dim=-1)
            phase = torch.remainder(phase + self.tables.phase_rate(w, speed, *self.cadence) * self.dt, 1.0)
            xy = xy + vel * self.dt
            traj.append({"xy": xy, "vel": vel, "yaw": yaw, "phase": phase, "w": w})
        return traj

    def _states_at(self, d: torch.Tensor) -> tuple[dict, dict]:
        """the reference states at offsets d (W,) and d + 1 physics steps from the committed one"""
        lo, hi = int(d.min()), int(d.max())
        traj = self._trajectory(hi + 1)
        if lo == hi:
            return traj[lo], traj[lo + 1]
        outs = []
        for off in (0, 1):
            out = dict(traj[lo + off])
            for i in range(lo + 1, hi + 1):
                sel = d == i
                if bool(sel.any()):
                    for key, v in traj[i + off].items():
                        out[key] = torch.where(sel if v.dim() == 1 else sel[:, None], v, out[key])
            outs.append(out)
        return outs[0], outs[1]

    def _changed(self) -> None:
        self._cache.clear()
        self._traj.clear()

    def commit(self, k: torch.Tensor) -> None:
        """advance every world's committed state to its step ``k`` (W,) (at or after the current)"""
        d = torch.as_tensor(k, dtype=torch.long) - self.k
        if bool((d < 0).any()):
            raise ValueError("CommandedReference.commit: a step before the committed one")
        st, _ = self._states_at(d)
        self.xy, self.vel, self.yaw, self.phase, self.w = st["xy"], st["vel"], st["yaw"], st["phase"], st["w"]
        self.k = torch.as_tensor(k, dtype=torch.long).clone()
        self._changed()

    def shift(self, dxy: torch.Tensor) -> None:
        """move every world's committed path position by ``dxy`` (W, 2) (its velocity, facing,
        phase and blend stay)"""
        self.xy = self.xy + dxy.to(self.dtype)
        self._changed()

    # -- poses ---------------------------------------------------------------------------
    def _q(self, st: dict) -> torch.Tensor:
        pose = self.tables.sample(st["phase"], st["w"])
        c, s = torch.cos(st["yaw"]), torch.sin(st["yaw"])
        sw = pose["sway"]
        x = st["xy"][:, 0] + c * sw[:, 0] - s * sw[:, 1]
        y = st["xy"][:, 1] + s * sw[:, 0] + c * sw[:, 1]
        half = 0.5 * st["yaw"]
        qz = torch.stack([torch.zeros_like(half), torch.zeros_like(half), torch.sin(half), torch.cos(half)], -1)
        quat = quat_mul(qz, pose["quat"])
        return torch.cat([x[:, None], y[:, None], pose["height"][:, None], quat, pose["hinges"]], -1)

    def _motion(self, q0: torch.Tensor, q1: torch.Tensor) -> dict:
        """velocities (finite differences of the poses one physics step apart) and the bodies'
        kinematics at ``q0``"""
        qd = torch.zeros(self.W, self.art.dof_count, dtype=self.dtype)
        qd[:, 0:3] = (q1[:, 0:3] - q0[:, 0:3]) * self.hz
        # root angular velocity in the body frame: 2 * conj(q0) * (q1 - q0) / dt (vector part)
        dq = q1[:, 3:7] * torch.sign((q1[:, 3:7] * q0[:, 3:7]).sum(-1, keepdim=True)) - q0[:, 3:7]
        conj = q0[:, 3:7] * torch.tensor([-1.0, -1.0, -1.0, 1.0], dtype=self.dtype)
        qd[:, 3:6] = 2.0 * quat_mul(conj, dq)[:, :3] * self.hz
        qd[:, 6:] = (q1[:, 7:] - q0[:, 7:]) * self.hz
        kin = self.kin(q0, qd)
        m = self.mass
        com_vel = (kin["com_vel"] * m[None, :, None]).sum(1) / m.sum()
        return {"qd": qd, "body_pos": kin["body_pos"], "body_quat": kin["body_quat"], "body_vel": kin["com_vel"],
                "body_angvel": kin["body_angvel"], "com_vel": com_vel}

    def ended(self, k: torch.Tensor, hold_steps: int) -> torch.Tensor:
        """(W,) False: commands go on for ever (episodes end by time)"""
        return torch.zeros(torch.as_tensor(k).shape, dtype=torch.bool)

    def at(self, k: torch.Tensor) -> dict:
        """the reference at physics steps ``k`` (W,) (see the module docstring)"""
        k = torch.as_tensor(k, dtype=torch.long).expand(self.W)
        d = k - self.k
        if bool((d < 0).any()):
            raise ValueError("CommandedReference.at: a step before the committed one")
        key = tuple(d.tolist())
        if key in self._cache:
            return self._cache[key]
        s0, s1 = self._states_at(d)
        q0 = self._q(s0)
        out = _LazyReference({"q": q0, "path_xy": s0["xy"], "path_vel": s0["vel"], "yaw": s0["yaw"],
                              "weights": s0["w"], "phase": s0["phase"]},
                             lambda: self._motion(q0, self._q(s1)))
        if len(self._cache) > 8:
            self._cache.clear()
        self._cache[key] = out
        return out


class _LazyReference(dict):
    """the reference at some steps: ``q`` and the path at once, the velocities and the bodies'
    kinematics (``_MOTION``) computed on first use (the residual's base reads only ``q``)"""

    _MOTION = ("qd", "body_pos", "body_quat", "body_vel", "body_angvel", "com_vel")

    def __init__(self, eager: dict, motion):
        super().__init__(eager)
        self._motion = motion

    def _fill(self) -> None:
        if self._motion is not None:
            fn, self._motion = self._motion, None
            self.update(fn())

    def __missing__(self, key):
        if key in self._MOTION and self._motion is not None:
            self._fill()
            return dict.__getitem__(self, key)
        raise KeyError(key)

    def __contains__(self, key) -> bool:
        return dict.__contains__(self, key) or (self._motion is not None and key in self._MOTION)

    def get(self, key, default=None):
        return self[key] if key in self else default

    def __iter__(self):
        self._fill()
        return dict.__iter__(self)

    def __len__(self) -> int:
        self._fill()
        return dict.__len__(self)

    def keys(self):
        self._fill()
        return dict.keys(self)

    def values(self):
        self._fill()
        return dict.values(self)

    def items(self):
        self._fill()
        return dict.items(self)

    def copy(self) -> dict:
        self._fill()
        return dict(dict.items(self))


def heading_of(quat: torch.Tensor) -> torch.Tensor:
    """yaw [rad] of the x axis of (x, y, z, w) quaternions (W,)"""
    x, y, z, w = quat.unbind(-1)
    fx = 1 - 2 * (y * y + z * z)
    fy = 2 * (x * y + w * z)
    return torch.atan2(fy, fx)


__all__ = ["CommandedReference", "heading_of"]
