"""Objective terms and constraint quantities of shooting problems, by name.

Every term reads one :class:`Motion` -- the states at the physics steps 0..N of the whole
horizon (multiple shooting: the segments' states put end to end), their kinematics, the
controls, the reference -- and returns a scalar torch tensor to minimise. ``reward`` wraps the
reward registry (:mod:`diffwalk.rewards`): minus the mean reward over the steps.

Constraint quantities return one value per step (N + 1,); a constraint bounds them at the
steps of its ``at`` (end | start | all | [t0, t1] seconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import torch

G = 9.81


@dataclass
class Motion:
    """what the terms read (torch, float64; T = N + 1 physics steps)"""

    q: torch.Tensor
    """(T, nq) generalized coordinates"""
    qd: torch.Tensor
    """(T, nv) generalized velocities"""
    kin: dict
    """WarpKinematics of (q, qd): body_pos, body_quat, com_pos, com_vel, body_angvel (T, nb, .)"""
    com: torch.Tensor
    """(T, 3) whole-body centre of mass"""
    com_vel: torch.Tensor
    """(T, 3) its velocity"""
    control: torch.Tensor
    """(N, nc) the control of each physics step, in its optimiser units (targets [rad];
    strengths in [0, 1]; torques / max force)"""
    knots: torch.Tensor
    """(K, nc) the control knots"""
    torque: torch.Tensor
    """(N, n_hinge) the hinge torque at the start of each step divided by its limit (drives:
    strength (kp (target - q) - kd qd) / max force, smoothly clamped to [-1, 1] as the
    drive's force limit does)"""
    dt: float
    """physics step [s]"""
    ref: dict | None
    """the reference at the steps (Playback.at): q, body_pos, ... (T, ...) or None"""
    rest: dict
    """the standing pose: body_pos (nb, 3) with the feet on the ground, com (3,)"""
    start_com: torch.Tensor
    """(3,) the centre of mass at the start state"""
    art: object
    skeleton: object = None


@dataclass(frozen=True)
class Term:
    name: str
    fn: Callable
    options: dict
    """option name -> default"""
    doc: str
    needs_reference: bool = False

    def parse(self, spec, err) -> dict:
        """spec (a weight or {weight, options}) -> {weight, options...}; err(key, msg)"""
        if isinstance(spec, (int, float)) and not isinstance(spec, bool):
            out = {"weight": float(spec)}
        elif isinstance(spec, dict):
            out = dict(spec)
        else:
            err("", f"must be a weight or a mapping {{weight, ...}}, got {spec!r}")
            return {}
        known = {"weight"} | set(self.options)
        for k in out:
            if k not in known:
                err(k, f"is not an option of {self.name}; known: {', '.join(sorted(known))}")
        w = out.setdefault("weight", 1.0)
        if not (isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0):
            err("weight", f"must be a number >= 0, got {w!r}")
        for k, d in self.options.items():
            v = out.setdefault(k, d)
            if isinstance(d, float) and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                             and math.isfinite(v)):
                err(k, f"must be a number, got {v!r}")
            if isinstance(d, list) and not (isinstance(v, (list, tuple)) and len(v) == len(d)
                                            and all(isinstance(x, (int, float)) for x in v)):
                err(k, f"must be a list of {len(d)} numbers, got {v!r}")
            if isinstance(d, str) and not isinstance(v, str):
                err(k, f"must be a string, got {v!r}")
            if isinstance(d, dict) and not isinstance(v, dict):
                err(k, f"must be a mapping, got {v!r}")
        if self.name == "reward":
            from ...rewards import reward_names

            if out["name"] not in reward_names():
                err("name", f"is not a registered reward; known: {', '.join(reward_names())}")
        return out


def _rel(p):
    return p - p[:, :1]


def _heading_rel(kin):
    """root-relative body positions in the root's heading frame (T, nb, 3)"""
    p = kin["body_pos"]
    qr = kin["body_quat"][:, 0]
    x, y, z, w = qr.unbind(-1)
    yaw = torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    c, s = torch.cos(-yaw)[:, None], torch.sin(-yaw)[:, None]
    r = _rel(p)
    return torch.stack([c * r[..., 0] - s * r[..., 1], s * r[..., 0] + c * r[..., 1], r[..., 2]], -1)


def track(m: Motion, o: dict):
    ref = m.ref
    post = ((_rel(m.kin["body_pos"]) - _rel(ref["body_pos"])) ** 2).sum(-1).mean() / o["posture_m"] ** 2
    root = ((m.q[:, :3] - ref["q"][:, :3]) ** 2).sum(-1).mean() / o["root_m"] ** 2
    out = post + root
    if o["velocity"]:
        out = out + o["velocity"] * ((m.qd[:, 6:] - ref["qd"][:, 6:]) ** 2).mean()
    return out


