"""``diffwalk imitate CLIP``: turn a motion clip into a controller that performs it in physics.

    diffwalk imitate mocap/walk.bvh                       # gradient method, default budget
    diffwalk imitate mocap/walk.bvh --quick               # a small run (< 5 min) with every output
    diffwalk imitate humanoid3d_walk.txt --character humanoid3d
    diffwalk imitate mocap/walk.bvh --method both         # gradient and the PPO baseline, side by side
    diffwalk imitate mocap/walk.bvh --out runs/w --resume # continue an interrupted run
    diffwalk imitate DIR_OR_GLOB... --out runs/b           # one run per clip, in parallel (diffwalk.learn.batch)

The clip is converted to the character (directly when it is on the character's own skeleton,
else retargeted by ``diffwalk.motion.retarget``), looped with a blended seam at the physics
rate (:mod:`diffwalk.learn.playback`), and a torch MLP policy is trained to track it:
``--method gradient`` with analytic gradients through the Warp simulator
(:mod:`diffwalk.learn.train`), ``--method ppo`` with stable-baselines3's PPO on the same
simulator, observations, actions and rewards (:mod:`diffwalk.learn.ppo`), ``both`` runs both in
one run and plots their learning curves together. One environment step = one policy decision
of one world. The character's drives are its ``--strength`` preset (default ``auto``: human
strength where the character has such a preset).

The policy kept is the one with the best *validation* (``diffwalk.evaluation``: 16 phase
starts between the test's, with action noise); what is reported comes from separate *test*
rollouts (16 phase starts, the first at the clip's start, 20 s, no noise) and the robustness
tests of ``diffwalk evaluate``.

The run directory (``--out``, default ``runs/imitate-<time>``; an existing non-empty one is
refused unless ``--overwrite`` or ``--resume``):

- ``config.yaml``, ``config.json``: the resolved configuration
- ``reference.npz``: the reference (``diffwalk.motion.reference.Reference``)
- ``policy.pt``: the policy's ``state_dict`` (``torch.load(..., weights_only=True)``) with the
  best validation; ``policy_last.pt``: the last iterate (only finite parameters are ever
  written: a policy with a NaN leaves the file at the last finite one, with a note on stderr);
  with PPO ``ppo_policy.pt`` (weights and
  observation statistics) and ``ppo_checkpoint.pt`` (its training state, weights only)
- ``checkpoint.pt``: training state for ``--resume``
- ``metrics.json``: per method the test (posture, global path, effort: mean and worst over
  the starts), the validations (the best, the last five), steps and time, the training worlds
  reset because their state became non-finite (``nan_world_resets``, also in ``history.csv`` and
  the progress bar); the robustness tests;
  headline ``test/...`` keys; ``evaluation.json``, ``evaluation.md``, ``evaluation.png``: the
  robustness tests (also written by ``diffwalk evaluate RUN``)
- ``motion.bvh``: the simulated motion from the clip's start on the character's skeleton
- ``motion.glb``: the character's shapes performing the simulated motion beside the reference,
  animated glTF 2.0 (:mod:`diffwalk.render.glb`; Blender, three.js, any glTF viewer)
- ``preview.mp4`` (``--video gif``: ``preview.gif``; ``--video none``: neither): the first
  ``eval.video_seconds`` of the test beside the reference, ``--camera follow|fixed``
  (:mod:`diffwalk.render.video`)
- ``motion_source.bvh`` (BVH clips): the simulated motion carried back onto the clip's own
  skeleton, hierarchy and channels as in the clip (:mod:`diffwalk.motion.source_pass`);
  metrics.json's ``outputs.motion_source``: foot skate and ground penetration of the input
  clip and of this file on that skeleton; ``outputs``: each file's writing time
  (``wall_seconds``; ``glb_video_wall_seconds`` beside ``time/run_wall_seconds``)
- ``learning_curve.png`` (both methods in one plot with ``--method both``),
  ``per_joint_error.png``, ``preview.png`` (the character beside the reference in grey),
  ``history.csv``
- ``tensorboard/``: TensorBoard events (``tensorboard --logdir RUN/tensorboard``)

Every file is written atomically (:mod:`diffwalk.rundir`): a run killed at any moment leaves
complete files (and hidden ``.<name>.tmp-<pid>-<n>`` files, removed by ``--resume``).
``--resume`` continues it from ``checkpoint.pt`` (training state, the best policy so far, the
validations' seeds); a run killed before its first checkpoint starts again with the
configuration it saved (or the command line's, killed before it saved one). The resumed run's
policies and metrics equal an uninterrupted run's but for the wall-clock fields (as long as
training ends by its step budget, not by ``--minutes``); its TensorBoard log gets a new event
file whose first record purges the steps logged after the checkpoint.
"""

