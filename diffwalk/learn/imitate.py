"""``diffwalk imitate CLIP``: turn a motion clip into a controller that performs it in physics.

    diffwalk imitate mocap/walk.bvh                       # gradient method, default budget
    diffwalk imitate mocap/walk.bvh --quick               # a small run (< 5 min) with every output
    diffwalk imitate mocap/walk.bvh --method both         # gradient and the PPO baseline, side by side
    diffwalk imitate mocap/walk.bvh --out runs/w --resume # continue an interrupted run

The clip is retargeted to the character (``diffwalk.motion.retarget``), looped with a blended
seam at the physics rate (:mod:`diffwalk.learn.playback`), and a torch MLP policy is trained to
track it: ``--method gradient`` with analytic gradients through the Warp simulator
(:mod:`diffwalk.learn.train`), ``--method ppo`` with stable-baselines3's PPO on the same
simulator, observations, actions and rewards (:mod:`diffwalk.learn.ppo`), ``both`` runs both in
one run and plots their learning curves together. One environment step = one policy decision
of one world (5 physics steps at 75 Hz).

The run directory (``--out``, default ``runs/imitate-<time>``; an existing non-empty one is
refused unless ``--overwrite`` or ``--resume``):

- ``config.yaml``, ``config.json``: the resolved configuration
- ``reference.npz``: the retargeted reference (``diffwalk.motion.reference.Reference``)
- ``policy.pt``: the policy's ``state_dict`` (``torch.load(..., weights_only=True)``), the one
  with the best periodic evaluation (most of 16 phase starts without a fall, then the longest
  without a fall from the start pose, then the lowest pose error); ``policy_last.pt``: the
  last iterate; with PPO
  ``ppo_policy.pt`` (weights and observation statistics) and ``ppo_checkpoint.zip`` (SB3)
- ``checkpoint.pt``: training state for ``--resume``
- ``metrics.json``: ``eval/pose_error_m``, ``eval/deepmimic_reward``,
  ``eval/seconds_without_fall`` over a looped playback of ``eval.seconds`` (20 s) from the
  start pose, ``time/env_steps``, ``time/wall_seconds``, per method and compared; also
  ``eval/starts_without_fall``: the share of 16 playbacks from phases spread over the cycle
  that run as long without falling (a robustness check)
- ``motion.bvh``: the simulated motion on the character's skeleton (opens in Blender)
- ``learning_curve.png`` (both methods in one plot with ``--method both``),
  ``per_joint_error.png``, ``preview.png`` (the character beside the reference in grey),
  ``history.csv``
- ``tensorboard/``: TensorBoard events (``tensorboard --logdir RUN/tensorboard``)
"""

from __future__ import annotations

import copy
import csv
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ..errors import UsageError
from ..rundir import jsonable, make_run_dir, write_json
from .config import ConfigError, ImitateConfig, quick_config, save_config

ENV_STEP = "one policy decision of one world: 5 physics steps at 75 Hz (1/15 s simulated), 40 substeps"


