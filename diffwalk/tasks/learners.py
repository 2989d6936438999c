"""Training a steering problem: gradients through the simulator, PPO, or both in one run.

Both methods train on :class:`~diffwalk.tasks.steering.SteeringEnv` worlds with the problem's
command distribution; both are validated on the same random command schedules (their own
seeds, never the test's); the gradient method keeps the policy of the best validation.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..learn.runfiles import Writer, eval_schedule, existing_checkpoint, finite_weights, save_finite_policy, write_history
from ..rundir import atomic_torch_save as _atomic_torch_save
from .evaluate import run_schedules, validation_score
from .schedule import random_schedule
from .steering import SteeringEnv

VALIDATION_SEED = 500
TEST_SEED = 1000


def fall_height(art, problem) -> float:
    from ..evaluation.evaluate import fall_height as fh
    from ..learn.config import EvalConfig

    return fh(art, EvalConfig())


def schedules(problem, count: int, seconds: float, seed0: int) -> list:
    e = problem.evaluation
    return [random_schedule(problem.commands, seconds, e.segment_seconds, seed0 + i) for i in range(count)]


class Validator:
    """random command schedules rolled out deterministically; ``val/...`` metrics"""

    def __init__(self, problem, art, tables, count: int, seconds: float, seed0: int, sim_threads=None):
        self.problem = problem
        self.env = SteeringEnv(art, tables, problem, worlds=count, seed=seed0, randomize=None,
                               sim_threads=sim_threads, auto_commands=False)
        self.schedules = schedules(problem, count, seconds, seed0)
        self.seconds = seconds
        self.fall_h = fall_height(art, problem)

    def run(self, policy) -> dict:
        e = self.problem.evaluation
        was = getattr(policy, "training", False)
        if hasattr(policy, "eval"):
            policy.eval()
        try:
            return run_schedules(policy, self.env, self.schedules, self.seconds, fall_height_m=self.fall_h,
                                 settle_seconds=e.settle_seconds, fall_window_seconds=e.fall_window_seconds,
                                 record=0)  # (the scores only: no motion kept)
        finally:
            if was:
                policy.train()

    def __call__(self, policy) -> dict:
        s = self.run(policy)["summary"]
        m = {"val/score": validation_score(s), "val/falls": s["falls"] / s["schedules"],
             "val/schedules_without_fall": s["schedules_without_fall"] / s["schedules"]}
        for k in ("moving/velocity_error_m_s", "moving/facing_error_deg", "moving/look_error_deg",
                  "forward/velocity_error_m_s", "stand/stand_drift_m"):
            if k in s:
                m[f"val/{k.replace('/', '_')}"] = s[k]["mean"]
        return m

    def close(self):
        self.env.close()


def better(a: dict, b: dict | None) -> bool:
    return b is None or a["val/score"] < b["val/score"]


class SteerWriter(Writer):
    """the progress bar shows the latest validation's falls and velocity error"""

    def __call__(self, step: int, m: dict) -> None:
        super().__call__(step, m)
        if "val/score" in m:
            self.sval = m
        sv = getattr(self, "sval", None)
        if sv is not None:
            post = {"train_err": f"{m.get('train/pose_error_m', float('nan')):.3f}m",
                    "val": f"{sv['val/schedules_without_fall'] * 100:.0f}% without a fall, "
                           f"{sv.get('val/moving_velocity_error_m_s', float('nan')):.2f}m/s"}
            self.bar.set_postfix(post, refresh=False)


def make_train_env(problem, art, tables, worlds: int, seed: int) -> SteeringEnv:
    return SteeringEnv(art, tables, problem, worlds=worlds, seed=seed, randomize=problem.randomize)