from __future__ import annotations

import copy
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ..errors import UsageError
from ..rundir import atomic_torch_save, jsonable, make_run_dir, resume_run_dir, write_json
from .config import ConfigError, ImitateConfig, quick_config, save_config
from .runfiles import (Writer, eval_schedule, existing_checkpoint, finite_weights, improving, load_checkpoint,
                       save_finite_policy, stable, write_history)

ENV_STEP = "one policy decision of one world (frame_skip physics steps of the control rate)"


def add_arguments(parser) -> None:
    parser.add_argument("clip", nargs="*",
                        help="motion clip (BVH, DeepMimic .txt) or a reference .npz; several clips, folders or globs: "
                             "one run per clip in --out DIR/<clip> and a summary (diffwalk.learn.batch)")
    parser.add_argument("--character", default=None,
                        help="built-in name (walker, ybot, humanoid3d) or a character file (default walker)")
    parser.add_argument("--strength", default=None,
                        help="drive gains and torque limits: a preset of the character (walker, ybot: human, "
                             "thesis), file (as written) or auto (default: human where the character has it)")
    parser.add_argument("--method", choices=("gradient", "ppo", "both"), default=None,
                        help="gradient (default): analytic gradients through the simulator; ppo: the PPO "
                             "baseline; both: both in one run, compared")
    parser.add_argument("--quick", action="store_true", help="a small configuration (< 5 min) with every output")
    parser.add_argument("--out", default=None, help="run directory (default runs/imitate-<time>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing --out")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--seed", type=int, default=None, help="random seed of training (default 0)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, metavar="SEED",
                        help="one run per seed in --out/seed-<s>, and their distribution in --out/seeds.md")
    parser.add_argument("--steps", type=int, default=None, help="environment-step budget of each method (fixed: no extension)")
    parser.add_argument("--minutes", type=float, default=None, help="wall-time budget of each method (fixed: no extension)")
    parser.add_argument("--config", default=None, help="a YAML configuration file (see config.yaml of a run)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a configuration value, e.g. --set gradient.lr=3e-4 (repeatable)")
    parser.add_argument("--no-robustness", action="store_true", help="skip the robustness tests at the end")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--video", choices=("mp4", "gif", "none"), default=None,
                        help="the video of the simulated character beside the reference: preview.mp4 (default), "
                             "preview.gif, or none (eval.video)")
    parser.add_argument("--camera", choices=("follow", "fixed"), default=None,
                        help="the video's camera: follow the character (default) or fixed over the whole path, "
                             "so that the travel shows (eval.video_camera)")
    parser.add_argument("--multi", action="store_true",
                        help="one tracker for all the clips given (files, folders, globs): one policy, conditioned "
                             "on the reference, tested per clip (diffwalk.learn.multi)")
    parser.add_argument("--track", nargs="+", default=None, metavar="CLIP",
                        help="with --multi: clips not trained on, tracked by the same policy without retraining")
    from .batch import add_arguments as batch_arguments

    batch_arguments(parser)


# ------------------------------------------------------------------------------------------


def _parse_value(v: str):
    import yaml

    return yaml.safe_load(v)


