"""Replay of an optimised gait in the Warp simulator (the judge of the optimisation).

The simulator starts from the optimised start state and is driven, substep by substep
(``Simulator.step``, float64), by controls computed from the optimised trajectory; its body
positions are compared with the optimised ones at every physics step.

Two ways to apply the optimised hinge torques ``u(t)``:

``drive`` (default)
    drive targets at full strength that make the simulator's implicit drive produce exactly
    ``u`` on the optimised trajectory. The simulator's linearly implicit drive torque over a
    substep is ``alpha (kp (target - q_next) - kd qd_next)`` (``alpha`` the smooth force clamp,
    1 to rounding for torques far below the drive's 20000 N m), so
    ``target = q*(t_next) + (u(t_mid) + kd qd*(t_next)) / kp``, with ``*`` the optimised
    trajectory at the end of the substep and ``u`` at its middle. Off the trajectory the same
    targets add the drive's spring-damper feedback ``kp (q* - q) + kd (qd* - qd)``, which holds
    the joints on the optimised motion: what is left to drift is the balance of the whole body.
``torque``
    ``Control.tau = [0; u(t_mid)]`` with the drives off (strength 0): pure feed-forward, no
    feedback, every modelling difference integrates up.
"""

from __future__ import annotations

import time

import numpy as np

from ..character.articulation import forward_kinematics
from .trajectory import GaitTrajectory

PHYSICS_HZ = 75.0


def replay(traj: GaitTrajectory, *, cycles: int = 1, control: str = "drive", substeps: int = 8,
           physics_hz: float = PHYSICS_HZ, duration: float | None = None, hold: str = "substep") -> dict:
    """Re-simulate ``traj`` in Warp for ``cycles`` gait cycles (or ``duration`` seconds).

    ``hold``: ``substep`` (a new control every substep) or ``physics`` (one control per physics
    step, held over its substeps, as the 75 Hz Control of a Rollout).

    Returns ``report`` (drift numbers), ``q_sim`` (frames, nq) and ``q_opt`` at the physics
    steps, ``t`` (frames,), ``pos_sim``/``pos_opt`` (frames, nb, 3), ``grf_sim`` (frames, nfeet,
    3) the ground force on each foot at the simulated state after each physics step [N]."""
    import warp as wp

    from ..sim import Model, Simulator

    if control not in ("drive", "torque"):
        raise ValueError(f"replay control must be drive or torque, got {control!r}")
    art = traj.model.articulation
    wp.init()
    model = Model(art, options=traj.model.options, dtype="float64", device="cpu")
    sim = Simulator(model)
    T_end = cycles * traj.period if duration is None else float(duration)
    steps = int(round(T_end * physics_hz))
    h = 1.0 / physics_hz / substeps
    n_sub = steps * substeps
    t_sub = np.arange(n_sub + 1) * h
    # the optimised trajectory at substep ends and middles
    q_opt_sub = traj.q(t_sub)
    v_opt_sub = traj.v(t_sub)
    u_mid = traj.u(t_sub[:-1] + 0.5 * h)
    if hold == "physics":  # each physics step's control from its middle, held over its substeps
        mid = np.repeat(np.arange(steps) * substeps + substeps // 2, substeps)
        q_ctl, v_ctl = q_opt_sub[mid], v_opt_sub[mid]
        u_mid = traj.u(t_sub[mid])
    elif hold == "substep":
        q_ctl, v_ctl = q_opt_sub[1:], v_opt_sub[1:]
    else:
        raise ValueError(f"hold must be substep or physics, got {hold!r}")
    nv = art.dof_count
    kp = np.asarray(art.dof_stiffness, dtype=float)[6:]
    kd = np.asarray(art.dof_drive_damping, dtype=float)[6:]
    a, b = model.state(1), model.state(1)
    a.q.assign(q_opt_sub[:1])
    a.qd.assign(v_opt_sub[:1])
    c = model.control(1)
    if control == "drive":
        if np.any(kp <= 0):
            raise ValueError(f"{art.name}: drive replay needs every hinge driven")
        targets = np.zeros((n_sub, nv))
        targets[:, 6:] = q_ctl[:, 7:] + (u_mid + kd * v_ctl[:, 6:]) / kp
        c.strength.fill_(1.0)
    else:
        taus = np.zeros((n_sub, nv))
        taus[:, 6:] = u_mid
        c.strength.fill_(0.0)
    q_sim = [q_opt_sub[0].copy()]
    md = traj.model
    foot_of_point = np.full(model.contact_point_count, -1)
    for j, f in enumerate(md.contact_feet):
        foot_of_point[md.dyn.cp_body == art.body_index(f)] = j
    qd_sim = [v_opt_sub[0].copy()]
    t0 = time.perf_counter()
    for n in range(n_sub):
        if control == "drive":
            c.target.assign(targets[n: n + 1])
        else:
            c.tau.assign(taus[n: n + 1])
        sim.step(a, b, c, h)
        a, b = b, a
        if (n + 1) % substeps == 0:
            q_sim.append(a.q.numpy()[0].copy())
            qd_sim.append(a.qd.numpy()[0].copy())
    seconds = time.perf_counter() - t0
    q_sim, qd_sim = np.array(q_sim), np.array(qd_sim)
    q_opt = q_opt_sub[::substeps]
    # ground force on each foot at the simulated states: the contact law (continuous time) at
    # the state after each physics step (the step's friction is implicit in the velocity, so
    # this, not the step's explicit force, is the force that acted)
    fc = np.array(md.dyn.contact_forces.map(len(q_sim))(q_sim.T, qd_sim.T, 0.0))  # (ncp, 3 n)
    fc = fc.reshape(md.dyn.ncp, 3, len(q_sim), order="F").transpose(2, 0, 1)
    grf = np.stack([fc[:, foot_of_point == j].sum(1) for j in range(len(md.contact_feet))], 1)
    t = t_sub[::substeps]
    pos_sim, _ = forward_kinematics(art, q_sim)
    pos_opt, _ = forward_kinematics(art, q_opt)
    err = np.linalg.norm(pos_sim - pos_opt, axis=-1)  # (frames, nb)
    worst = np.unravel_index(np.argmax(err), err.shape)
    finite = bool(np.all(np.isfinite(q_sim)))
    report = {
        "control": control,
        "hold": hold,
        "cycles": cycles if duration is None else None,
        "duration_s": round(float(t[-1]), 4),
        "substeps": substeps,
        "substep_s": h,
        "max_body_drift_m": float(err.max()) if finite else None,
        "max_body_drift_at_s": float(t[worst[0]]) if finite else None,
        "max_body_drift_body": art.body_names[worst[1]] if finite else None,
        "mean_body_drift_m": float(err.mean()) if finite else None,
        "end_body_drift_m": float(err[-1].max()) if finite else None,
        "root_drift_end_m": float(np.linalg.norm(q_sim[-1, :3] - q_opt[-1, :3])) if finite else None,
        "within_5cm": bool(finite and err.max() <= 0.05),
        "seconds": round(seconds, 3),
    }
    return {"report": report, "t": t, "q_sim": q_sim, "q_opt": q_opt, "pos_sim": pos_sim, "pos_opt": pos_opt,
            "drift": err, "grf_sim": grf}