def run_gradient(problem, art, tables, out: Path, ckpt: dict | None, progress: bool) -> dict:
    from ..learn.policy import MLPPolicy
    from ..learn.train import train

    g = problem.gradient
    e = problem.evaluation
    env = make_train_env(problem, art, tables, g.worlds, problem.seed)
    policy = MLPPolicy(env.observation_size, env.action_size, problem.policy)
    validate = Validator(problem, art, tables, e.validation_schedules, e.validation_seconds, VALIDATION_SEED)
    best = {"metrics": None, "policy": None}
    resume = None
    if ckpt is not None and "gradient" in ckpt:
        resume = ckpt["gradient"]["train"]
        best = {"metrics": ckpt["gradient"]["best_metrics"], "policy": ckpt["gradient"]["best_policy"]}
    writer = SteerWriter(out, "gradient", g.max_env_steps, progress,
                         initial=0 if resume is None else resume["env_steps"])
    counter = {"it": 0 if resume is None else int(resume["iteration"]), "steps": 0}

    def maybe_eval(p):
        counter["it"] += 1
        env.commands.set_curriculum(counter["it"] * g.worlds * g.horizon)
        if not eval_schedule(counter["it"], e.eval_every):
            return {}
        m = validate(p)
        if better(m, best["metrics"]) and finite_weights(p.state_dict()):
            best["metrics"] = dict(m)
            best["policy"] = copy.deepcopy(p.state_dict())
        return m

    def save(state):
        if not finite_weights(state["policy"]):
            return
        blob = {"gradient": {"train": state, "best_metrics": best["metrics"], "best_policy": best["policy"],
                             "done": False}}
        if prev := existing_checkpoint(out):
            blob = {**prev, **blob}
        _atomic_torch_save(blob, out / "checkpoint.pt")
        _atomic_torch_save(state["policy"], out / "policy_last.pt")
        write_history(out, {"gradient": state["history"]})

    t0 = time.perf_counter()
    state = train(env, policy=policy, horizon=g.horizon, lr=g.lr, lr_final=g.lr_final, lr_decay_steps=g.lr_decay_steps,
                  grad_clip=g.grad_clip, weight_decay=g.weight_decay, max_env_steps=g.max_env_steps,
                  max_minutes=g.max_minutes, progress_fn=writer, eval_fn=maybe_eval, eval_every=1, checkpoint_fn=save,
                  checkpoint_every=g.checkpoint_every, resume=resume, action_noise=g.action_noise, seed=problem.seed,
                  ema=g.ema, log=lambda s: writer.bar.write(s, file=sys.stderr))
    writer.close()
    last_sd = state["ema_policy"] if state.get("ema_policy") is not None else policy.state_dict()
    last = MLPPolicy(env.observation_size, env.action_size, problem.policy)
    last.load_state_dict(last_sd)
    m_last = validate(last)
    if finite_weights(last_sd) and (better(m_last, best["metrics"]) or not finite_weights(best["policy"])):
        best["metrics"], best["policy"] = dict(m_last), copy.deepcopy(last_sd)
    blob = existing_checkpoint(out) or {}
    blob["gradient"] = {"train": state, "best_metrics": best["metrics"], "best_policy": best["policy"], "done": True}
    _atomic_torch_save(blob, out / "checkpoint.pt")
    save_finite_policy(last_sd, out / "policy_last.pt", "the last policy")
    if not save_finite_policy(best["policy"], out / "policy.pt", "the best policy"):
        raise UsageError(f"{out}: training gave no policy with finite parameters")
    policy.load_state_dict(best["policy"])
    policy.eval()
    env.close()
    validate.close()
    return {"policy": policy, "history": state["history"], "best_validation": best["metrics"],
            "env_steps": int(state["env_steps"]), "train_wall_seconds": float(state["wall_seconds"]),
            "skipped_batches": int(state["skipped_batches"]), "nan_world_resets": int(state.get("nan_world_resets", 0)),
            "this_session_seconds": time.perf_counter() - t0, "command_switches": env.commands.switches,
            "target_respawns": env.commands.respawns}


def run_ppo(problem, art, tables, out: Path, resume: bool, progress: bool) -> dict:
    from ..envs.vec_env import ImitationVectorEnv
    from ..learn.ppo import ppo_state_dict, save_ppo_checkpoint, train_ppo

    p = problem.ppo
    e = problem.evaluation
    env = make_train_env(problem, art, tables, p.worlds, problem.seed + 1)
    venv = ImitationVectorEnv(env)
    validate = Validator(problem, art, tables, e.validation_schedules, e.validation_seconds, VALIDATION_SEED)
    best = {"metrics": None}

    def eval_fn(policy_fn):
        m = validate(policy_fn)
        if better(m, best["metrics"]):
            best["metrics"] = dict(m)
        return m

    ck = out / "ppo_checkpoint.pt"
    writer = SteerWriter(out, "ppo", p.max_env_steps, progress)
    outp = train_ppo(venv, cfg=p, policy_cfg=problem.policy, seed=problem.seed, eval_fn=eval_fn, progress_fn=writer,
                     resume=ck if (resume and ck.is_file()) else None)
    writer.close()
    save_ppo_checkpoint(outp, ck)
    _atomic_torch_save(ppo_state_dict(outp["model"], outp["norm"]), out / "ppo_policy.pt")
    venv.close()
    validate.close()
    return {"policy": outp["policy_fn"], "history": outp["history"], "env_steps": int(outp["env_steps"]),
            "train_wall_seconds": float(outp["wall_seconds"]), "best_validation": best["metrics"]}


def steps_to_velocity_error(history: list[dict], level: float) -> int | None:
    """environment steps of the first validation whose moving velocity error is at most
    ``level`` with no schedule falling"""
    for m in history:
        v = m.get("val/moving_velocity_error_m_s")
        if v is not None and v <= level and m.get("val/falls", 1.0) == 0.0:
            return int(m["time/env_steps"])
    return None


__all__ = ["Validator", "run_gradient", "run_ppo", "schedules", "steps_to_velocity_error", "TEST_SEED", "np"]