def add_arguments(parser) -> None:
    parser.add_argument("clip", help="motion clip (BVH, DeepMimic .txt) or a reference .npz")
    parser.add_argument("--character", default=None, help="built-in name or character file (default walker)")
    parser.add_argument("--method", choices=("gradient", "ppo", "both"), default=None,
                        help="gradient (default): analytic gradients through the simulator; ppo: the PPO "
                             "baseline; both: both in one run, compared")
    parser.add_argument("--quick", action="store_true", help="a small configuration (< 5 min) with every output")
    parser.add_argument("--out", default=None, help="run directory (default runs/imitate-<time>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing --out")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--steps", type=int, default=None, help="environment-step budget of each method")
    parser.add_argument("--minutes", type=float, default=None, help="wall-time budget of each method")
    parser.add_argument("--config", default=None, help="a YAML configuration file (see config.yaml of a run)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a configuration value, e.g. --set gradient.lr=3e-4 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


# ------------------------------------------------------------------------------------------


def _parse_value(v: str):
    import yaml

    return yaml.safe_load(v)


def resolve_config(args) -> ImitateConfig:
    cfg = ImitateConfig.load(args.config) if args.config else ImitateConfig()
    ch = {"clip": str(args.clip)}
    if args.character is not None:
        ch["character"] = args.character
    if args.method is not None:
        ch["method"] = args.method
    if args.seed is not None:
        ch["seed"] = args.seed
    cfg = cfg.override(ch)
    if args.quick:
        cfg = quick_config(cfg)
    over = {}
    if args.steps is not None:
        over["gradient.max_env_steps"] = args.steps
        over["ppo.max_env_steps"] = args.steps
    if args.minutes is not None:
        over["gradient.max_minutes"] = args.minutes
        over["ppo.max_minutes"] = args.minutes
    for kv in args.set:
        if "=" not in kv:
            raise UsageError(f"--set {kv!r}: expected KEY=VALUE")
        k, v = kv.split("=", 1)
        over[k.strip()] = _parse_value(v)
    return cfg.override(over) if over else cfg


def _atomic_torch_save(obj, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


class _Writer:
    """TensorBoard scalars (one subdirectory per method) and the progress bar."""

    def __init__(self, out: Path, method: str, total: int, progress: bool, initial: int = 0):
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        self.tb = SummaryWriter(log_dir=str(out / "tensorboard" / method))
        self.method = method
        self.bar = tqdm(total=total, initial=initial, unit="step", unit_scale=True, desc=method,
                        disable=not progress, dynamic_ncols=True, file=sys.stderr)
        self.last = initial
        self.eval = float("nan")

    def __call__(self, step: int, m: dict) -> None:
        for k, v in m.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
                self.tb.add_scalar(k, float(v), step)
        if "eval/pose_error_m" in m:
            self.eval = m["eval/pose_error_m"]
        self.bar.update(max(step - self.last, 0))
        self.last = step
        post = {"pose_err": f"{m.get('train/pose_error_m', float('nan')):.3f}m",
                "eval": f"{self.eval:.3f}m"}
        if "train/grad_norm" in m:
            post["grad"] = f"{m['train/grad_norm']:.2g}"
        self.bar.set_postfix(post, refresh=False)

    def close(self):
        self.bar.close()
        self.tb.flush()
        self.tb.close()


def _write_history(out: Path, histories: dict[str, list[dict]]) -> None:
    keys = sorted({k for h in histories.values() for m in h for k in m})
    tmp = out / ".history.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method"] + keys)
        for method, h in histories.items():
            for m in h:
                w.writerow([method] + [m.get(k, "") for k in keys])
    os.replace(tmp, out / "history.csv")


def _eval_schedule(it: int, every: int) -> bool:
    """evaluate every ``every`` iterations, five times as often during the first 4 * every"""
    dense = max(every // 5, 1)
    return it % every == 0 or (it <= 4 * every and it % dense == 0)


def _better(a: dict, b: dict | None) -> bool:
    """evaluation a is better than b: more phase starts without a fall, then longer without
    falling from the start pose, then a lower pose error"""
    if b is None:
        return True
    for k in ("eval/starts_without_fall", "eval/seconds_without_fall"):
        if a.get(k, 0.0) != b.get(k, 0.0):
            return a.get(k, 0.0) > b.get(k, 0.0)
    return a["eval/pose_error_m"] < b["eval/pose_error_m"]


# ------------------------------------------------------------------------------------------


def run(args) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    t_run = time.perf_counter()
    if args.resume:
        if args.out is None:
            raise UsageError("--resume needs --out (the run directory to continue)")
        out = Path(args.out)
        if not (out / "config.json").is_file():
            raise UsageError(f"{out}: no config.json: not a diffwalk imitate run directory")
        if not ((out / "checkpoint.pt").is_file() or (out / "ppo_checkpoint.zip").is_file()):
            raise UsageError(f"{out}: no checkpoint.pt or ppo_checkpoint.zip to resume from")
        import json

        try:
            cfg = ImitateConfig.from_dict(json.loads((out / "config.json").read_text()), where=str(out / "config.json"))
        except ConfigError as e:
            raise UsageError(str(e)) from None
        over = {}
        if args.steps is not None:
            over.update({"gradient.max_env_steps": args.steps, "ppo.max_env_steps": args.steps})
        if args.minutes is not None:
            over.update({"gradient.max_minutes": args.minutes, "ppo.max_minutes": args.minutes})
        cfg = cfg.override(over) if over else cfg
    else:
        try:
            cfg = resolve_config(args)
        except ConfigError as e:
            raise UsageError(str(e)) from None
        if not Path(cfg.clip).is_file():
            raise FileNotFoundError(f"{cfg.clip}: no such file")
        out = make_run_dir(args.out, "imitate", args.overwrite)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % (2**32))
    from ..character import load_character
    from ..motion.reference import Reference
    from .reference import load_reference
    from .playback import make_playback

    art = load_character(cfg.character)
    if args.resume and (out / "reference.npz").is_file():
        ref, retargeter = Reference.load(out / "reference.npz"), "reference.npz of the run"
    else:
        t0 = time.perf_counter()
        ref, retargeter = load_reference(cfg.clip, art)
        print(f"retargeted {cfg.clip} to {art.name} with {retargeter} in {time.perf_counter() - t0:.1f} s "
              f"({ref.frame_count} frames at {ref.fps:g} fps)", file=sys.stderr)
        ref.save(out / "reference.npz")
    save_config(cfg, out)
    pb = make_playback(ref, art, hz=cfg.env.physics_hz)
    progress = not args.no_progress
    methods = ["gradient", "ppo"] if cfg.method == "both" else [cfg.method]
    results: dict[str, dict] = {}
    histories: dict[str, list[dict]] = {}
    ckpt_path = out / "checkpoint.pt"
    ckpt = torch.load(ckpt_path, weights_only=True) if args.resume and ckpt_path.is_file() else None
    for method in methods:
        if method == "gradient":
            results[method] = _run_gradient(cfg, art, pb, out, ckpt, progress)
        else:
            results[method] = _run_ppo(cfg, art, pb, out, args.resume, progress)
        histories[method] = results[method]["history"]
    _finish(cfg, art, pb, ref, retargeter, out, results, histories, time.perf_counter() - t_run)
    return 0


