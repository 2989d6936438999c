"""Transfer to another simulator: the policy drives the character's exported MJCF in MuJoCo.

The character goes to MuJoCo as ``diffwalk character --mjcf`` writes it (bodies, inertias,
hinges with their limits and armature, capsules, spheres and boxes, a floor with friction
1), with one ``position`` actuator per driven axis. Every MuJoCo step (the simulator's
substep length, MuJoCo's ``implicitfast`` integrator, its own soft contact) the actuators
get the drive law of diffwalk's joints: gain ``alpha Kp``, damping ``alpha Kd`` and control
``target - h qd`` (the stable-PD term), where ``alpha`` is the smooth torque limit of the
joint computed from the norm of its nominal drive torques at that state, strength included.
Observations come from MuJoCo's state through the same observation function as in training;
the policy acts at the same rate. Falls and errors are measured as in the Warp rollouts.
On a terrain MuJoCo's floor is an ``<hfield>`` of the environment's first terrain (its
variant 0; ``export_mjcf(terrain=)``), the start and the falls count from it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import torch

from ..character.mjcf import export_mjcf
from ..envs.imitation import ImitationEnv
from ..rewards import pose_error_m


def _mjcf_with_pd(art, h: float, terrain=None) -> str:
    text = export_mjcf(art, timestep=h, integrator="implicitfast", drives="none", terrain=terrain)
    root = ET.fromstring(text)
    act = ET.SubElement(root, "actuator")
    for d in range(6, art.dof_count):
        if art.dof_joint[d] >= 0:
            ET.SubElement(act, "position", name=art.dof_names[d], joint=art.dof_names[d],
                          kp=repr(float(art.dof_stiffness[d])), kv=repr(float(art.dof_drive_damping[d])),
                          ctrllimited="false", forcelimited="false")
    return ET.tostring(root, encoding="unicode")


def mujoco_rollouts(policy, env: ImitationEnv, starts, seconds: float, fall_height_m: float) -> dict:
    """One MuJoCo rollout per phase start (``env``: one world of the character); returns per
    start the seconds without a fall, the pose error and the root error up to the fall."""
    import mujoco

    from ..sim.mujoco_compare import from_mujoco_qpos, to_mujoco_qpos

    art, cfg = env.art, env.cfg
    h = 1.0 / (cfg.physics_hz * cfg.substeps)
    terrain = None if env.terrain is None else env.terrain.terrains[0]
    if terrain is not None:
        env.set_terrain_index(torch.zeros(env.worlds, dtype=torch.long))
    mm = mujoco.MjModel.from_xml_string(_mjcf_with_pd(art, h, terrain))
    md = mujoco.MjData(mm)
    driven = np.nonzero(np.asarray(art.dof_joint) >= 0)[0]
    kp = np.asarray(art.dof_stiffness)[driven]
    kd = np.asarray(art.dof_drive_damping)[driven]
    joint = np.asarray(art.dof_joint)[driven]
    fmax = np.asarray(art.joint_max_force, dtype=float)
    nj = art.joint_count
    decisions = int(np.ceil(seconds / cfg.decision_seconds - 1e-9))
    results = []
    for s in np.asarray(starts).reshape(-1):
        env.reset(torch.ones(1, dtype=torch.bool), phase_steps=torch.tensor([int(s)]))
        mujoco.mj_resetData(mm, md)
        md.qpos[:] = to_mujoco_qpos(env.q[0].double().numpy())
        md.qvel[:] = env.qd[0].double().numpy()
        mujoco.mj_forward(mm, md)
        qs, ks = [], []
        k = int(env.k[0])
        strength = torch.ones(1, max(nj, 1), dtype=env.dtype)
        for _ in range(decisions):
            q = torch.as_tensor(from_mujoco_qpos(md.qpos.copy()), dtype=env.dtype)[None]
            qd = torch.as_tensor(md.qvel.copy(), dtype=env.dtype)[None]
            env.set_state(q, qd, torch.tensor([k]), strength)
            with torch.no_grad():
                a = policy(env.observe())
                target, strength = env.actions_to_control(a)
            tg = target[0].double().numpy()[driven]
            st = strength[0].double().numpy()
            lim = st * fmax if nj else np.zeros(0)
            for _p in range(cfg.frame_skip):
                for _s in range(cfg.substeps):
                    qj = md.qpos[driven + 1]
                    vj = md.qvel[driven]
                    t = kp * (tg - qj - h * vj) - kd * vj
                    n2 = np.bincount(joint, weights=t * t, minlength=nj)
                    x8 = (n2 / (lim + 1e-9) ** 2) ** 4
                    alpha = (1.0 + x8) ** -0.125
                    al = alpha[joint]
                    mm.actuator_gainprm[:, 0] = al * kp
                    mm.actuator_biasprm[:, 1] = -al * kp
                    mm.actuator_biasprm[:, 2] = -al * kd
                    md.ctrl[:] = tg - h * vj
                    mujoco.mj_step(mm, md)
                k += 1
                qs.append(from_mujoco_qpos(md.qpos.copy()))
                ks.append(k)
                if not np.all(np.isfinite(md.qpos)):
                    break
            if not np.all(np.isfinite(md.qpos)):
                break
        qa = torch.as_tensor(np.array(qs), dtype=env.dtype)
        kin = env.observer.kinematics(qa, None)
        ref = env.playback.at(torch.as_tensor(ks))
        fell = (env.fell(qa, fall_height_m, index=torch.zeros(len(qa), dtype=torch.long))
                | ~torch.isfinite(qa).all(1)).numpy()
        n = len(qs)
        stop = int(np.argmax(fell)) + 1 if fell.any() else n
        pe = pose_error_m(kin["body_pos"].double(), ref["body_pos"].double()).numpy()
        dxy = np.linalg.norm(qa[:, :2].double().numpy() - ref["q"][:, :2].double().numpy(), axis=-1)
        full = decisions * cfg.frame_skip
        results.append({"start_step": int(s), "fell": bool(fell.any() or n < full),
                        "seconds_without_fall": (stop if fell.any() else n) / cfg.physics_hz,
                        "pose_error_m": float(pe[:stop].mean()), "root_error_mean_m": float(dxy[:stop].mean())})
    swf = np.array([r["seconds_without_fall"] for r in results])
    return {"starts": len(results), "seconds": seconds, "falls": int(sum(r["fell"] for r in results)),
            "passed": not any(r["fell"] for r in results),
            "seconds_without_fall": {"mean": float(swf.mean()), "worst": float(swf.min())},
            "pose_error_m": {"mean": float(np.mean([r["pose_error_m"] for r in results])),
                             "worst": float(np.max([r["pose_error_m"] for r in results]))},
            "root_error_mean_m": {"mean": float(np.mean([r["root_error_mean_m"] for r in results])),
                                  "worst": float(np.max([r["root_error_mean_m"] for r in results]))},
            "per_start": results, "timestep_s": h, "integrator": "implicitfast"}