def effort(m: Motion, o: dict):
    return (m.torque ** 2).mean()


def smooth(m: Motion, o: dict):
    if len(m.knots) < 2:
        return m.knots.sum() * 0.0
    return ((m.knots[1:] - m.knots[:-1]) ** 2).mean()


def com_apex(m: Motion, o: dict):
    """minus the ballistic apex of the centre of mass above its start at the end [in scale_m]"""
    z, vz = m.com[-1, 2], m.com_vel[-1, 2]
    apex = z + torch.relu(vz) ** 2 / (2 * G)
    return -(apex - m.start_com[2]) / o["scale_m"]


def com_range(m: Motion, o: dict):
    """minus the horizontal distance (along ``direction``) at which the ballistic flight of
    the centre of mass from the end state comes back to the start's height [in scale_m]"""
    d = torch.tensor(o["direction"], dtype=m.com.dtype)
    d = torch.cat([d[:2] / d[:2].norm(), d.new_zeros(1)])
    z, v = m.com[-1, 2], m.com_vel[-1]
    h = z - m.start_com[2]
    t = (v[2] + torch.sqrt(torch.clamp(v[2] ** 2 + 2 * G * h, min=1e-9))) / G
    land = m.com[-1] + v * torch.clamp(t, min=0.0)
    return -((land - m.start_com) * d).sum() / o["scale_m"]


def _body(m: Motion, name: str) -> int:
    """a body by its role (head, hand_l, hand_r, foot_l, foot_r: the character's own) or name"""
    roles = m.art.role_bodies()
    if name in roles:
        return int(roles[name])
    if name not in m.art.body_names:
        raise ValueError(f"{m.art.name} has no body {name!r} (roles: {', '.join(sorted(roles))}; bodies: "
                         f"{', '.join(m.art.body_names)})")
    return m.art.body_names.index(name)


def reach(m: Motion, o: dict):
    """squared distance of a body's frame origin to ``point`` over the last ``window_s`` [in scale_m]"""
    b = _body(m, o["body"])
    n = max(1, int(round(o["window_s"] / m.dt)) + 1)
    p = m.kin["body_pos"][-n:, b]
    pt = torch.tensor(o["point"], dtype=p.dtype)
    return ((p - pt) ** 2).sum(-1).mean() / o["scale_m"] ** 2


def final_pose(m: Motion, o: dict):
    """at the end: the standing pose's root-relative body positions (heading-free), body
    heights and no motion"""
    rel = _heading_rel(m.kin)[-1]
    rest = m.rest["body_pos"]
    rest_rel = rest - rest[:1]
    post = ((rel - rest_rel) ** 2).sum(-1).mean() / o["posture_m"] ** 2
    hgt = ((m.kin["body_pos"][-1, :, 2] - rest[:, 2]) ** 2).mean() / o["height_m"] ** 2
    vel = (m.qd[-1] ** 2).mean()
    return post + hgt + o["velocity"] * vel


def upright(m: Motion, o: dict):
    """mean over the steps of 1 - (root up axis . world up)"""
    x, y, z, w = m.q[:, 3:7].unbind(-1)
    n2 = x * x + y * y + z * z + w * w
    up_z = 1 - 2 * (x * x + y * y) / n2
    return (1 - up_z).mean()


def reward(m: Motion, o: dict):
    """minus the mean of a registered reward (diffwalk.rewards) over the steps"""
    from ...rewards import PoseState, RewardInputs, get_reward

    k = m.kin
    sim = PoseState(body_pos=k["body_pos"], body_quat=k["body_quat"], body_vel=k["com_vel"],
                    body_angvel=k["body_angvel"], q=m.q, qd=m.qd, com_pos=m.com, com_vel=m.com_vel)
    ref = None
    if m.ref is not None:
        r = m.ref
        ref = PoseState(body_pos=r["body_pos"], body_quat=r["body_quat"], body_vel=r["body_vel"],
                        body_angvel=r["body_angvel"], q=r["q"], qd=r["qd"], com_vel=r["com_vel"])
    spec = get_reward(o["name"])
    r, _ = spec(RewardInputs(sim=sim, skeleton=m.skeleton, ref=ref), o.get("config") or None)
    return -r.mean()