def resolve_config(args) -> ImitateConfig:
    cfg = getattr(args, "base_config", None)  # diffwalk train: an imitation problem file's configuration
    if cfg is None:
        cfg = ImitateConfig.load(args.config) if args.config else ImitateConfig()
    ch = {"clip": str(args.clip)}
    for key in ("character", "strength", "method", "seed"):
        if getattr(args, key, None) is not None:
            ch[key] = getattr(args, key)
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
    if args.steps is not None or args.minutes is not None:  # a budget given is the budget
        over.update({"gradient.extend_env_steps": 0, "gradient.extend_minutes": 0.0})
    if getattr(args, "no_robustness", False):
        over["eval.robustness"] = False
    if getattr(args, "video", None) is not None:
        over["eval.video"] = args.video
    if getattr(args, "camera", None) is not None:
        over["eval.video_camera"] = args.camera
    for kv in args.set:
        if "=" not in kv:
            raise UsageError(f"--set {kv!r}: expected KEY=VALUE")
        k, v = kv.split("=", 1)
        over[k.strip()] = _parse_value(v)
    return cfg.override(over) if over else cfg


# ------------------------------------------------------------------------------------------


def _resume_config(args) -> tuple[ImitateConfig, Path]:
    """the configuration and directory of ``--resume``; a run killed before its first checkpoint
    starts again (with the configuration it saved, or the command line's when it was killed
    before even that)"""
    out = resume_run_dir(args.out)
    if not (out / "config.json").is_file():
        if any(p.name not in ("reference.npz", "tensorboard") for p in out.iterdir()):
            raise UsageError(f"{out}: no config.json: not a diffwalk imitate run directory")
        try:
            return resolve_config(args), out  # killed before it saved its configuration
        except ConfigError as e:
            raise UsageError(str(e)) from None
    import json

    try:
        cfg = ImitateConfig.from_run(json.loads((out / "config.json").read_text()), where=str(out / "config.json"))
    except ConfigError as e:
        raise UsageError(str(e)) from None
    over = {}
    if args.steps is not None:
        over.update({"gradient.max_env_steps": args.steps, "ppo.max_env_steps": args.steps})
    if args.minutes is not None:
        over.update({"gradient.max_minutes": args.minutes, "ppo.max_minutes": args.minutes})
    if over:  # a budget given is the budget
        over.update({"gradient.extend_env_steps": 0, "gradient.extend_minutes": 0.0})
    return (cfg.override(over) if over else cfg), out


def run(args) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    if getattr(args, "multi", False):
        from .multi import run_multi

        return run_multi(args)
    if getattr(args, "track", None):
        raise UsageError("--track needs --multi (a tracker trained on several clips)")
    if isinstance(args.clip, list):  # the command line: one clip, or a batch (diffwalk.learn.batch)
        from .batch import is_batch, run_batch

        if is_batch(args):
            return run_batch(args)
        args.clip = args.clip[0]
    if getattr(args, "seeds", None):
        from .seeds import run_seeds

        return run_seeds(args, run)
    t_run = time.perf_counter()
    from ..motion.reference import Reference
    from .reference import load_reference

    ckpt = None
    if args.resume:
        cfg, out = _resume_config(args)
        ckpt_path = out / "checkpoint.pt"
        ckpt = load_checkpoint(ckpt_path) if ckpt_path.is_file() else None  # before anything is rewritten
    else:
        try:
            cfg = resolve_config(args)
        except ConfigError as e:
            raise UsageError(str(e)) from None
        if not Path(cfg.clip).is_file():
            raise FileNotFoundError(f"{cfg.clip}: no such file")
        cfg.env.terrain.build()  # a bad terrain (an EXR file) fails before a run directory exists
        out = None
    cfg, art = for_character(cfg)
    if args.resume and (out / "reference.npz").is_file():
        ref = Reference.load(out / "reference.npz")
        retargeter = ref.info.get("retargeter", "reference.npz of the run")
    else:
        t0 = time.perf_counter()
        ref, retargeter = load_reference(cfg.clip, art)  # bad clips fail before a run directory exists
        ref = dataclasses.replace(ref, info={**ref.info, "retargeter": retargeter})  # for --resume
        print(f"converted {cfg.clip} to {art.name} ({retargeter}) in {time.perf_counter() - t0:.1f} s "
              f"({ref.frame_count} frames at {ref.fps:g} fps); drives: {art.strength}", file=sys.stderr)
    if out is None:
        out = make_run_dir(args.out, "imitate", args.overwrite)
    if not (out / "reference.npz").is_file():
        ref.save(out / "reference.npz")
    pb, cfg = playback_for(ref, art, cfg, say=not args.resume)
    save_config(cfg, out)
    progress = not args.no_progress
    methods = ["gradient", "ppo"] if cfg.method == "both" else [cfg.method]
    results: dict[str, dict] = {}
    histories: dict[str, list[dict]] = {}
    for method in methods:
        if method == "gradient":
            results[method] = _run_gradient(cfg, art, pb, out, ckpt, progress)
        else:
            results[method] = _run_ppo(cfg, art, pb, out, args.resume, progress)
        histories[method] = results[method]["history"]
    _finish(cfg, art, pb, ref, retargeter, out, results, histories, t_run, progress)
    if getattr(args, "quick", False):
        g = cfg.gradient
        print(f"{out}: --quick is a smoke run ({g.max_env_steps} steps, validations of {g.eval_seconds:g} s during "
              f"training, the test {cfg.eval.seconds:g} s): its policy is not expected to walk; drop --quick for "
              f"a controller that does", file=sys.stderr)
    return 0