def _periodic_eval(cfg: ImitateConfig, art, pb):
    """the periodic evaluation of both methods: the looped playback from the start pose and the
    16 phase starts, each ``gradient.eval_seconds`` long"""
    from ..envs.imitation import ImitationEnv
    from .evaluate import evaluate, robustness

    env = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=1, seed=0, sim_threads=1)
    env16 = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=16, seed=0)

    def fn(policy):
        m, _ = evaluate(policy, art, pb, cfg.env, cfg.eval, seconds=cfg.gradient.eval_seconds, env=env)
        m.update(robustness(policy, art, pb, cfg.env, cfg.eval, seconds=cfg.gradient.eval_seconds, env=env16))
        return {k: v for k, v in m.items() if k not in ("eval/fell", "eval/starts")}

    class _Envs:
        def close(self):
            env.close()
            env16.close()

    return fn, _Envs()


def _run_gradient(cfg: ImitateConfig, art, pb, out: Path, ckpt: dict | None, progress: bool) -> dict:
    from ..envs.imitation import ImitationEnv
    from .policy import MLPPolicy
    from .train import train

    g = cfg.gradient
    env = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=g.worlds, seed=cfg.seed)
    policy = MLPPolicy(env.observation_size, env.action_size, cfg.policy)
    eval_fn, eval_env = _periodic_eval(cfg, art, pb)
    best = {"metrics": None, "policy": None}
    resume = None
    if ckpt is not None and "gradient" in ckpt:
        resume = ckpt["gradient"]["train"]
        best = {"metrics": ckpt["gradient"]["best_metrics"], "policy": ckpt["gradient"]["best_policy"]}
        if ckpt["gradient"].get("done") and resume["env_steps"] >= g.max_env_steps:
            print("gradient: already finished in the checkpoint", file=sys.stderr)
    writer = _Writer(out, "gradient", g.max_env_steps, progress, initial=0 if resume is None else resume["env_steps"])
    counter = {"it": 0 if resume is None else int(resume["iteration"])}

    def maybe_eval(p):
        counter["it"] += 1
        if not _eval_schedule(counter["it"], g.eval_every):
            return {}
        m = eval_fn(p)
        if _better(m, best["metrics"]):
            best["metrics"] = dict(m)
            best["policy"] = copy.deepcopy(p.state_dict())
        return m

    def save(state):
        blob = {"gradient": {"train": state, "best_metrics": best["metrics"], "best_policy": best["policy"],
                             "done": False}}
        if ckpt_prev := _existing_ckpt(out):
            blob = {**ckpt_prev, **blob}
        _atomic_torch_save(blob, out / "checkpoint.pt")
        _atomic_torch_save(state["policy"], out / "policy_last.pt")

    t0 = time.perf_counter()
    state = train(env, policy=policy, horizon=g.horizon, lr=g.lr, lr_final=g.lr_final, grad_clip=g.grad_clip,
                  weight_decay=g.weight_decay, max_env_steps=g.max_env_steps, max_minutes=g.max_minutes,
                  progress_fn=writer, eval_fn=maybe_eval, eval_every=1, checkpoint_fn=save,
                  checkpoint_every=g.checkpoint_every, resume=resume,
                  log=lambda s: writer.bar.write(s, file=sys.stderr))
    writer.close()
    train_seconds = time.perf_counter() - t0
    # the final policy: the best periodic evaluation (a last evaluation of the last iterate first)
    m_last = eval_fn(policy)
    if _better(m_last, best["metrics"]):
        best["metrics"], best["policy"] = dict(m_last), copy.deepcopy(policy.state_dict())
    blob = _existing_ckpt(out) or {}
    blob["gradient"] = {"train": state, "best_metrics": best["metrics"], "best_policy": best["policy"], "done": True}
    _atomic_torch_save(blob, out / "checkpoint.pt")
    _atomic_torch_save(policy.state_dict(), out / "policy_last.pt")
    _atomic_torch_save(best["policy"], out / "policy.pt")
    last_policy = MLPPolicy(env.observation_size, env.action_size, cfg.policy)
    last_policy.load_state_dict(policy.state_dict())
    policy.load_state_dict(best["policy"])
    env.close()
    eval_env.close()
    return {"policy": policy, "last_policy": last_policy, "history": state["history"],
            "env_steps": int(state["env_steps"]), "train_wall_seconds": float(state["wall_seconds"]),
            "skipped_batches": int(state["skipped_batches"]), "this_session_seconds": train_seconds}


