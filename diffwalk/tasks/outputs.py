"""The end of a steering run: the test over random command schedules, the standing-drift test,
metrics.json, plots, the motion as BVH and a preview."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..rundir import jsonable, write_json
from .evaluate import run_schedules
from .learners import TEST_SEED, fall_height, schedules, steps_to_velocity_error
from .schedule import Segment
from .steering import SteeringEnv


def test(problem, art, tables, policy, *, count=None, seconds=None, record: int = 3) -> dict:
    """the test: ``count`` random schedules of ``seconds`` (test seeds), deterministic policy"""
    e = problem.evaluation
    count = e.test_schedules if count is None else count
    seconds = e.test_seconds if seconds is None else seconds
    sch = schedules(problem, count, seconds, TEST_SEED)
    env = SteeringEnv(art, tables, problem, worlds=count, seed=TEST_SEED, randomize=None, auto_commands=False)
    try:
        if hasattr(policy, "eval"):
            policy.eval()
        res = run_schedules(policy, env, sch, seconds, fall_height_m=fall_height(art, problem),
                            settle_seconds=e.settle_seconds, fall_window_seconds=e.fall_window_seconds,
                            record=min(record, count))
    finally:
        env.close()
    res["schedules"] = [[s.to_dict() for s in x] for x in sch]
    return res


def stand_test(problem, art, tables, policy, worlds: int = 4) -> dict:
    """standing still for ``evaluation.stand_seconds`` after a start on the standing reference:
    the root's horizontal drift (after the settle time) and falls"""
    e = problem.evaluation
    sch = [[Segment(seconds=e.stand_seconds + e.settle_seconds, mode="stand")] for _ in range(worlds)]
    env = SteeringEnv(art, tables, problem, worlds=worlds, seed=TEST_SEED + 77, randomize=None, auto_commands=False)
    try:
        res = run_schedules(policy, env, sch, e.stand_seconds + e.settle_seconds, fall_height_m=fall_height(art, problem),
                            settle_seconds=e.settle_seconds, record=0)
    finally:
        env.close()
    drift = [r.get("stand_drift_m") for r in res["segments"]]
    drift = [d for d in drift if d is not None]
    return {"seconds": e.stand_seconds, "worlds": worlds, "falls": res["summary"]["falls"],
            "drift_m": {"mean": float(sum(drift) / len(drift)), "worst": float(max(drift))} if drift else None}


def headline(s: dict) -> dict:
    g = lambda k: (s.get(k) or {}).get("mean")  # noqa: E731
    w = lambda k: (s.get(k) or {}).get("worst")  # noqa: E731
    return {"test/velocity_error_forward_m_s": g("forward/velocity_error_m_s"),
            "test/velocity_error_forward_worst_m_s": w("forward/velocity_error_m_s"),
            "test/velocity_error_backward_m_s": g("backward/velocity_error_m_s"),
            "test/velocity_error_sidestep_m_s": g("sidestep/velocity_error_m_s"),
            "test/velocity_error_look_m_s": g("look/velocity_error_m_s"),
            "test/velocity_error_moving_m_s": g("moving/velocity_error_m_s"),
            "test/facing_error_deg": g("moving/facing_error_deg"),
            "test/look_error_deg": g("moving/look_error_deg"),
            "test/stand_drift_m": g("stand/stand_drift_m"),
            "test/schedules": s["schedules"], "test/schedules_without_fall": s["schedules_without_fall"],
            "test/schedules_without_fall_at_switch": s["schedules_without_fall_at_switch"],
            "test/foot_switch_max_s": s.get("foot_switch_max_s"), "test/power_w": g("moving/power_w"),
            "test/contact_correlation": s.get("moving/contact_correlation"),
            "test/flight_fraction": s.get("moving/flight_fraction"),
            "test/arm_leg_correlation": s.get("moving/arm_leg_correlation"),
            "test/falls_by_mode": s.get("falls_by_mode"),
            "test/falls_at_switch_by_change": s.get("falls_at_switch_by_change")}