def for_character(cfg: ImitateConfig):
    """(the configuration with the character's control rate resolved, the character), torch's
    threads and the seeds set: what a run does before it loads its clips"""
    from ..character import load_character

    art = load_character(cfg.character).with_strength(cfg.strength)
    env_cfg = cfg.env.for_character(art)
    cfg = dataclasses.replace(cfg, env=env_cfg, gradient=cfg.gradient.for_env(env_cfg))
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % (2**32))
    return cfg, art


def playback_for(ref, art, cfg: ImitateConfig, *, say: bool = True):
    """The reference's playback as ``env.episode`` asks (a loop or the whole clip), and the
    configuration fitted to it: a whole clip's test, validation, noise and model tests and
    MuJoCo rollouts last at most the clip plus ``env.hold_seconds`` (16 starts over the clip:
    each plays to the clip's end and holds its last pose). Returns (playback, config)."""
    from .playback import make_playback

    e = cfg.env
    pb = make_playback(ref, art, hz=e.physics_hz, episode=e.episode, cycle_tolerance_m=e.cycle_tolerance_m,
                       cycle_min_repeats=e.cycle_min_repeats)
    if say:
        what = (f"the whole clip ({pb.period:.2f} s, then its last pose held {e.hold_seconds:g} s)" if pb.once
                else f"a loop of frames {pb.cycle[0]}-{pb.cycle[1]} ({pb.period:.2f} s)")
        print(f"episode: {what}: {pb.why}", file=sys.stderr)
    if pb.once:
        span = pb.period + e.hold_seconds
        r = cfg.robustness
        cfg = dataclasses.replace(
            cfg, eval=dataclasses.replace(cfg.eval, seconds=min(cfg.eval.seconds, span)),
            gradient=dataclasses.replace(cfg.gradient, eval_seconds=min(cfg.gradient.eval_seconds, span)),
            robustness=dataclasses.replace(r, seconds=min(r.seconds, span), mujoco_seconds=min(r.mujoco_seconds, span)))
    return pb, cfg


def _validator(cfg: ImitateConfig, art, pb):
    from ..evaluation.evaluate import Validator

    return Validator(art, pb, cfg.env, cfg.loss, cfg.eval, seconds=cfg.gradient.eval_seconds,
                     starts=cfg.eval.starts)


