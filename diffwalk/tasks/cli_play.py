"""``diffwalk play RUN --commands SCHEDULE.yaml``: steer a trained controller live.

Runs the run's policy (``policy.pt``, or PPO's with ``--method ppo``) through a command
schedule (:mod:`diffwalk.tasks.schedule`; ``problems/schedule_tour.yaml``: stand, forward,
sidestep, backwards, a turn to a target behind, looking left while walking, stand) and reports
per segment the velocity and facing error, the look error, falls at the switches, the
foot-switch intervals and the mean power; writes ``play/<schedule>/`` in the run directory (or
``--out``): ``play.json``, ``motion.bvh``, ``reference.bvh``, ``commands.png``, ``contacts.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UsageError
from ..rundir import jsonable, make_run_dir, write_json


def add_arguments(parser) -> None:
    parser.add_argument("run", help="a diffwalk train run directory (a steering problem)")
    parser.add_argument("--commands", required=True, metavar="SCHEDULE.yaml", help="the command schedule")
    parser.add_argument("--method", choices=("gradient", "ppo"), default=None,
                        help="which policy of the run (default: gradient where it has one)")
    parser.add_argument("--out", default=None, help="output directory (default RUN/play/<schedule name>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing output directory")
    parser.add_argument("--format", choices=("text", "json"), default="text",
                        help="text: a table per segment (default); json: the report on stdout")


def load_policy(run: Path, prob, art, obs_size: int, act_size: int, method: str | None):
    from ..learn.policy import MLPPolicy
    from ..rundir import error_line, load_weights

    if method is None:
        method = "gradient" if (run / "policy.pt").is_file() else "ppo"
    path = run / ("policy.pt" if method == "gradient" else "ppo_policy.pt")
    if not path.is_file():
        raise UsageError(f"{run}: no {path.name}: the run has no finished {method} policy")
    sd = load_weights(path, "cannot read the policy")
    if method == "gradient":
        policy = MLPPolicy(obs_size, act_size, prob.policy)
        try:
            policy.load_state_dict(sd)
        except RuntimeError as e:
            raise UsageError(f"{path}: not a policy of this run's problem: {error_line(e)}") from None
        policy.eval()
        return policy, method
    from ..learn.ppo import ppo_policy_from_state_dict

    return ppo_policy_from_state_dict(sd, prob.policy, obs_size, act_size), method


def run(args) -> int:
    import warp as wp

    from ..character import load_character
    from ..learn.plots import preview
    from ..motion.bvh import write_bvh
    from ..sim.export import clip_from_trajectory
    from . import plots
    from .cli_train import load_problem_of_run
    from .evaluate import run_schedules
    from .learners import fall_height
    from .library import build_library
    from .schedule import load_schedule, segment_starts
    from .steering import SteeringEnv

    wp.config.log_level = wp.LOG_WARNING
    run_dir = Path(args.run)
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: no such run directory")
    schedule = load_schedule(args.commands)  # a bad schedule fails before anything is written
    prob = load_problem_of_run(run_dir)
    art = load_character(prob.character).with_strength(prob.strength)
    import torch

    tables, _ = build_library(prob, art, prob.env.for_character(art).physics_hz,
                              dtype=torch.float64 if prob.env.dtype == "float64" else torch.float32,
                              log=lambda s: None)
    env = SteeringEnv(art, tables, prob, worlds=1, seed=0, randomize=None, auto_commands=False)
    policy, method = load_policy(run_dir, prob, art, env.observation_size, env.action_size, args.method)
    seconds = float(segment_starts(schedule)[-1])
    e = prob.evaluation
    res = run_schedules(policy, env, [schedule], seconds, fall_height_m=fall_height(art, prob),
                        settle_seconds=e.settle_seconds, fall_window_seconds=e.fall_window_seconds, record=1)
    env.close()
    name = Path(args.commands).stem
    out = make_run_dir(args.out if args.out else run_dir / "play" / name, "play", args.overwrite)
    hz = prob.env.for_character(art).physics_hz
    write_bvh(clip_from_trajectory(art, res["q"][:, 0], hz, source=f"diffwalk play {run_dir} {args.commands}"),
              out / "motion.bvh")
    write_bvh(clip_from_trajectory(art, res["q_ref"][:, 0], hz, source="commanded reference"), out / "reference.bvh")
    plots.command_tracking(res["trace"], [0], out / "commands.png", title=f"{art.name} ({method}): {name}")
    plots.foot_contacts(res["trace"], 0, out / "contacts.png", title=f"{art.name} ({method}): {name}")
    preview(art, res["q"][:, 0], res["q_ref"][:, 0], out / "preview.png", frames=8, hz=hz, seconds=seconds)
    report = {"run": str(run_dir), "method": method, "schedule": str(args.commands),
              "segments": res["segments"], "summary": res["summary"]}
    write_json(out / "play.json", jsonable(report))
    if args.format == "json":
        import json

        print(json.dumps(jsonable(report)))
        return 0
    fmt = lambda v, f: "   -" if v is None else format(v, f)  # noqa: E731
    print(f"{'seg':>3} {'mode':>8} {'speed':>5} {'from_s':>6}  {'v_err':>6} {'facing':>6} {'look':>6} {'drift':>6} "
          f"{'switch_max':>10} {'power_W':>7} fell")
    for r in res["segments"]:
        sp = "    -" if r["mode"] == "stand" else f"{r['speed']:>5.2f}"
        print(f"{r['segment']:>3} {r['mode']:>8} {sp} {r['start_s']:>6.1f}  "
              f"{fmt(r.get('velocity_error_m_s'), '6.3f')} {fmt(r.get('facing_error_deg'), '6.1f')} "
              f"{fmt(r.get('look_error_deg'), '6.1f')} {fmt(r.get('stand_drift_m'), '6.3f')} "
              f"{fmt(r.get('foot_switch_max_s'), '10.2f')} {fmt(r.get('power_w'), '7.0f')} "
              f"{_fell(r)}")
    s = res["summary"]
    print(f"{out}: {s['falls']} fall(s); {s['switches']} switches, "
          f"{'no fall at a switch' if s['schedules_without_fall_at_switch'] == 1 else 'a fall at a switch'}",
          file=sys.stderr)
    return 0


def _fell(row: dict) -> str:
    """'no', or where in its segment the fall came ('at switch' within the fall window after it)"""
    if row.get("after_fall"):
        return "-"
    if not row["fell"]:
        return "no"
    when = f" ({row['fell_after_s']:.1f} s in)" if row.get("fell_after_s") is not None else ""
    return ("at switch" if row["fell_at_switch"] else "yes") + when