TERMS: dict[str, Term] = {t.name: t for t in (
    Term("track", track, {"posture_m": 0.01, "root_m": 0.03, "velocity": 0.0},
         "the reference: mean squared root-relative body position error / posture_m^2 plus root "
         "position error / root_m^2 (plus velocity x hinge-rate error^2)", needs_reference=True),
    Term("effort", effort, {}, "mean squared commanded hinge torque / its limit"),
    Term("smooth", smooth, {}, "mean squared change of the controls between knots"),
    Term("com_apex", com_apex, {"scale_m": 0.1},
         "minus the ballistic apex of the centre of mass above its start (jump for height)"),
    Term("com_range", com_range, {"scale_m": 0.1, "direction": [1.0, 0.0, 0.0]},
         "minus the ballistic landing distance of the centre of mass (jump for distance)"),
    Term("reach", reach, {"body": "hand_r", "point": [0.4, 0.0, 0.0], "window_s": 0.0, "scale_m": 0.05},
         "squared distance of a body to a point at the end (or over its last window_s)"),
    Term("final_pose", final_pose, {"posture_m": 0.05, "height_m": 0.05, "velocity": 0.1},
         "the standing pose at the end (posture, body heights, velocities)"),
    Term("upright", upright, {}, "mean 1 - cos(root tilt)"),
    Term("reward", reward, {"name": "diffmimic_pose", "config": {}},
         "minus the mean of a reward of diffwalk.rewards (by registry name, with its config)"),
)}


# ------------------------------------------------------------------------- constraint quantities


def _q_com_height(m, c):
    return m.com[:, 2]


def _q_com_vz(m, c):
    return m.com_vel[:, 2]


def _q_root_height(m, c):
    return m.q[:, 2]


def _q_body_height(m, c):
    return m.kin["body_pos"][:, _body(m, c["body"]), 2]


def _q_upright(m, c):
    return 1 - upright_per_step(m)


def upright_per_step(m):
    x, y, z, w = m.q[:, 3:7].unbind(-1)
    return 2 * (x * x + y * y) / (x * x + y * y + z * z + w * w)


def _q_speed(m, c):
    return m.qd[:, :2].norm(dim=-1)


def _q_velocity(m, c):
    return m.qd.norm(dim=-1)


@dataclass
class Quantities:
    fns: dict = field(default_factory=lambda: {
        "com_height": (_q_com_height, False, "height of the centre of mass [m]"),
        "com_velocity_z": (_q_com_vz, False, "vertical velocity of the centre of mass [m/s]"),
        "root_height": (_q_root_height, False, "height of the root [m]"),
        "body_height": (_q_body_height, True, "height of a body's frame origin [m] (body: NAME)"),
        "upright": (_q_upright, False, "cos of the root's tilt (1: upright)"),
        "speed": (_q_speed, False, "horizontal root speed [m/s]"),
        "velocity": (_q_velocity, False, "norm of the generalized velocity"),
    })

    def parse_constraint(self, c: dict, err) -> None:
        known = {"quantity", "at", "min", "max", "body"}
        for k in c:
            if k not in known:
                err(k, f"is not a constraint key; known: {', '.join(sorted(known))}")
        name = c.get("quantity")
        if name not in self.fns:
            err("quantity", f"must be one of {', '.join(sorted(self.fns))}, got {name!r}")
        if self.fns[name][1] and not isinstance(c.get("body"), str):
            err("body", f"{name} needs a body name")
        if c.get("min") is None and c.get("max") is None:
            err("", "needs min or max")
        for k in ("min", "max"):
            v = c.get(k)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                err(k, f"must be a number, got {v!r}")
        at = c.get("at", "end")
        if not (at in ("end", "start", "all") or (isinstance(at, (list, tuple)) and len(at) == 2
                                                   and all(isinstance(x, (int, float)) for x in at)
                                                   and 0 <= at[0] <= at[1])):
            err("at", f"must be end, start, all or [t0, t1] seconds, got {at!r}")

    def rows(self, m: Motion, c: dict) -> torch.Tensor:
        """g <= 0 at the constraint's steps"""
        v = self.fns[c["quantity"]][0](m, c)
        T = len(v)
        at = c.get("at", "end")
        if at == "end":
            idx = [T - 1]
        elif at == "start":
            idx = [0]
        elif at == "all":
            idx = list(range(T))
        else:
            a = int(math.ceil(at[0] / m.dt - 1e-9))
            b = int(math.floor(at[1] / m.dt + 1e-9))
            idx = list(range(max(0, a), min(T - 1, b) + 1)) or [min(T - 1, a)]
        v = v[idx]
        out = []
        if c.get("min") is not None:
            out.append(float(c["min"]) - v)
        if c.get("max") is not None:
            out.append(v - float(c["max"]))
        return torch.cat(out)


QUANTITIES = Quantities()


def parse_objective(objective: dict, err) -> dict:
    """{name: {weight, options}} (checked)"""
    out = {}
    for name, spec in objective.items():
        if name not in TERMS:
            err(name, f"is not an objective term; known: {', '.join(sorted(TERMS))}")
        out[name] = TERMS[name].parse(spec, lambda k, msg, n=name: err(f"{n}.{k}" if k else n, msg))
    return out