def _run_gradient(cfg: ImitateConfig, art, pb, out: Path, ckpt: dict | None, progress: bool) -> dict:
    from ..envs.imitation import ImitationEnv
    from ..evaluation.evaluate import better
    from .policy import Critic, MLPPolicy
    from .train import train

    g = cfg.gradient
    env = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=g.worlds, seed=cfg.seed, randomize=cfg.randomize)
    policy = MLPPolicy(env.observation_size, env.action_size, cfg.policy)
    critic = Critic(env.observation_size, cfg.policy) if g.critic else None
    validate = _validator(cfg, art, pb)
    best = {"metrics": None, "policy": None}
    resume = None
    if ckpt is not None and "gradient" in ckpt:
        resume = ckpt["gradient"]["train"]
        best = {"metrics": ckpt["gradient"]["best_metrics"], "policy": ckpt["gradient"]["best_policy"]}
        validate.calls = int(ckpt["gradient"].get("validator_calls", 0))  # the seeds of the next validations
        if ckpt["gradient"].get("done") and resume["env_steps"] >= g.max_env_steps:
            print("gradient: already finished in the checkpoint", file=sys.stderr)
    writer = Writer(out, "gradient", g.max_env_steps, progress, initial=0 if resume is None else resume["env_steps"])
    counter = {"it": 0 if resume is None else int(resume["iteration"])}

    def maybe_eval(p):
        counter["it"] += 1
        if not eval_schedule(counter["it"], g.eval_every):
            return {}
        m = validate(p)
        if better(m, best["metrics"]) and finite_weights(p.state_dict()):
            best["metrics"] = dict(m)
            best["policy"] = copy.deepcopy(p.state_dict())
        return m

    def save(state):
        if not finite_weights(state["policy"]):  # train() never gets there: it keeps its policy finite
            print("diffwalk imitate: the policy has non-finite parameters: checkpoint.pt and policy_last.pt keep "
                  "the last finite one", file=sys.stderr)
            return
        blob = {"gradient": {"train": state, "best_metrics": best["metrics"], "best_policy": best["policy"],
                             "done": False, "validator_calls": validate.calls}}
        if ckpt_prev := existing_checkpoint(out):
            blob = {**ckpt_prev, **blob}
        atomic_torch_save(blob, out / "checkpoint.pt")
        atomic_torch_save(state["policy"], out / "policy_last.pt")
        write_history(out, {"gradient": state["history"]})  # to follow a long run

    def stop_fn(history):
        return stable(history, g.stop_after, g.stop_pose_error_m)

    def extend_fn(history):
        return improving(history, g.extend_window, g.extend_min_gain)

    t0 = time.perf_counter()
    state = train(env, policy=policy, horizon=g.horizon, lr=g.lr, lr_final=g.lr_final, lr_decay_steps=g.lr_decay_steps,
                  grad_clip=g.grad_clip,
                  weight_decay=g.weight_decay, max_env_steps=g.max_env_steps, max_minutes=g.max_minutes,
                  progress_fn=writer, eval_fn=maybe_eval, eval_every=1, checkpoint_fn=save,
                  checkpoint_every=g.checkpoint_every, resume=resume, action_noise=g.action_noise,
                  seed=cfg.seed, critic=critic, ema=g.ema, stop_fn=stop_fn if g.stop_after else None,
                  extend_fn=extend_fn, extend_env_steps=g.extend_env_steps, extend_minutes=g.extend_minutes,
                  log=lambda s: writer.bar.write(s, file=sys.stderr))
    writer.close()
    train_seconds = time.perf_counter() - t0
    # the last iterate (or its average) is a candidate too
    last_sd = state["ema_policy"] if state.get("ema_policy") is not None else policy.state_dict()
    last_policy = MLPPolicy(env.observation_size, env.action_size, cfg.policy)
    last_policy.load_state_dict(last_sd)
    calls = validate.calls  # a resumed finished run validates the last policy with the same seed again
    m_last = validate(last_policy)
    if finite_weights(last_sd) and (better(m_last, best["metrics"]) or not finite_weights(best["policy"])):
        best["metrics"], best["policy"] = dict(m_last), copy.deepcopy(last_sd)
    if finite_weights(state["policy"]) and finite_weights(best["policy"]):
        blob = existing_checkpoint(out) or {}
        blob["gradient"] = {"train": state, "best_metrics": best["metrics"], "best_policy": best["policy"],
                            "done": True, "validator_calls": calls}
        atomic_torch_save(blob, out / "checkpoint.pt")
    save_finite_policy(last_sd, out / "policy_last.pt", "the last policy")
    if not save_finite_policy(best["policy"], out / "policy.pt", "the best policy"):
        raise UsageError(f"{out}: training gave no policy with finite parameters")
    policy.load_state_dict(best["policy"])
    policy.eval()
    env.close()
    validate.close()
    return {"policy": policy, "last_policy": last_policy, "history": state["history"], "best_validation": best["metrics"],
            "stopped_early": bool(state.get("stopped_early")), "extended": bool(state.get("extended")),
            "env_steps": int(state["env_steps"]), "train_wall_seconds": float(state["wall_seconds"]),
            "skipped_batches": int(state["skipped_batches"]), "this_session_seconds": train_seconds,
            "nan_world_resets": int(state.get("nan_world_resets", 0)),
            "pushes": getattr(env.randomizer, "pushes", 0), "clip_contacts": env.clip_contacts}


