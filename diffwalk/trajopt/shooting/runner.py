"""Running a shooting problem end to end: setup, solve, replay, outputs.

The run directory (``diffwalk trajopt PROBLEM.yaml --out DIR`` for a problem with
``method: shooting | multiple_shooting``):

- ``controls.npz``: the optimised control of every physics step (drive targets, strengths,
  torques), the knots, the start state
- ``motion.bvh``: the open-loop Warp replay of those controls on the character's skeleton
- ``reference.npz``: the replay as a Reference (``diffwalk imitate DIR/reference.npz``)
- ``convergence.png``, ``tracking.png`` (with a reference), ``com.png``, ``torques.png``
- ``report.json``: objective and its terms, largest defect and constraint violation,
  evaluations (forward and backward passes), seconds, the replay's posture and root path errors
  against the reference, its drift from the optimised states, the centre of mass's rise and
  travel, the peak torque per joint
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ...rundir import atomic_npz, jsonable, write_json


def solve_shooting(prob, log=None, tick=None, setup=None):
    """(transcription, solver result); ``setup`` from :func:`make_setup` (made when None)"""
    from .setup import make_setup
    from .solvers import solve
    from .transcription import Transcription

    log = log or (lambda m: None)
    st = setup or make_setup(prob, log)
    t0 = time.perf_counter()
    tr = Transcription(prob, st)
    log(f"{prob.method}: {tr.S} segment(s) of {tr.L} physics steps, {tr.K} control knots x {tr.nc}, "
        f"{tr.n} variables, {tr.n_eq} defects, {tr.n_in} inequality rows (built in {time.perf_counter() - t0:.1f} s)")
    res = solve(tr, prob.solver, log=log, tick=tick)
    return tr, res


def run_shooting(prob, out: Path, *, log=None, tick=None, setup=None) -> dict:
    from ...motion.bvh import write_bvh
    from ...sim.export import clip_from_trajectory
    from .replay import metrics, reference_from_replay, replay

    log = log or (lambda m: None)
    out = Path(out)
    t_all = time.perf_counter()
    tr, res = solve_shooting(prob, log, tick, setup)
    log(f"{res['algorithm']}: {res['status']}, objective {res['objective']:.5g}, largest defect "
        f"{res['max_defect']:.2e}, {res['evaluations']} evaluations in {res['seconds']:.1f} s")
    rp = replay(tr, res["x"], prob.replay.extra_seconds)
    rm = metrics(tr, rp)
    solve_rep = {k: v for k, v in res.items() if k not in ("x", "history")}
    solve_rep["backward_passes"] = tr.backward_passes + res.get("window", {}).get("evaluations", 0)
    solve_rep["forward_passes"] = tr.evaluations
    solve_rep["seconds_in_evaluations"] = round(tr.seconds, 3)
    report = {"problem": prob.source, "method": prob.method, "character": tr.art.name, "strength": tr.art.strength,
              "horizon_steps": tr.N, "physics_hz": prob.physics_hz, "segments": tr.S, "knots": tr.K,
              "variables": tr.n, "defect_rows": tr.n_eq, "inequality_rows": tr.n_in,
              "notes": tr.setup.notes, "solve": solve_rep,
              "replay": {k: v for k, v in rm.items() if not k.endswith("_by_step")}, "files": []}
    files = []
    ctl = rp["controls"]
    _save_npz(out / "controls.npz", target=ctl["target"], strength=ctl["strength"], tau=ctl["tau"],
              knots=ctl["knots"], q0=ctl["q0"], qd0=ctl["qd0"], x=res["x"], dt=np.array(tr.dt),
              hold=np.array(tr.hold), substeps=np.array(prob.substeps))
    files.append("controls.npz")
    if rm["finite"]:
        write_bvh(clip_from_trajectory(tr.art, rp["q"], prob.physics_hz, source=f"diffwalk trajopt {prob.source}"),
                  out / "motion.bvh")
        files.append("motion.bvh")
        ref = reference_from_replay(tr, rp, source=str(prob.source),
                                    info=jsonable({"trajopt": solve_rep, "replay": report["replay"]}))
        ref.save(out / "reference.npz")
        files.append("reference.npz")
    from .plots import plot_com, plot_convergence, plot_torques, plot_tracking

    files.append(plot_convergence(res["history"], out / "convergence.png").name)
    if tr.ref is not None and rm["finite"]:
        files.append(plot_tracking(tr, rp, rm, out / "tracking.png").name)
    if rm["finite"]:
        files.append(plot_com(tr, rp, out / "com.png").name)
        files.append(plot_torques(tr, rp, out / "torques.png").name)
    files.append("report.json")
    report["files"] = files
    report["total_seconds"] = round(time.perf_counter() - t_all, 2)
    write_json(out / "report.json", jsonable(report))
    return {"report": report, "transcription": tr, "result": res, "replay": rp, "metrics": rm}


def _save_npz(path: Path, **arrays) -> Path:
    return atomic_npz(path, **arrays)