def targets(h: dict, stand: dict | None) -> dict:
    """the steering issue's targets (meaningful for steer_all on the walker at human strength)"""
    t = {}
    chk = lambda k, lim: None if h.get(k) is None else bool(h[k] <= lim)  # noqa: E731
    t["forward_velocity_le_0.10"] = chk("test/velocity_error_forward_m_s", 0.10)
    t["backward_velocity_le_0.15"] = chk("test/velocity_error_backward_m_s", 0.15)
    t["sidestep_velocity_le_0.15"] = chk("test/velocity_error_sidestep_m_s", 0.15)
    t["facing_le_10deg"] = chk("test/facing_error_deg", 10.0)
    t["look_le_15deg"] = chk("test/look_error_deg", 15.0)
    if stand and stand.get("drift_m"):
        t["stand_drift_le_5cm"] = bool(stand["drift_m"]["worst"] <= 0.05 and stand["falls"] == 0)
    n = h["test/schedules"]
    t["no_fall_at_switch_31_of_32"] = bool(h["test/schedules_without_fall"] >= n - max(1, n // 32))
    return t


def finish(problem, art, tables, out: Path, results: dict, t_run: float, progress: bool) -> dict:
    from ..motion.bvh import write_bvh
    from ..sim.export import clip_from_trajectory
    from ..learn.runfiles import write_history
    from ..learn.plots import preview
    from . import plots

    say = (lambda s: print(s, file=sys.stderr)) if progress else (lambda s: None)
    primary = "gradient" if "gradient" in results else "ppo"
    e = problem.evaluation
    summary: dict = {"problem": problem.source, "character": art.name, "strength": art.strength,
                     "method": problem.method, "seed": problem.seed,
                     "env_step": "one policy decision of one world",
                     "gaits": [g.name for g in tables.gaits]}
    tests = {}
    for method, r in results.items():
        say(f"{method}: test ({e.test_schedules} random command schedules x {e.test_seconds:g} s)")
        t0 = time.perf_counter()
        res = test(problem, art, tables, r["policy"])
        st = stand_test(problem, art, tables, r["policy"])
        tests[method] = res
        h = headline(res["summary"])
        sec = {"test": res["summary"], "stand_test": st, "validation_best": r.get("best_validation"),
               "time/env_steps": r["env_steps"], "time/wall_seconds": r["train_wall_seconds"],
               "time/test_seconds": time.perf_counter() - t0,
               "steps_to_velocity_error_0.2": steps_to_velocity_error(r["history"], 0.2), **h,
               "test/stand_test_drift_m": (st.get("drift_m") or {}).get("worst"),
               "test/stand_test_falls": st["falls"], "targets": targets(h, st)}
        for k in ("skipped_batches", "nan_world_resets", "command_switches", "target_respawns"):
            if k in r:
                sec[k] = r[k]
        summary[method] = sec
        write_json(out / f"test_{method}.json", jsonable({"segments": res["segments"], "schedules": res["schedules"]}))
    pm = summary[primary]
    for k in list(headline(tests[primary]["summary"])) + ["time/env_steps", "time/wall_seconds",
                                                          "test/stand_test_drift_m", "test/stand_test_falls"]:
        summary[k] = pm[k]
    summary["targets"] = pm["targets"]
    if len(results) == 2:
        g, p = summary["gradient"]["steps_to_velocity_error_0.2"], summary["ppo"]["steps_to_velocity_error_0.2"]
        c = {"gradient": g, "ppo": p}
        if g is not None and p is not None:
            c["ppo_over_gradient"] = p / g
        elif g is not None:
            c["ppo_over_gradient_at_least"] = summary["ppo"]["time/env_steps"] / g
            c["note"] = "PPO did not reach it within its budget: the ratio is a lower bound"
        summary["comparison"] = {"steps_to_velocity_error_0.2": c}
    # files
    hist = {m: r["history"] for m, r in results.items()}
    write_history(out, hist)
    name = Path(problem.source).stem if problem.source else "problem"
    plots.learning_curves(hist, out / "learning_curve.png", title=f"{art.name}, {name}: validation on "
                          f"{e.validation_schedules} random command schedules of {e.validation_seconds:g} s")
    tr = tests[primary]["trace"]
    shown = list(range(min(3, tr["xy"].shape[1])))
    plots.command_tracking(tr, shown, out / "commands.png",
                           title=f"{art.name}, {name} ({primary}): test schedules, commanded and achieved")
    plots.foot_contacts(tr, 0, out / "contacts.png", title=f"{art.name}, {name} ({primary}): test schedule 0")
    plots.power(tr, shown, out / "power.png", title=f"{art.name}, {name} ({primary}): mechanical power")
    q = tests[primary]["q"][:, 0]
    qr = tests[primary]["q_ref"][:, 0]
    hz = problem.env.physics_hz
    write_bvh(clip_from_trajectory(art, q, hz, source=f"diffwalk train {name} ({primary}), test schedule 0"),
              out / "motion.bvh")
    write_bvh(clip_from_trajectory(art, qr, hz, source=f"diffwalk train {name}: commanded reference of schedule 0"),
              out / "reference.bvh")
    preview(art, q, qr, out / "preview.png", frames=e.preview_frames, hz=hz, seconds=min(e.test_seconds, 6.0))
    summary["time/run_wall_seconds"] = time.perf_counter() - t_run
    write_json(out / "metrics.json", jsonable(summary))
    h = pm
    fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
    print(f"{out}: {h['test/schedules_without_fall']}/{h['test/schedules']} schedules without a fall; velocity error "
          f"forward {fmt(h['test/velocity_error_forward_m_s'], '.3f')} m/s, backward "
          f"{fmt(h['test/velocity_error_backward_m_s'], '.3f')}, sidestep {fmt(h['test/velocity_error_sidestep_m_s'], '.3f')}"
          f"; facing {fmt(h['test/facing_error_deg'], '.1f')} deg; stand drift "
          f"{fmt((pm['stand_test'].get('drift_m') or {}).get('worst'), '.3f')} m; {h['time/env_steps']} env steps, "
          f"{h['time/wall_seconds'] / 60:.1f} min ({primary})")
    return summary