def _run_ppo(cfg: ImitateConfig, art, pb, out: Path, resume: bool, progress: bool) -> dict:
    from ..envs.imitation import ImitationEnv
    from ..envs.vec_env import ImitationVectorEnv
    from ..evaluation.evaluate import better
    from .ppo import ppo_state_dict, save_ppo_checkpoint, train_ppo

    p = cfg.ppo
    env = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=p.worlds, seed=cfg.seed + 1, randomize=cfg.randomize)
    venv = ImitationVectorEnv(env)
    validate = _validator(cfg, art, pb)
    best = {"metrics": None}

    def eval_fn(policy_fn):
        m = validate(policy_fn)
        if better(m, best["metrics"]):
            best["metrics"] = dict(m)
        return m

    ck = out / "ppo_checkpoint.pt"
    res_path = ck if (resume and ck.is_file()) else None
    writer = Writer(out, "ppo", p.max_env_steps, progress)
    outp = train_ppo(venv, cfg=p, policy_cfg=cfg.policy, seed=cfg.seed, eval_fn=eval_fn, progress_fn=writer,
                     resume=res_path)
    writer.close()
    save_ppo_checkpoint(outp, ck)
    atomic_torch_save(ppo_state_dict(outp["model"], outp["norm"]), out / "ppo_policy.pt")
    venv.close()
    validate.close()
    # PPO's last policy is the one evaluated (SB3 keeps no copies of earlier ones)
    return {"policy": outp["policy_fn"], "history": outp["history"], "env_steps": int(outp["env_steps"]),
            "train_wall_seconds": float(outp["wall_seconds"]), "best_validation": best["metrics"],
            "clip_contacts": env.clip_contacts}


def _validation_summary(history: list[dict], best: dict | None) -> dict:
    vals = [m for m in history if "val/score" in m]
    last5 = vals[-5:]
    return {"count": len(vals), "best": best,
            "last5": [{k: m[k] for k in ("time/env_steps", "val/starts_without_fall", "val/pose_error_m",
                                         "val/root_error_mean_m")} for m in last5],
            "last5_all_pass": bool(len(last5) == 5 and all(m["val/starts_without_fall"] >= 1.0 for m in last5)),
            "passed_fraction": float(np.mean([m["val/starts_without_fall"] >= 1.0 for m in vals])) if vals else None}


def _headline(test: dict) -> dict:
    """the flat ``test/...`` keys of metrics.json"""
    return {
        "test/pose_error_m": test["pose_error_m"]["mean"], "test/pose_error_worst_m": test["pose_error_m"]["worst"],
        "test/pose_error_raw_m": test["pose_error_raw_m"]["mean"],
        "test/root_error_mean_m": test["root_error_mean_m"]["mean"],
        "test/root_error_worst_m": test["root_error_mean_m"]["worst"],
        "test/starts_without_fall": test["worlds_without_fall"], "test/starts": test["worlds"],
        "test/seconds_without_fall_worst": test["seconds_without_fall"]["worst"], "test/seconds": test["seconds"],
        "test/heading_error_mean_deg": test["heading_error_mean_deg"]["mean"],
        "test/hip_peak_Nm_per_kg": test.get("hip_peak_Nm_per_kg"),
        "test/cost_of_transport": None if test.get("cost_of_transport") is None else test["cost_of_transport"]["mean"],
    }


