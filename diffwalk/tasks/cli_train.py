"""``diffwalk train PROBLEM.yaml``: learn the controller a problem file asks for.

Examples::

    diffwalk train problems/steer_all.yaml --out runs/steer     # one controller for every command
    diffwalk train problems/steer_forward.yaml --quick           # a smoke run with every output
    diffwalk train problems/steer_all.yaml --method both         # gradients and PPO, one plot
    diffwalk train problems/imitate_walk.yaml                    # an imitation problem (as imitate)
    diffwalk train problems/steer_all.yaml --out runs/steer --resume

A steering problem's run directory (a new one; an existing --out is refused unless
``--overwrite`` or ``--resume``):

- ``problem.yaml`` / ``problem.json``: the resolved problem; ``gaits.json``: the gait library and how fast
  the commanded reference slides its stance feet per mode and speed;
- ``policy.pt`` (the best validation's), ``policy_last.pt``, ``checkpoint.pt`` (``--resume``),
  ``ppo_policy.pt`` / ``ppo_checkpoint.pt`` with PPO;
- ``metrics.json``: the test over random command schedules (seeds never trained or validated
  on): velocity, facing and look errors by mode, standing drift, falls at switches, foot-switch
  intervals, power; the validation; environment steps and time; with ``--method both`` the
  environment steps each method needed to reach a velocity error of 0.2 m/s;
- ``history.csv``, ``tensorboard/``; ``learning_curve.png`` (both methods in one plot),
  ``commands.png`` (commanded vs achieved velocity and facing), ``contacts.png`` (the feet's
  contact diagram), ``power.png``; ``motion.bvh`` (the first test schedule) and ``preview.png``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import torch

from ..errors import UsageError
from ..rundir import jsonable, make_run_dir, write_json


def add_arguments(parser) -> None:
    parser.add_argument("problem", help="a learning problem file (problems/steer_*.yaml, task: steer | imitate)")
    parser.add_argument("--out", default=None, help="run directory (default runs/train-<time>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing --out")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--quick", action="store_true", help="a small configuration (< 5 min) with every output")
    parser.add_argument("--method", choices=("gradient", "ppo", "both"), default=None,
                        help="gradient: through the simulator; ppo; both in one run (default: the problem's)")
    parser.add_argument("--seed", type=int, default=None, help="random seed of training (default: the problem's)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, metavar="SEED",
                        help="one run per seed in --out/seed-<s>, and their distribution (mean, worst) in "
                             "--out/seeds.md")
    parser.add_argument("--steps", type=int, default=None, help="environment-step budget of each method")
    parser.add_argument("--minutes", type=float, default=None, help="wall-time budget of each method")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a problem value, e.g. --set gradient.lr=3e-4 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


SEED_HEADLINE = (
    ("test/velocity_error_forward_m_s", "velocity error, forward [m/s]", True),
    ("test/velocity_error_backward_m_s", "velocity error, backwards [m/s]", True),
    ("test/velocity_error_sidestep_m_s", "velocity error, sidesteps [m/s]", True),
    ("test/velocity_error_look_m_s", "velocity error, looking elsewhere [m/s]", True),
    ("test/facing_error_deg", "facing error [deg]", True),
    ("test/look_error_deg", "look error [deg]", True),
    ("test/stand_drift_m", "standing drift in the schedules [m]", True),
    ("test/stand_test_drift_m", "standing drift over the stand test, worst [m]", True),
    ("test/schedules_without_fall", "schedules without a fall", False),
    ("test/schedules_without_fall_at_switch", "schedules without a fall at a switch", False),
    ("test/foot_switch_max_s", "longest foot-switch interval [s]", True),
    ("test/power_w", "mean power [W]", True),
    ("time/env_steps", "environment steps", True),
    ("time/wall_seconds", "training wall time [s]", True),
)


def _overrides(args) -> dict:
    import yaml

    over = {}
    if args.method is not None:
        over["method"] = args.method
    if args.seed is not None:
        over["seed"] = args.seed
    if args.steps is not None:
        over.update({"gradient.max_env_steps": args.steps, "ppo.max_env_steps": args.steps})
    if args.minutes is not None:
        over.update({"gradient.max_minutes": args.minutes, "ppo.max_minutes": args.minutes})
    for kv in args.set:
        if "=" not in kv:
            raise UsageError(f"--set {kv!r}: expected KEY=VALUE")
        k, v = kv.split("=", 1)
        over[k.strip()] = yaml.safe_load(v)
    return over


def resolve(args):
    from ..problems import load
    from ..rewards.config import ConfigError
    from .problem import SteerProblem, quick_problem

    prob = load(args.problem, expect="learn")
    if not isinstance(prob, SteerProblem):
        return prob
    try:
        if args.quick:
            prob = quick_problem(prob)
        over = _overrides(args)
        if over:
            prob = prob.override(over)
    except ConfigError as e:
        raise UsageError(str(e)) from None
    return prob


def _run_imitation(cfg, args) -> int:
    """an imitation problem runs as ``diffwalk imitate`` with the file's configuration"""
    import argparse

    from ..learn import imitate

    ns = argparse.Namespace(clip=cfg.clip, character=None, strength=None, method=args.method, quick=args.quick,
                            out=args.out, overwrite=args.overwrite, resume=args.resume, seed=args.seed,
                            seeds=getattr(args, "seeds", None),
                            steps=args.steps, minutes=args.minutes, config=None, set=list(args.set),
                            no_robustness=False, no_progress=args.no_progress, base_config=cfg)
    return imitate.run(ns)


