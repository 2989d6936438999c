"""Running a gait problem end to end (``diffwalk trajopt``, the benchmarks and the tests)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ..rundir import jsonable, write_json


def load_art(prob):
    from ..character import load_character

    name = prob.character
    p = Path(name)
    if not p.is_absolute() and (Path(prob.base_dir) / p).suffix in (".yaml", ".yml", ".xml") \
            and (Path(prob.base_dir) / p).exists():
        name = str(Path(prob.base_dir) / p)
    return load_character(name)


def setup(prob, log=None):
    """(articulation, GaitModel, MirrorMap, CyclicMotion or None, clip start [s], notes)"""
    from .gaitmodel import GaitModel
    from .mirror import mirror_maps
    from .warmstart import clip_motion, clip_start_time

    log = log or (lambda m: None)
    notes = []
    art = load_art(prob)
    t0 = time.perf_counter()
    model = GaitModel(art)
    log(f"CasADi model of {art.name}: {time.perf_counter() - t0:.1f} s")
    mirror = mirror_maps(art)
    motion, start = None, 0.0
    path = prob.clip_path()
    if path is not None:
        try:
            motion, how = clip_motion(path, art, reverse=prob.clip_reversed())
            start = clip_start_time(motion, prob.warm_start.start)
            notes.append(f"clip {path} retargeted by {how}")
        except ImportError as e:  # pragma: no cover - only before the retargeter lands
            notes.append(f"clip {path} not used ({e}); standing start")
    return art, model, mirror, motion, start, notes


def initial_guess(ocp, prob, motion, start):
    from .warmstart import Guesser

    gs = Guesser(ocp)
    lo, hi = ocp.T_bounds
    if motion is not None:
        T0 = float(np.clip(ocp.clip_half_period(), lo, hi))
    else:
        T0 = 0.5 * (lo + hi)
    if prob.warm_start.source == "clip" and motion is not None:
        return gs.from_clip(motion, start, T0), "clip"
    if prob.warm_start.source == "steps":
        return gs.stepping(T0), "steps"
    return gs.standing(T0), "standing"


def solve_problem(prob, log=None, setup_result=None):
    """build and solve (through the contact homotopy, if the problem has one); returns (ocp,
    solution, setup tuple, warm start name). The solution's report sums the stages' solves."""
    from ..sim.model import SimOptions
    from .gait import GaitOCP
    from .gaitmodel import GaitModel

    log = log or (lambda m: None)
    art, model, mirror, motion, start, notes = setup_result or setup(prob, log)
    if prob.warm_start.source == "clip" and motion is None:
        prob = prob.replace(**{"warm_start.source": "standing"})
    stages = list(prob.solver.homotopy) + [None]
    deadline = time.perf_counter() + prob.solver.max_seconds  # one budget for every stage
    x = lam_g = lam_x = None
    reports = []
    how = None
    for k, st in enumerate(stages):
        md = model if st is None else GaitModel(art, dataclasses.replace(model.options, **st))
        ocp = GaitOCP(prob, md, mirror, motion, start)
        ocp.deadline = deadline
        if st is not None and prob.solver.homotopy_tol:
            ocp.extra_ipopt = {"tol": prob.solver.homotopy_tol}  # a smoothed stage only starts the next
        name = "simulator contact" if st is None else f"smoothed contact {st}"
        if k == 0:
            log(f"collocation problem ({prob.mesh.method}, {prob.mesh.intervals} intervals): {ocp.nz} variables, "
                f"{ocp.ng} constraints, built in {ocp.t_build:.1f} s")
            x0, how = initial_guess(ocp, prob, motion, start)
            log(f"solving from the {how} warm start (IPOPT, {prob.solver.hessian} Hessian), {name}...")
            sol = ocp.solve(x0, log=log)
        else:
            log(f"stage {k + 1}: {name}, from the previous stage's solution...")
            sol = ocp.solve(x, log=log, lam_g0=lam_g, lam_x0=lam_x, plan=[(prob.solver.hessian, prob.solver.max_iter)])

        reports.append(sol.report)
        x, lam_g, lam_x = ocp.to_x(sol.z), sol.lam_g, sol.lam_x
    r = sol.report
    if len(reports) > 1:
        r["stages"] = [{"contact": (st or "simulator"), "status": rr["status"], "iterations": rr["iterations"],
                        "seconds": rr["seconds"], "cpu_seconds": rr["cpu_seconds"]} for st, rr in zip(stages, reports)]
        r["iterations"] = int(sum(rr["iterations"] for rr in reports))
        r["cpu_seconds"] = round(sum(rr["cpu_seconds"] for rr in reports), 3)
        fe = sum(rr["function_evaluation_share"] * rr["seconds"] for rr in reports)
        r["seconds"] = round(sum(rr["seconds"] for rr in reports), 3)
        r["function_evaluation_share"] = round(fe / r["seconds"], 3) if r["seconds"] > 0 else None
        r["setup_seconds"] = round(sum(rr["setup_seconds"] for rr in reports), 3)
        r["function_evaluation_seconds"] = {k: round(sum(rr["function_evaluation_seconds"][k] for rr in reports), 3)
                                            for k in r["function_evaluation_seconds"]}
    r["warm_start"] = how
    r["notes"] = notes
    return ocp, sol, (art, model, mirror, motion, start, notes), how


def run_problem(prob, out: Path, *, replay: bool = True, log=None, prepared=None) -> dict:
    """solve ``prob`` and write the run directory ``out`` (see ``diffwalk.trajopt.cli``)"""
    from ..motion.bvh import write_bvh
    from ..sim.export import clip_from_trajectory
    from .outputs import (contact_timing, gait_reference, plot_contacts, plot_ground_forces, plot_joint_angles,
                          sample_times)
    from .replay import replay as do_replay
    from .trajectory import GaitTrajectory

    log = log or (lambda m: None)
    out = Path(out)
    t_all = time.perf_counter()
    ocp, sol, (art, model, mirror, motion, start, notes), how = solve_problem(prob, log, prepared)
    r = sol.report
    log(f"IPOPT: {r['status']}, {r['iterations']} iterations, {r['seconds']:.1f} s")
    traj = GaitTrajectory(sol, model, mirror)
    timing = contact_timing(traj)
    clip_fs = motion.foot_switch_period() if motion is not None else None
    gait = {
        "half_period_s": float(sol.T),
        "stride_m": float(traj.stride),
        "speed_m_s": float(traj.stride / sol.T),
        "velocity_m_s": [float(v) for v in traj.velocity],  # (x forward, y left) over the cycle
        "foot_switch_period_s": timing["foot_switch_period_s"],
        "clip_foot_switch_period_s": clip_fs,
        "foot_switch_period_vs_clip": (timing["foot_switch_period_s"] / clip_fs - 1.0)
        if (clip_fs and timing["foot_switch_period_s"]) else None,
        "contact_timing": timing,
        "max_torque_n_m": float(np.abs(sol.U).max()),
    }
    # how physical the motion is between the collocation points: the equations of motion's
    # residual along the interpolated trajectory at 600 Hz, in body weights
    tt = np.arange(0.0, traj.span, 1.0 / 600.0)  # the solved span: a half cycle (mirrored) or the cycle
    dd = np.abs(traj.dynamics_defect(tt)) / (model.total_mass * 9.81)
    gait["interpolated_dynamics_residual_bw"] = {"max": float(dd.max()), "rms": float(np.sqrt((dd ** 2).mean()))}
    report = {"problem": prob.source, "character": art.name, "solve": r, "gait": gait, "files": []}
    files = []
    _save_npz(out / "solution.npz", x=ocp.to_x(sol.z), z=sol.z, lam_g=sol.lam_g, lam_x=sol.lam_x, T=sol.T)
    files.append("solution.npz")
    ref = gait_reference(traj, source=str(prob.source), info=jsonable({"trajopt": r, "gait": gait}))
    ref.save(out / "reference.npz")
    files.append("reference.npz")
    t, fps = sample_times(traj, cycles=2)
    write_bvh(clip_from_trajectory(art, traj.q(t), fps, source=f"diffwalk trajopt {prob.source}"), out / "gait.bvh")
    files.append("gait.bvh")
    rp = None
    if replay:
        rp = do_replay(traj, cycles=prob.replay.cycles, control=prob.replay.control, substeps=prob.replay.substeps)
        report["replay"] = rp["report"]
        write_bvh(clip_from_trajectory(art, rp["q_sim"], 75.0, source="diffwalk trajopt replay"), out / "replay.bvh")
        files.append("replay.bvh")
        log(f"Warp replay: largest body drift {rp['report']['max_body_drift_m']} m")
    plot_joint_angles(traj, out / "joint_angles.png", motion, start)
    plot_ground_forces(traj, out / "ground_forces.png", rp)
    plot_contacts(traj, out / "contacts.png", timing, motion, start)
    files += ["joint_angles.png", "ground_forces.png", "contacts.png", "report.json"]
    report["files"] = files
    report["total_seconds"] = round(time.perf_counter() - t_all, 2)
    write_json(out / "report.json", jsonable(report))
    return {"report": report, "solution": sol, "trajectory": traj, "ocp": ocp}


def _save_npz(path: Path, **arrays) -> Path:
    """numpy arrays to ``path``, written to a temporary name and renamed"""
    from ..rundir import atomic_npz

    return atomic_npz(path, **arrays)