def _finish(cfg: ImitateConfig, art, pb, ref, retargeter: str, out: Path, results: dict, histories: dict,
            t_run: float, progress: bool) -> None:
    from ..evaluation.evaluate import robustness, test_rollouts
    from ..evaluation.report import write_evaluation
    from ..motion.bvh import write_bvh
    from ..sim.export import clip_from_trajectory
    from .plots import learning_curves, per_joint_error, preview
    from .ppo import steps_to_reach

    primary = "gradient" if "gradient" in results else "ppo"
    summary: dict = {"clip": cfg.clip, "character": art.name, "strength": art.strength, "method": cfg.method,
                     "seed": cfg.seed, "env_step": ENV_STEP,
                     "control": {"physics_hz": cfg.env.physics_hz, "frame_skip": cfg.env.frame_skip,
                                 "substeps": cfg.env.substeps, "decision_hz": 1.0 / cfg.env.decision_seconds},
                     "retargeter": retargeter,
                     "reference": {"frames_per_cycle": pb.frames, "hz": pb.hz, "period_s": pb.period,
                                   "loop": bool(ref.loop), "episode": pb.episode, "source": ref.source,
                                   "cycle_frames": list(pb.cycle), "fps": ref.fps,
                                   "retarget": {k: v for k, v in ref.info.items()
                                                if k in ("keypoint_error_m", "foot_skate_m", "penetration_m",
                                                         "scale", "marker_error_mean_m", "convention",
                                                         "floor_lift_m", "penetration_before_lift_m")}}}
    summary["reference"]["clip_contacts"] = results[primary]["clip_contacts"]  # parts the clip puts on the ground
    trajs = {}
    say = (lambda s: print(s, file=sys.stderr)) if progress else None
    for method, r in results.items():
        if say:
            say(f"{method}: test rollouts ({cfg.eval.starts} starts x {cfg.eval.seconds:g} s)")
        test, traj = test_rollouts(r["policy"], art, pb, cfg.env, cfg.loss, cfg.eval)
        trajs[method] = traj
        sec = {"test": test, "validation": _validation_summary(r["history"], r.get("best_validation")),
               "time/env_steps": r["env_steps"], "time/wall_seconds": r["train_wall_seconds"],
               "time/env_steps_per_second": r["env_steps"] / max(r["train_wall_seconds"], 1e-9),
               "steps_to_pose_error_0.15m": steps_to_reach(r["history"], 0.15),
               "steps_to_pose_error_0.05m": steps_to_reach(r["history"], 0.05), **_headline(test)}
        if "last_policy" in r:
            last, _ = test_rollouts(r["last_policy"], art, pb, cfg.env, cfg.loss, cfg.eval)
            sec["last_iterate"] = _headline(last)
            sec["skipped_batches"] = r["skipped_batches"]
            sec["nan_world_resets"] = r.get("nan_world_resets", 0)
            sec["training_pushes"] = r.get("pushes", 0)
            sec["stopped_early"] = r.get("stopped_early", False)
            sec["budget_extended"] = r.get("extended", False)
        summary[method] = sec
    pm = summary[primary]
    for k in list(_headline(pm["test"])) + ["time/env_steps", "time/wall_seconds"]:
        summary[k] = pm[k]
    if cfg.eval.robustness:
        t0 = time.perf_counter()
        rob = robustness(results[primary]["policy"], art, pb, cfg.env, cfg.loss, cfg.eval, cfg.robustness,
                         progress=say)
        summary["robustness"] = rob
        summary["time/robustness_seconds"] = time.perf_counter() - t0
        write_evaluation(out, {"run": str(out), "method": primary, "character": art.name, "strength": art.strength,
                               "clip": cfg.clip, "test": pm["test"], "robustness": rob, "config": cfg.robustness},
                         art)
    if len(results) == 2:
        comp = {}
        for lvl in ("0.15m", "0.05m"):
            g = summary["gradient"][f"steps_to_pose_error_{lvl}"]
            pp = summary["ppo"][f"steps_to_pose_error_{lvl}"]
            c = {"gradient": g, "ppo": pp}
            if g is not None and pp is not None:
                c["ppo_over_gradient"] = pp / g
            elif g is not None:
                c["ppo_over_gradient_at_least"] = summary["ppo"]["time/env_steps"] / g
                c["note"] = "PPO did not reach it within its budget: the ratio is a lower bound"
            comp[f"steps_to_{lvl}"] = c
        summary["comparison"] = comp
    summary["targets"] = _targets(summary, primary, cfg)
    # files
    for method, traj in trajs.items():
        name = "motion.bvh" if method == primary else f"{method}_motion.bvh"
        write_bvh(clip_from_trajectory(art, traj["q"], cfg.env.physics_hz,
                                       source=f"diffwalk imitate {cfg.clip} ({method})"), out / name)
    t = trajs[primary]
    preview(art, t["q"], t["q_ref"], out / "preview.png", frames=cfg.eval.preview_frames, hz=cfg.env.physics_hz,
            seconds=min(cfg.eval.seconds, 2 * pb.period))
    per_joint_error(art, t["body_error_by_phase"], out / "per_joint_error.png",
                    title=f"{art.name} imitating {Path(cfg.clip).name} ({primary}): test pose error "
                          f"{summary['test/pose_error_m']:.3f} m (mean of {cfg.eval.starts} starts, "
                          f"{cfg.eval.seconds:g} s)")
    learning_curves(histories, out / "learning_curve.png",
                    title=f"{art.name} imitating {Path(cfg.clip).name}: validation (16 starts, action noise "
                          f"{cfg.eval.validation_noise:g}) during training")
    from ..render.outputs import write_run_outputs

    summary["outputs"] = write_run_outputs(cfg.eval, art, pb, ref, cfg.clip, out, t, cfg.env.physics_hz,
                                           title=f"{art.name} imitating {Path(cfg.clip).name} ({primary})",
                                           terrain=cfg.env.terrain.build())
    write_history(out, histories)
    summary["time/run_wall_seconds"] = time.perf_counter() - t_run
    write_json(out / "metrics.json", jsonable(summary))
    print(f"{out}: test pose error {summary['test/pose_error_m']:.4f} m (worst start "
          f"{summary['test/pose_error_worst_m']:.4f} m), root error {summary['test/root_error_mean_m']:.3f} m, "
          f"{summary['test/starts_without_fall']}/{summary['test/starts']} starts {cfg.eval.seconds:g} s without "
          f"a fall, {summary['time/env_steps']} env steps, {summary['time/wall_seconds'] / 60:.1f} min ({primary})")
    if cfg.eval.robustness and "robustness" in summary:
        print(f"{out}: robustness in evaluation.md", file=sys.stderr)


def _targets(summary: dict, primary: str, cfg: ImitateConfig) -> dict:
    pm = summary[primary]
    t = {"pose_error_le_0.03m": pm["test/pose_error_m"] <= 0.03,
         "root_error_le_0.15m": pm["test/root_error_mean_m"] <= 0.15,
         "all_starts_without_fall": pm["test/starts_without_fall"] == pm["test/starts"] and (
             cfg.eval.seconds >= 20.0 or summary["reference"].get("episode") == "whole"),
         "last5_validations_pass": pm["validation"]["last5_all_pass"],
         "env_steps_le_2M": pm["time/env_steps"] <= 2_000_000}
    if pm.get("test/hip_peak_Nm_per_kg") is not None:
        t["hip_peak_le_3Nm_per_kg"] = pm["test/hip_peak_Nm_per_kg"] <= 3.0
    return t
