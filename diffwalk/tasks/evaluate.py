"""Steering evaluation: a policy follows command schedules, one world per schedule.

Deterministic policy, no resets, no replay: the character follows the commands from a standing
start on the first segment's reference. Measured per segment and schedule, from
``settle_seconds`` into the segment on (the switch itself is judged by falls):

- velocity error [m/s]: |the root's horizontal velocity averaged over the last second - the
  command| (a stride's average: the within-stride sway is not an error), moving segments;
- facing (heading) error [deg]: |root yaw - commanded facing|;
- look error [deg]: |yaw of the head's forward - the commanded look direction (the facing)|;
- standing drift [m]: how far the root moved over a standing segment after settling;
- falls: the root below the fall height or a part that may not touch the ground on it; a
  fall within ``fall_window_seconds`` after a switch is a fall at the switch;
- foot-switch intervals [s] (the leading foot along the direction of travel changes), the gait's
  contact pattern (double support, flight, the correlation of the two feet's contacts: near +1
  a gallop or hop, negative a walk), the arms' swing (the correlation of each hand's position
  along the direction of travel with its own side's foot's: -1 is antiphase), and the mean
  mechanical power [W] (sum over joints of |tau . omega|, the drives as applied).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import torch

from .reference import heading_of
from .schedule import Segment, segment_starts


def _wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def run_schedules(policy, env, schedules: list[list[Segment]], seconds: float, *, fall_height_m: float,
                  settle_seconds: float = 1.5, fall_window_seconds: float = 2.0, record: int = 1) -> dict:
    """Roll ``env`` (a SteeringEnv with ``auto_commands`` off and one world per schedule) out for
    ``seconds``; returns {"segments": per-segment rows, "summary": aggregates, "trace": per-decision
    arrays, "q", "q_ref": physics-step coordinates of the first ``record`` worlds and of their
    commanded references, (steps + 1, record, nq)}"""
    W = env.worlds
    assert len(schedules) == W, (len(schedules), W)
    cfg = env.cfg
    dt = cfg.decision_seconds
    n = int(math.ceil(seconds / dt - 1e-9))
    starts = [segment_starts(s) for s in schedules]
    seg_idx = np.full(W, -1)
    travel = np.zeros(W)
    all_ = torch.ones(W, dtype=torch.bool)
    env.auto_commands = False
    # the first segment's command, then a fresh start on its reference at the origin
    _apply(env, schedules, np.zeros(W, dtype=int), np.ones(W, dtype=bool), travel, np.zeros((W, 2)))
    seg_idx[:] = 0
    env.reset(all_, phase_steps=torch.zeros(W, dtype=torch.long))
    env.sim.reset_effort(W)
    rec = {k: [] for k in ("xy", "yaw", "head_yaw", "cmd_v", "cmd_facing", "stand", "seg", "fell", "work",
                           "foot_l", "foot_r", "hand_l", "hand_r", "height", "contact_l", "contact_r")}
    qs = [env.q[:record].detach().double().clone()]
    qr = [env.ref(env.k)["q"][:record].double().clone()]
    head = env.skeleton.head
    fl, fr = env.skeleton.foot_l, env.skeleton.foot_r
    hl, hr = env.skeleton.hand_l, env.skeleton.hand_r
    fall = np.zeros(W, dtype=bool)
    with torch.no_grad():
        for d in range(n):
            t = d * dt
            # segment switches at this decision
            new = np.array([int(np.searchsorted(starts[w][1:], t + 1e-9, side="right")) for w in range(W)])
            new = np.minimum(new, [len(s) - 1 for s in schedules])
            ch = new != seg_idx
            if ch.any():
                _apply(env, schedules, new, ch, travel, env.cref.xy.double().numpy())
                seg_idx = new
            obs = env.observe()
            a = policy(obs).to(env.dtype)
            if record:
                qr.extend(env.ref(env.k + j + 1)["q"][:record].double().clone() for j in range(cfg.frame_skip))
            r = env.step(a, substates=True, effort=True, metrics=False)
            env.commands.write(env.cref.xy)
            for qj in r.substates:
                qs.append(qj[:record].double().clone())
            kin = env.kinematics()
            bp = kin["body_pos"]
            rec["xy"].append(env.q[:, :2].double().numpy().copy())
            rec["height"].append(env.q[:, 2].double().numpy().copy())
            rec["yaw"].append(np.degrees(heading_of(kin["body_quat"][:, 0]).double().numpy()))
            if head is not None:
                f = _forward(kin["body_quat"][:, head])
                rec["head_yaw"].append(np.degrees(np.arctan2(f[:, 1], f[:, 0])))
            rec["cmd_v"].append(env.cref.target_world_velocity().double().numpy().copy())
            rec["cmd_facing"].append(np.degrees(env.cref.cmd_facing.double().numpy()))
            rec["stand"].append(env.cref.cmd_stand.numpy().copy())
            rec["seg"].append(seg_idx.copy())
            low = env.observer.lowest_point(kin)
            fall = fall | env.fell(env.q, fall_height_m, kin=kin).numpy()  # from the ground under the root (terrain)
            rec["fell"].append(fall.copy())
            eff = env.sim.effort(W)
            rec["work"].append(eff.work.sum(1).copy())
            if fl is not None and fr is not None:
                rec["foot_l"].append(bp[:, fl, :2].double().numpy().copy())
                rec["foot_r"].append(bp[:, fr, :2].double().numpy().copy())
                rec["contact_l"].append((low[:, fl] < env.observer.contact_height_m).numpy().copy())
                rec["contact_r"].append((low[:, fr] < env.observer.contact_height_m).numpy().copy())
            if hl is not None and hr is not None:
                rec["hand_l"].append(bp[:, hl, :2].double().numpy().copy())
                rec["hand_r"].append(bp[:, hr, :2].double().numpy().copy())
    tr = {k: np.stack(v) for k, v in rec.items() if v}
    tr["t"] = (np.arange(n) + 1) * dt
    rows = _segment_rows(tr, schedules, starts, dt, settle_seconds, fall_window_seconds)
    return {"segments": rows, "summary": summarize(rows, tr, schedules, starts, fall_window_seconds),
            "trace": tr, "q": torch.stack(qs).numpy(), "q_ref": torch.stack(qr).numpy()}


def _forward(quat: torch.Tensor) -> np.ndarray:
    from ..rewards.quat import quat_rotate

    e = torch.tensor([1.0, 0.0, 0.0], dtype=quat.dtype).expand(quat.shape[0], 3)
    return quat_rotate(quat, e).double().numpy()


def _apply(env, schedules, idx: np.ndarray, mask: np.ndarray, travel: np.ndarray, origin: np.ndarray) -> None:
    """the command of segment ``idx[w]`` in the masked worlds: the direction of travel turned by
    its turn_deg, a target 1 km away along it"""
    W = env.worlds
    speed, off, stand = np.zeros(W), np.zeros(W), np.zeros(W, dtype=bool)
    for w in range(W):
        s = schedules[w][int(idx[w])]
        if mask[w]:
            travel[w] += math.radians(s.turn_deg)
        speed[w], off[w], stand[w] = (0.0 if s.stand else s.speed), s.offset_rad, s.stand
    tgt = origin + 1000.0 * np.stack([np.cos(travel), np.sin(travel)], -1)
    dt_ = env.dtype
    env.commands.set(torch.as_tensor(mask), target=torch.as_tensor(tgt, dtype=dt_),
                     speed=torch.as_tensor(speed, dtype=dt_), offset_rad=torch.as_tensor(off, dtype=dt_),
                     stand=torch.as_tensor(stand))
    env.commands.write(env.cref.xy)


def _segment_rows(tr, schedules, starts, dt, settle, window) -> list[dict]:
    n, W = tr["xy"].shape[:2]
    per_s = max(1, int(round(1.0 / dt)))
    rows = []
    t = tr["t"]
    for w in range(W):
        fell_at = int(np.argmax(tr["fell"][:, w])) if tr["fell"][:, w].any() else None
        for i, s in enumerate(schedules[w]):
            a, b = starts[w][i], min(starts[w][i + 1], t[-1])
            if a >= t[-1]:
                break
            sel = (t > a + settle) & (t <= b)
            row = {"schedule": w, "segment": i, "mode": s.mode, "speed": s.speed, "start_s": float(a),
                   "seconds": float(b - a), "fell": bool(fell_at is not None and t[fell_at] <= b),
                   "fell_at_switch": bool(i > 0 and fell_at is not None and a < t[fell_at] <= a + window)}
            if fell_at is not None and t[fell_at] <= a:
                row["after_fall"] = True
                rows.append(row)
                continue
            if row["fell"]:
                row["fell_after_s"] = float(t[fell_at] - a)
                row["previous_mode"] = schedules[w][i - 1].mode if i > 0 else None
            idx = np.flatnonzero(sel)
            vel_idx = idx[(idx - per_s) >= 0]
            vel_idx = vel_idx[t[vel_idx - per_s] >= a]  # the averaging window lies in the segment
            if fell_at is not None:
                idx, vel_idx = idx[idx < fell_at], vel_idx[vel_idx < fell_at]
            if len(idx):
                row["facing_error_deg"] = float(np.abs(_wrap_deg(tr["yaw"][idx, w] - tr["cmd_facing"][idx, w])).mean())
                if "head_yaw" in tr:
                    row["look_error_deg"] = float(np.abs(_wrap_deg(tr["head_yaw"][idx, w]
                                                                   - tr["cmd_facing"][idx, w])).mean())
                wk = tr["work"][:, w]
                row["power_w"] = float((wk[idx[-1]] - wk[max(idx[0] - 1, 0)]) / max(len(idx) * dt, 1e-9))
            if len(vel_idx):
                v = (tr["xy"][vel_idx, w] - tr["xy"][vel_idx - per_s, w]) / (per_s * dt)
                e = np.linalg.norm(v - tr["cmd_v"][vel_idx, w], axis=-1)
                row["velocity_error_m_s"] = float(e.mean())
                row["speed_achieved_m_s"] = float(np.linalg.norm(v, axis=-1).mean())
            if s.stand and len(idx) > 1:
                row["stand_drift_m"] = float(np.linalg.norm(tr["xy"][idx[-1], w] - tr["xy"][idx[0], w]))
            if not s.stand and "foot_l" in tr and len(idx) > 2:
                row.update(_foot_switches(tr, w, idx, dt))
            rows.append(row)
    return rows


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    a, b = a - a.mean(), b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return None if den < 1e-12 else float((a * b).sum() / den)


def _foot_switches(tr, w, idx, dt) -> dict:
    """intervals between changes of the leading foot along the direction of travel; the share of
    the time with both feet or neither on the ground (a gallop or a hop: both feet move
    together); the correlation of each hand's with the same side's foot's position along the
    direction of travel, relative to the root (arms swinging in antiphase with the legs: -1)"""
    v = tr["cmd_v"][idx, w]
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    u = v / np.maximum(nv, 1e-9)
    rel = lambda k: ((tr[k][idx, w] - tr["xy"][idx, w]) * u).sum(-1)  # noqa: E731
    lead = ((tr["foot_l"][idx, w] - tr["foot_r"][idx, w]) * u).sum(-1) > 0
    ch = np.flatnonzero(lead[1:] != lead[:-1]) + 1
    out: dict = {"foot_switches": int(len(ch))}
    if len(ch) < 2:
        out["foot_switch_max_s"] = float(len(idx) * dt)
    else:
        iv = np.diff(ch) * dt
        out.update({"foot_switch_mean_s": float(iv.mean()), "foot_switch_max_s": float(iv.max())})
    if "contact_l" in tr:
        cl, cr = tr["contact_l"][idx, w].astype(bool), tr["contact_r"][idx, w].astype(bool)
        out["double_support_fraction"] = float((cl & cr).mean())
        out["flight_fraction"] = float((~cl & ~cr).mean())
        out["contact_correlation"] = _corr(cl.astype(float), cr.astype(float))
    if "hand_l" in tr:
        fl_, fr_ = rel("foot_l"), rel("foot_r")
        c = [x for x in (_corr(rel("hand_l"), fl_), _corr(rel("hand_r"), fr_)) if x is not None]
        if c:
            out["arm_leg_correlation"] = float(np.mean(c))
    return out


GROUPS = {"forward": ("forward",), "backward": ("backward",), "sidestep": ("left", "right"), "look": ("look",),
          "stand": ("stand",)}


def _agg(vals_by_schedule: dict[int, list[float]]) -> dict | None:
    per = [float(np.mean(v)) for v in vals_by_schedule.values() if v]
    if not per:
        return None
    return {"mean": float(np.mean(per)), "worst": float(np.max(per)), "schedules": len(per)}


def summarize(rows, tr, schedules, starts, window) -> dict:
    W = len(schedules)
    out: dict = {"schedules": W, "seconds": float(tr["t"][-1])}
    for g, modes in GROUPS.items():
        gr = [r for r in rows if r["mode"] in modes and not r.get("after_fall")]
        for key in ("velocity_error_m_s", "facing_error_deg", "look_error_deg", "stand_drift_m", "power_w"):
            by: dict[int, list[float]] = {}
            for r in gr:
                if key in r:
                    by.setdefault(r["schedule"], []).append(r[key])
            a = _agg(by)
            if a is not None:
                out[f"{g}/{key}"] = a
    moving = [r for r in rows if r["mode"] != "stand" and not r.get("after_fall")]
    for key in ("velocity_error_m_s", "facing_error_deg", "look_error_deg", "power_w"):
        by = {}
        for r in moving:
            if key in r:
                by.setdefault(r["schedule"], []).append(r[key])
        a = _agg(by)
        if a is not None:
            out[f"moving/{key}"] = a
    for key in ("double_support_fraction", "flight_fraction", "contact_correlation", "arm_leg_correlation"):
        vals = [r[key] for r in moving if r.get(key) is not None]
        if vals:
            out[f"moving/{key}"] = float(np.mean(vals))
    fs = [r["foot_switch_max_s"] for r in moving if "foot_switch_max_s" in r]
    if fs:
        out["foot_switch_max_s"] = float(np.max(fs))
        out["foot_switch_mean_s"] = float(np.mean([r["foot_switch_mean_s"] for r in moving
                                                   if "foot_switch_mean_s" in r] or [np.nan]))
    fell = tr["fell"][-1]
    out["falls"] = int(fell.sum())
    at_switch = {r["schedule"] for r in rows if r["fell_at_switch"]}
    out["schedules_without_fall"] = int(W - fell.sum())
    out["schedules_without_fall_at_switch"] = int(W - len(at_switch))
    out["switches"] = int(sum(len(s) - 1 for s in schedules))
    # where the falls come: per mode of the segment they come in, and per switch (from -> to)
    # for those within the fall window after one
    came = [r for r in rows if r["fell"] and not r.get("after_fall")]
    out["falls_by_mode"] = dict(sorted(Counter(r["mode"] for r in came).items()))
    out["falls_at_switch_by_change"] = dict(Counter(f"{r['previous_mode']}->{r['mode']}" for r in came
                                                    if r["fell_at_switch"]).most_common())
    return out


def validation_score(summary: dict) -> float:
    """lower is better: the fraction of schedules with a fall, then the mean velocity error and
    facing error of the moving segments (1 m/s ~ 90 deg)"""
    W = max(summary["schedules"], 1)
    falls = summary["falls"] / W
    v = summary.get("moving/velocity_error_m_s", {}).get("mean", 1.0)
    h = summary.get("moving/facing_error_deg", {}).get("mean", 90.0) / 90.0
    return 10.0 * falls + v + 0.5 * h