def _existing_ckpt(out: Path):
    p = out / "checkpoint.pt"
    return torch.load(p, weights_only=True) if p.is_file() else None


def _run_ppo(cfg: ImitateConfig, art, pb, out: Path, resume: bool, progress: bool) -> dict:
    from ..envs.imitation import ImitationEnv
    from ..envs.vec_env import ImitationVectorEnv
    from .ppo import ppo_state_dict, save_ppo_checkpoint, train_ppo

    p = cfg.ppo
    env = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=p.worlds, seed=cfg.seed + 1)
    venv = ImitationVectorEnv(env)
    eval_fn, eval_env = _periodic_eval(cfg, art, pb)
    ck = out / "ppo_checkpoint.zip"
    res_path = ck if (resume and ck.is_file()) else None
    writer = _Writer(out, "ppo", p.max_env_steps, progress)
    outp = train_ppo(venv, cfg=p, policy_cfg=cfg.policy, seed=cfg.seed, eval_fn=eval_fn, progress_fn=writer,
                     resume=res_path)
    writer.close()
    save_ppo_checkpoint(outp, ck)
    _atomic_torch_save(ppo_state_dict(outp["model"], outp["norm"]), out / "ppo_policy.pt")
    venv.close()
    eval_env.close()
    return {"policy": outp["policy_fn"], "history": outp["history"], "env_steps": int(outp["env_steps"]),
            "train_wall_seconds": float(outp["wall_seconds"])}


