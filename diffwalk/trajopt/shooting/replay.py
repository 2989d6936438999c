"""The judge of a shooting solution: its controls replayed open loop in the Warp simulator.

One world from the solution's start state, the optimised control of each physics step (drive
targets after the lead, strengths, torques) through ``Simulator.simulate`` (float64, the
drives' effort recorded), ``extra_seconds`` more with the last control held. Compared with
the optimised states (drift) and with the reference (posture and root path errors).
"""

from __future__ import annotations

import numpy as np
import torch

from ...character.articulation import contact_points, forward_kinematics


def step_controls(tr, z: np.ndarray) -> dict:
    """per physics step (N, ...) target (nv), strength (nj), tau (nv) of the solution ``z``"""
    with torch.no_grad():
        out = tr.forward(torch.as_tensor(z))
        knots = out["targets"]
        idx = torch.clamp(torch.arange(tr.N) // tr.hold, max=tr.K - 1)
        u = knots[idx]
        # the drive-torque part needs no state: targets/strength/tau only
        target = torch.zeros(tr.N, tr.nv, dtype=torch.float64)
        tau = torch.zeros(tr.N, tr.nv, dtype=torch.float64)
        kind = tr.prob.controls.kind
        if kind == "torque":
            tau[:, tr.driven] = u[:, :tr.nd] * tr.dof_max
            strength = torch.zeros(tr.N, tr.nj, dtype=torch.float64)
        else:
            target[:, tr.driven] = u[:, :tr.nd]
            strength = u[:, tr.nd:] if kind == "targets_strength" else torch.ones(tr.N, tr.nj, dtype=torch.float64)
        _, starts = tr.unpack(torch.as_tensor(z) * tr.scale_t)
        s0 = starts[0].numpy().copy()
        s0[3:7] /= np.linalg.norm(s0[3:7])
        m = out["motion"]
        return {"target": target.numpy(), "strength": strength.numpy(), "tau": tau.numpy(),
                "q0": s0[:tr.nq],
                "qd0": s0[tr.nq:], "q_opt": m.q.numpy(), "qd_opt": m.qd.numpy(), "knots": out["targets"].numpy()}


def replay(tr, z: np.ndarray, extra_seconds: float = 0.0) -> dict:
    from ...sim import Simulator
    from ...sim.model import Effort

    ctl = step_controls(tr, z)
    model = tr.model
    sim = Simulator(model)
    a, b = model.state(1), model.state(1)
    a.q.assign(ctl["q0"][None])
    a.qd.assign(ctl["qd0"][None])
    c = model.control(1)
    n_extra = int(round(extra_seconds / tr.dt))
    steps = tr.N + n_extra
    q = [ctl["q0"].copy()]
    qd = [ctl["qd0"].copy()]
    eff = model.effort(1)
    h = tr.dt / tr.prob.substeps
    for n in range(steps):
        k = min(n, tr.N - 1)
        c.target.assign(ctl["target"][k:k + 1])
        c.strength.assign(ctl["strength"][k:k + 1])
        c.tau.assign(ctl["tau"][k:k + 1])
        sim.simulate(a, b, c, h, tr.prob.substeps, effort=eff if n < tr.N else None)
        a, b = b, a
        q.append(a.q.numpy()[0].copy())
        qd.append(a.qd.numpy()[0].copy())
    q, qd = np.array(q), np.array(qd)
    effort = Effort.from_array(model, eff)
    return {"q": q, "qd": qd, "t": np.arange(len(q)) * tr.dt, "controls": ctl, "effort": effort,
            "horizon_steps": tr.N}


def metrics(tr, rp: dict) -> dict:
    """posture and root path errors against the reference, drift against the optimised states,
    centre of mass, torques per joint"""
    art = tr.art
    N = tr.N
    q = rp["q"]
    finite = bool(np.all(np.isfinite(q)))
    out = {"finite": finite, "horizon_s": round(N * tr.dt, 4), "steps": int(N)}
    if not finite:
        return out
    pos, _ = forward_kinematics(art, q)
    pos_opt, _ = forward_kinematics(art, rp["controls"]["q_opt"])
    drift = np.linalg.norm(pos[:N + 1] - pos_opt, axis=-1)
    out["drift_max_m"] = float(drift.max())
    out["drift_end_m"] = float(drift[-1].max())
    if tr.ref is not None:
        ref_pos = tr.ref["body_pos"].numpy()
        ref_q = tr.ref["q"].numpy()
        rel = pos[:N + 1] - pos[:N + 1, :1]
        rrel = ref_pos - ref_pos[:, :1]
        pe = np.linalg.norm(rel - rrel, axis=-1).mean(1)
        root = np.linalg.norm(q[:N + 1, :3] - ref_q[:, :3], axis=-1)
        root_xy = np.linalg.norm(q[:N + 1, :2] - ref_q[:, :2], axis=-1)
        out.update({"posture_error_m": float(pe.mean()), "posture_error_max_m": float(pe.max()),
                    "root_path_error_m": float(root.mean()), "root_path_error_max_m": float(root.max()),
                    "root_path_error_xy_max_m": float(root_xy.max()),
                    "root_path_error_end_m": float(root[-1]),
                    "posture_error_by_step": pe.tolist(), "root_path_error_by_step": root.tolist()})
    mass = np.asarray(art.body_mass, dtype=float)
    b, local, _ = contact_points(art)
    _, rot = forward_kinematics(art, q)
    com_b = pos + np.einsum("tbij,bj->tbi", rot, np.asarray(art.body_com, dtype=float))
    com = (com_b * mass[None, :, None]).sum(1) / mass.sum()
    out["com_start_m"] = com[0].tolist()
    out["com_rise_m"] = float(com[:, 2].max() - com[0, 2])
    out["com_rise_at_s"] = float(np.argmax(com[:, 2]) * tr.dt)
    out["com_end_m"] = com[N].tolist()
    out["com_travel_m"] = float(np.linalg.norm(com[-1, :2] - com[0, :2]))
    # a jump's distance: where the centre of mass comes back down to its start height after
    # its highest point (horizontal distance from the start; None if it does not)
    top = int(np.argmax(com[:, 2]))
    below = np.flatnonzero(com[top:, 2] <= com[0, 2])
    out["com_range_m"] = None
    if top > 0 and len(below):
        i = top + int(below[0])
        z0, z1 = com[i - 1, 2], com[i, 2]
        w = (z0 - com[0, 2]) / max(z0 - z1, 1e-12)
        p = com[i - 1, :2] + w * (com[i, :2] - com[i - 1, :2])
        out["com_range_m"] = float(np.linalg.norm(p - com[0, :2]))
    pts = pos[:, b] + np.einsum("tnij,nj->tni", rot[:, b], local)
    out["lowest_point_m"] = float(pts[..., 2].min())
    e = rp["effort"]
    names = [art.body_names[int(art.joint_body[j])] for j in range(art.joint_count)]
    lim = np.asarray(art.joint_max_force, dtype=float)
    if tr.prob.controls.kind == "torque":
        tau = rp["controls"]["tau"]
        peak = np.array([np.abs(tau[:, np.asarray(art.dof_joint) == j]).max() if np.any(np.asarray(art.dof_joint) == j)
                         else 0.0 for j in range(art.joint_count)])
        peak_cmd = peak
    else:
        peak = e.joint_peak[0]
        peak_cmd = e.joint_peak_commanded[0]
    out["torque_peak_n_m"] = {n: round(float(p), 2) for n, p in zip(names, peak)}
    out["torque_peak_commanded_n_m"] = {n: round(float(p), 2) for n, p in zip(names, peak_cmd)}
    out["torque_limit_n_m"] = {n: round(float(x), 2) for n, x in zip(names, lim)}
    out["torque_peak_per_kg"] = {n: round(float(p) / float(mass.sum()), 3) for n, p in zip(names, peak)}
    out["work_j"] = round(float(e.work[0].sum()), 2)
    out["at_limit_s"] = {n: round(float(x), 3) for n, x in zip(names, e.at_limit[0])}
    return out


def reference_from_replay(tr, rp: dict, source: str, info: dict):
    """the replayed horizon as a Reference (``diffwalk imitate DIR/reference.npz``); foot
    contacts where a foot's lowest contact point is within 1 cm of the ground"""
    from ...motion.reference import Reference

    art = tr.art
    N = tr.N
    q = rp["q"][:N + 1]
    qd = rp["qd"][:N + 1]
    pos, rot = forward_kinematics(art, q)
    roles = art.role_bodies()
    feet = [roles[k] for k in ("foot_l", "foot_r") if k in roles]
    b, local, r = contact_points(art)
    contacts = np.zeros((N + 1, len(feet)), dtype=bool)
    for j, f in enumerate(feet):
        sel = b == f
        if np.any(sel):
            pts = pos[:, [f]] + np.einsum("tij,nj->tni", rot[:, f], local[sel])
            contacts[:, j] = (pts[..., 2] - r[sel][None]).min(1) < 0.01
    if tr.periodic:  # a loop: the last frame is the first of the next cycle
        q, qd, pos, contacts = q[:-1], qd[:-1], pos[:-1], contacts[:-1]
    return Reference(character=art.name, q=q, qd=qd, body_pos=pos, contacts=contacts,
                     contact_bodies=tuple(art.body_names[f] for f in feet), fps=1.0 / tr.dt,
                     loop=bool(tr.periodic), source=source, info=info)