def _save_problem(prob, out: Path) -> None:
    import yaml

    from ..rundir import atomic_write_text

    d = prob.to_dict()
    atomic_write_text(out / "problem.yaml", yaml.safe_dump(d, sort_keys=False))
    atomic_write_text(out / "problem.json", json.dumps(d, indent=1))


def load_problem_of_run(run: Path):
    from ..rewards.config import ConfigError
    from .problem import SteerProblem

    p = run / "problem.json"
    if not p.is_file():
        raise UsageError(f"{run}: no problem.json: not a diffwalk train run directory")
    try:
        d = json.loads(p.read_text())
        prob = SteerProblem.from_dict(d, where=str(p))
    except (ConfigError, ValueError, TypeError) as e:
        raise UsageError(f"{p}: {e}") from None
    return prob


def run(args) -> int:
    import warp as wp

    from ..learn.imitate import for_character
    from .learners import run_gradient, run_ppo
    from .library import SLIP_WARN_M_S, build_library, reference_foot_slip

    wp.config.log_level = wp.LOG_WARNING
    if getattr(args, "seeds", None):
        from ..learn.seeds import run_seeds

        if not hasattr(resolve(args), "commands"):
            return _run_imitation(resolve(args), args)
        return run_seeds(args, run, headline=SEED_HEADLINE,
                         title=lambda m, n: f"{m['character']} ({m['strength']} strength), {m['problem']}: "
                                            f"{n} training seeds")
    t_run = time.perf_counter()
    ckpt = None
    if args.resume:
        from ..rundir import resume_run_dir

        out = resume_run_dir(args.out)
        if (out / "config.json").is_file() and not (out / "problem.json").is_file():
            from ..problems import load

            return _run_imitation(load(args.problem, expect="learn"), args)
        if (out / "problem.json").is_file():
            prob = load_problem_of_run(out)
            over = {k: v for k, v in _overrides(args).items() if k.endswith(("max_env_steps", "max_minutes"))}
            prob = prob.override(over) if over else prob
        else:  # killed before it wrote its problem: start it again from the command line
            prob = resolve(args)
            if not hasattr(prob, "commands"):
                return _run_imitation(prob, args)
        from ..learn.runfiles import existing_checkpoint

        ckpt = existing_checkpoint(out)  # None: killed before its first checkpoint, which starts it again
    else:
        prob = resolve(args)
        if not hasattr(prob, "commands"):
            return _run_imitation(prob, args)
        out = None
    prob, art = for_character(prob)
    env_cfg = prob.env
    progress = not args.no_progress
    tables, gait_info = build_library(prob, art, env_cfg.physics_hz,
                                      dtype=torch.float64 if env_cfg.dtype == "float64" else torch.float32,
                                      log=(lambda s: print(s, file=sys.stderr)) if progress else (lambda s: None))
    if out is None:
        out = make_run_dir(args.out, "train", args.overwrite)
    _save_problem(prob, out)
    slip = reference_foot_slip(prob, art, tables, env_cfg.physics_hz)
    write_json(out / "gaits.json", {"gaits": gait_info, "reference_foot_slip": slip})
    sliding = [f"{r['mode']} {r['speed_m_s']:.2f} m/s: {r['stance_foot_speed_m_s']:.2f}" for r in slip
               if (r["stance_foot_speed_m_s"] or 0.0) > SLIP_WARN_M_S]
    if sliding:
        print(f"note: the commanded reference slides a stance foot (m/s) at {'; '.join(sliding)} "
              f"(gaits.json; see style.speed_blend and style.cadence)", file=sys.stderr)
    print(f"{out}: training {prob.source or 'the problem'} ({art.name}, drives {art.strength}, {prob.method})",
          file=sys.stderr)
    methods = ["gradient", "ppo"] if prob.method == "both" else [prob.method]
    results = {}
    for m in methods:
        results[m] = (run_gradient(prob, art, tables, out, ckpt, progress) if m == "gradient"
                      else run_ppo(prob, art, tables, out, args.resume, progress))
    from .outputs import finish

    finish(prob, art, tables, out, results, t_run, progress)
    if args.quick:
        print(f"{out}: --quick is a smoke run ({prob.gradient.max_env_steps} steps): its controller is not "
              f"expected to follow the commands; drop --quick for one that does", file=sys.stderr)
    return 0


__all__ = ["add_arguments", "run", "resolve", "load_problem_of_run", "jsonable"]
