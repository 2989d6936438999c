"""What a rollout shows: posture, the global path, effort (per world, then mean and worst).

Posture (over every physics step of a world, up to its fall where said):

- ``pose_error_m``: DiffMimic's pose error, the mean distance of root-relative body positions
  to the looped reference (whose seam is blended); ``pose_error_raw_m``: the same against the
  reference as retargeted, seam unblended; ``pose_error_com_m``: positions relative to the
  whole-body centre of mass instead of the root (DiffMimic's ``loss_l2_relpos`` about the
  COM); ``joint_angle_error_deg``: the mean angle of the local rotation of each driven joint
  relative to the reference's;
- for scale, from the reference alone: ``reference_one_step_lag_m`` (the pose error of the
  reference against itself one physics step later) and ``reference_frozen_start_m`` (of its
  first pose held still).

The global path: ``root_error_m`` (horizontal distance of the root to the reference's root:
mean, max, final), split into ``along_path_m`` and ``sideways_m`` (signed, along the
reference's walking direction and to its left: mean of the absolute value, max absolute,
final), and ``heading_error_deg`` (mean, max).

Effort (from the drives' torques as applied, ``diffwalk.sim.Effort``): per joint the peak and
RMS torque [N m] and per kg of the character, the peak the drive law commanded (at most the
limit; the torque as applied follows the substep's new velocity, and an impact within a substep
can raise it above), the share of time at 95 % of its limit or more;
the mean mechanical power (the sum over joints of |torque . angular velocity|) [W] and per kg,
and the cost of transport (work / (weight x distance travelled)).
"""

from __future__ import annotations

import numpy as np
import torch

from ..envs.imitation import ImitationEnv
from ..learn.playback import Playback
from ..rewards import pose_error_m
from ..rewards.quat import quat_conj, quat_diff_angle, quat_mul
from .rollout import Rollout

GRAVITY = 9.81


def _yaw(quat: torch.Tensor) -> torch.Tensor:
    x, y, z, w = quat.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def reference_scale(playback: Playback, art) -> dict:
    """the pose error of the reference one physics step late and of its first pose frozen"""
    k = torch.arange(playback.frames)
    a = playback.at(k)["body_pos"]
    b = playback.at(k + 1)["body_pos"]
    lag = float(pose_error_m(b, a).mean())
    frozen = playback.at(torch.zeros_like(k))["body_pos"]
    return {"reference_one_step_lag_m": lag, "reference_frozen_start_m": float(pose_error_m(frozen, a).mean())}


def _summary(x: np.ndarray) -> dict:
    return {"mean": float(np.mean(x)), "worst": float(np.max(x))}


def motion_metrics(ro: Rollout, env: ImitationEnv, *, until_fall: bool = False, batch: int = 20000) -> dict:
    """per-world posture and path metrics of a rollout (arrays (W,)), see the module docstring;
    ``until_fall``: average only up to each world's fall"""
    art, pb = env.art, env.playback
    n, W = ro.steps, ro.worlds
    q = torch.as_tensor(ro.q[1:], dtype=torch.float64).reshape(n * W, -1)
    k = torch.as_tensor(ro.k[1:]).reshape(n * W)
    obs = env.observer
    dtype = obs.dtype
    mass = torch.tensor(np.array(art.body_mass), dtype=torch.float64)
    joint_body = torch.tensor(np.array(art.joint_body), dtype=torch.long)
    parent = torch.tensor(np.array(art.body_parent), dtype=torch.long)
    out = {key: [] for key in ("pe", "raw", "com", "ang", "dx", "dy", "yaw_err")}
    disp = pb.displacement.double()[:2]
    u = disp / disp.norm() if float(disp.norm()) > 1e-6 else None
    for s in range(0, n * W, batch):
        qs, ks = q[s:s + batch], k[s:s + batch]
        kin = obs.kinematics(qs.to(dtype), None)
        ref = pb.at(ks)
        bp = kin["body_pos"].double()
        rp = ref["body_pos"].double()
        out["pe"].append(pose_error_m(bp, rp))
        out["raw"].append(pose_error_m(bp, ref["raw_body_pos"].double()) if "raw_body_pos" in ref
                          else pose_error_m(bp, rp))
        # positions relative to the whole-body centre of mass (COM of the body frames' COMs)
        cp = kin["com_pos"].double()
        rk = obs.kinematics(ref["q"].to(dtype), None)
        rc = rk["com_pos"].double()
        c0 = (cp * mass[None, :, None]).sum(1, keepdim=True) / mass.sum()
        r0 = (rc * mass[None, :, None]).sum(1, keepdim=True) / mass.sum()
        out["com"].append(torch.linalg.vector_norm((cp - c0) - (rc - r0), dim=-1).mean(-1))
        bq = kin["body_quat"].double()
        rq = rk["body_quat"].double()
        if art.joint_count:
            ls = quat_mul(quat_conj(bq[:, parent[joint_body]]), bq[:, joint_body])
            lr = quat_mul(quat_conj(rq[:, parent[joint_body]]), rq[:, joint_body])
            out["ang"].append(quat_diff_angle(ls, lr).mean(-1))
        else:
            out["ang"].append(torch.zeros(len(qs), dtype=torch.float64))
        d = qs[:, :2].double() - ref["q"][:, :2].double()
        if u is None:  # a motion in place: the reference root's heading is the path's direction
            yaw = _yaw(ref["q"][:, 3:7].double())
            uu = torch.stack([torch.cos(yaw), torch.sin(yaw)], -1)
        else:
            uu = u.expand(len(qs), 2)
        out["dx"].append((d * uu).sum(-1))
        out["dy"].append(d[:, 1] * uu[:, 0] - d[:, 0] * uu[:, 1])
        out["yaw_err"].append(_yaw(qs[:, 3:7].double()) - _yaw(ref["q"][:, 3:7].double()))
    per = {key: torch.cat(v).reshape(n, W).numpy() for key, v in out.items()}
    per["yaw_err"] = np.abs(_wrap(per["yaw_err"]))
    dist = np.hypot(per["dx"], per["dy"])
    stop = np.where(ro.fell & until_fall, ro.fall_step, n)
    mask = np.arange(n)[:, None] < stop[None]  # (n, W)

    def mean(x):
        return np.where(mask, x, 0.0).sum(0) / np.maximum(mask.sum(0), 1)

    def mx(x):
        return np.where(mask, x, -np.inf).max(0)

    last = np.maximum(stop - 1, 0)
    final = lambda x: x[last, np.arange(W)]  # noqa: E731
    return {
        "pose_error_m": mean(per["pe"]), "pose_error_raw_m": mean(per["raw"]), "pose_error_com_m": mean(per["com"]),
        "joint_angle_error_deg": np.degrees(mean(per["ang"])),
        "root_error_mean_m": mean(dist), "root_error_max_m": mx(dist), "root_error_final_m": final(dist),
        "along_path_mean_m": mean(np.abs(per["dx"])), "along_path_max_m": mx(np.abs(per["dx"])),
        "along_path_final_m": final(per["dx"]),
        "sideways_mean_m": mean(np.abs(per["dy"])), "sideways_max_m": mx(np.abs(per["dy"])),
        "sideways_final_m": final(per["dy"]),
        "heading_error_mean_deg": np.degrees(mean(per["yaw_err"])),
        "heading_error_max_deg": np.degrees(mx(per["yaw_err"])),
        "pose_error_by_step": per["pe"],
    }