def _finish(cfg: ImitateConfig, art, pb, ref, retargeter: str, out: Path, results: dict, histories: dict,
            run_seconds: float) -> None:
    from ..motion.bvh import write_bvh
    from ..sim.export import clip_from_trajectory
    from .evaluate import evaluate, robustness
    from .plots import learning_curves, per_joint_error, preview
    from .ppo import steps_to_reach

    primary = "gradient" if "gradient" in results else "ppo"
    summary: dict = {"clip": cfg.clip, "character": art.name, "method": cfg.method, "seed": cfg.seed,
                     "env_step": ENV_STEP, "retargeter": retargeter,
                     "reference": {"frames_per_cycle": pb.frames, "hz": pb.hz, "period_s": pb.period,
                                   "loop": bool(ref.loop), "source": ref.source,
                                   "cycle_frames": list(pb.cycle), "fps": ref.fps,
                                   "retarget": {k: v for k, v in ref.info.items()
                                                if k in ("keypoint_error_m", "foot_skate_m", "penetration_m",
                                                         "scale", "marker_error_mean_m")}}}
    trajs = {}
    for method, r in results.items():
        m, traj = evaluate(r["policy"], art, pb, cfg.env, cfg.eval)
        trajs[method] = traj
        m.update(robustness(r["policy"], art, pb, cfg.env, cfg.eval))
        sec = {**m, "time/env_steps": r["env_steps"], "time/wall_seconds": r["train_wall_seconds"],
               "time/env_steps_per_second": r["env_steps"] / max(r["train_wall_seconds"], 1e-9),
               "steps_to_pose_error_0.15m": steps_to_reach(r["history"], 0.15),
               "steps_to_pose_error_0.05m": steps_to_reach(r["history"], 0.05)}
        if "last_policy" in r:
            ml, _ = evaluate(r["last_policy"], art, pb, cfg.env, cfg.eval)
            sec["last_iterate"] = ml
            sec["skipped_batches"] = r["skipped_batches"]
        summary[method] = sec
    for k in ("eval/pose_error_m", "eval/deepmimic_reward", "eval/seconds_without_fall", "eval/seconds",
              "time/env_steps", "time/wall_seconds"):
        summary[k] = summary[primary][k]
    summary["time/run_wall_seconds"] = run_seconds + 0.0
    if len(results) == 2:
        g = summary["gradient"]["steps_to_pose_error_0.15m"]
        pp = summary["ppo"]["steps_to_pose_error_0.15m"]
        comp = {"steps_to_0.15m": {"gradient": g, "ppo": pp}}
        if g is not None and pp is not None:
            comp["ppo_over_gradient"] = pp / g
        elif g is not None:
            comp["ppo_over_gradient_at_least"] = summary["ppo"]["time/env_steps"] / g
            comp["note"] = "PPO did not reach 0.15 m within its budget: the ratio is a lower bound"
        summary["comparison"] = comp
    pm = summary[primary]
    summary["targets"] = {
        "pose_error_le_0.05m": pm["eval/pose_error_m"] <= 0.05,
        "20s_without_fall": pm["eval/seconds_without_fall"] >= 20.0 - 1e-9 and cfg.eval.seconds >= 20.0,
        "env_steps_le_2M": pm["time/env_steps"] <= 2_000_000,
        "wall_le_30min": pm["time/wall_seconds"] <= 1800.0,
    }
    # files
    for method, traj in trajs.items():
        name = "motion.bvh" if method == primary else f"{method}_motion.bvh"
        write_bvh(clip_from_trajectory(art, traj["q"], cfg.env.physics_hz,
                                       source=f"diffwalk imitate {cfg.clip} ({method})"), out / name)
    t = trajs[primary]
    preview(art, t["q"], t["q_ref"], out / "preview.png", frames=cfg.eval.preview_frames, hz=cfg.env.physics_hz,
            seconds=min(cfg.eval.seconds, 2 * pb.period))
    per_joint_error(art, t["body_error_by_phase"], out / "per_joint_error.png",
                    title=f"{art.name} imitating {Path(cfg.clip).name} ({primary}): "
                          f"pose error {summary['eval/pose_error_m']:.3f} m over {cfg.eval.seconds:g} s")
    learning_curves(histories, out / "learning_curve.png",
                    title=f"{art.name} imitating {Path(cfg.clip).name}: pose error (env step = one decision of one world)")
    _write_history(out, histories)
    write_json(out / "metrics.json", jsonable(summary))
    print(f"{out}: pose error {summary['eval/pose_error_m']:.4f} m, DeepMimic reward "
          f"{summary['eval/deepmimic_reward']:.3f}, {summary['eval/seconds_without_fall']:.1f} s of "
          f"{summary['eval/seconds']:.0f} s without falling, {summary['time/env_steps']} env steps, "
          f"{summary['time/wall_seconds'] / 60:.1f} min ({primary})")
    if "comparison" in summary:
        print(f"steps to 0.15 m: {summary['comparison']['steps_to_0.15m']}")