def effort_metrics(ro: Rollout, art) -> dict:
    """per-world effort metrics (arrays (W,) and per joint (W, nj)) up to each world's fall"""
    e = ro.effort_until_fall()
    if e is None:
        return {}
    m = float(art.total_mass)
    secs = np.maximum(e.seconds, 1e-12)
    start = ro.q[0, :, :2]
    stop = np.where(ro.fell, ro.fall_step, ro.steps)
    end = ro.q[stop, np.arange(ro.worlds), :2]
    distance = np.linalg.norm(end - start, axis=-1)
    work = e.work.sum(1)
    power = work / secs
    lim = np.maximum(np.asarray(art.joint_max_force, dtype=float), 1e-12)[None]
    return {
        "joint_peak_Nm": e.joint_peak, "joint_peak_Nm_per_kg": e.joint_peak / m,
        "joint_peak_commanded_Nm": e.joint_peak_commanded,
        "joint_rms_Nm": np.sqrt(e.joint_square / secs[:, None]),
        "joint_at_limit_fraction": e.at_limit / secs[:, None],
        "joint_peak_over_limit": e.joint_peak / lim,
        "power_W": power, "power_W_per_kg": power / m,
        "cost_of_transport": np.where(distance > 0.1, work / (m * GRAVITY * np.maximum(distance, 1e-9)), np.nan),
        "distance_m": distance,
    }


def joint_names(art) -> list[str]:
    return [art.body_names[b] for b in art.joint_body]


def hip_joints(art) -> list[int]:
    """the driven joints of the hips (named hip or thigh)"""
    return [j for j, n in enumerate(joint_names(art)) if "hip" in n or "thigh" in n]


def summarise(per: dict, art, ro: Rollout) -> dict:
    """mean and worst over the worlds of per-world metrics (signed final offsets by their
    magnitude), with falls and per-joint effort"""
    swf = ro.seconds_without_fall()
    out = {"worlds": ro.worlds, "seconds": ro.steps / ro.hz, "falls": int(ro.fell.sum()),
           "worlds_without_fall": int((~ro.fell).sum()),
           "seconds_without_fall": {"mean": float(swf.mean()), "worst": float(swf.min())}}
    for key, v in per.items():
        if key == "pose_error_by_step" or (key.startswith("joint_") and np.ndim(v) == 2):
            continue
        v = np.asarray(v, dtype=float)
        if key.endswith("_final_m"):
            v = np.abs(v)
        if np.all(np.isnan(v)):
            out[key] = None
            continue
        out[key] = {"mean": float(np.nanmean(v)), "worst": float(np.nanmax(v))}
    names = joint_names(art)
    if "joint_peak_Nm" in per:
        out["joints"] = {
            n: {"peak_Nm": float(per["joint_peak_Nm"][:, j].max()),
                "peak_commanded_Nm": float(per["joint_peak_commanded_Nm"][:, j].max()),
                "peak_Nm_per_kg": float(per["joint_peak_Nm_per_kg"][:, j].max()),
                "rms_Nm": float(per["joint_rms_Nm"][:, j].mean()),
                "at_limit_fraction": float(per["joint_at_limit_fraction"][:, j].mean()),
                "limit_Nm": float(art.joint_max_force[j])}
            for j, n in enumerate(names)}
        hips = hip_joints(art)
        if hips:
            out["hip_peak_Nm_per_kg"] = float(per["joint_peak_Nm_per_kg"][:, hips].max())
        out["peak_Nm_per_kg_any_joint"] = float(per["joint_peak_Nm_per_kg"].max())
    return out
