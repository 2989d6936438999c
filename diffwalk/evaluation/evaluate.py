"""The evaluations of an imitation controller: validation, test and robustness.

- **Validation** (periodic during training, and what the checkpoint is chosen on): 16 phase
  starts placed between the test's (offset by half a spacing), ``gradient.eval_seconds`` long,
  with Gaussian action noise of ``eval.validation_noise`` from the validation seed. Scored by
  the starts that do not fall, then the pose error plus the mean global root error.
- **Test** (reported): 16 phase starts spread over the cycle, the first at the clip's start,
  ``eval.seconds`` (20 s) each, deterministic and without noise: posture, global path and
  effort (``metrics``), mean and worst over the starts. Never used to choose anything.
- **Robustness** (``diffwalk evaluate``, and at the end of an imitate run): pushes, noise,
  a changed world (``robustness``) and MuJoCo (``transfer``).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..envs.imitation import ImitationEnv
from .config import RobustnessConfig
from .metrics import effort_metrics, motion_metrics, reference_scale, summarise
from .robustness import default_fall_height, run_model_tests, run_pushes
from .rollout import Perturbation, playback_rollout

VALIDATION_SEED = 7919
"""the validation rollouts' noise seed (the test's noise tests use RobustnessConfig.seed)"""


def fall_height(art, cfg) -> float:
    return default_fall_height(art) if cfg.fall_height_m is None else float(cfg.fall_height_m)


class Validator:
    """The periodic validation (see the module docstring) on a reusable batch of worlds."""

    def __init__(self, art, playback, env_cfg, loss_cfg, eval_cfg, seconds: float, starts: int = 16,
                 threads: int | None = None):
        self.env = ImitationEnv(art, playback, env_cfg, loss_cfg, worlds=starts, seed=0, sim_threads=threads)
        self.starts = playback.spread(starts, offset=0.5)
        self.seconds = seconds
        self.noise = eval_cfg.validation_noise
        self.push = eval_cfg.validation_push_n_per_kg * float(art.total_mass)
        self.fall = fall_height(art, eval_cfg)
        self.calls = 0

    def __call__(self, policy) -> dict:
        seed = VALIDATION_SEED + self.calls
        p = Perturbation(action_noise=self.noise, seed=seed)
        if self.push > 0:
            rng = np.random.default_rng(seed)
            W = len(self.starts)
            ang = rng.uniform(0, 2 * np.pi, W)
            p.push_force = self.push * np.stack([np.cos(ang), np.sin(ang), np.zeros(W)], 1)
            p.push_start = rng.uniform(min(1.0, self.seconds / 3), max(self.seconds - 2.0, self.seconds / 2), W)
        ro = playback_rollout(policy, self.env, self.starts, self.seconds, p, fall_height_m=self.fall)
        self.calls += 1
        mm = motion_metrics(ro, self.env)
        ok = ~ro.fell
        return {"val/starts_without_fall": float(ok.mean()), "val/pose_error_m": float(mm["pose_error_m"].mean()),
                "val/root_error_mean_m": float(mm["root_error_mean_m"].mean()),
                "val/seconds_without_fall": float(ro.seconds_without_fall().mean()),
                "val/score": validation_score(float(ok.mean()), float(mm["pose_error_m"].mean()),
                                              float(mm["root_error_mean_m"].mean()))}

    def close(self):
        self.env.close()


def validation_score(starts_ok: float, pose_error: float, root_error: float) -> float:
    """higher is better: every start that walks counts more than any error"""
    return starts_ok - 0.1 * min(pose_error + 0.1 * root_error, 9.99)


def better(a: dict, b: dict | None) -> bool:
    """validation a is better than b"""
    return b is None or a["val/score"] > b["val/score"]


def test_rollouts(policy, art, playback, env_cfg, loss_cfg, eval_cfg, *, seconds: float | None = None,
                  threads: int | None = None) -> tuple[dict, dict]:
    """The test (see the module docstring): (metrics, trajectory of the first start, which
    begins at the clip's start: ``q`` and ``q_ref`` at every physics step, per-body errors)."""
    import torch

    seconds = eval_cfg.seconds if seconds is None else seconds
    S = eval_cfg.starts
    env = ImitationEnv(art, playback, env_cfg, loss_cfg, worlds=S, seed=0, sim_threads=threads)
    starts = playback.spread(S)
    ro = playback_rollout(policy, env, starts, seconds, effort=True, fall_height_m=fall_height(art, eval_cfg))
    mm = motion_metrics(ro, env)
    mb = motion_metrics(ro, env, until_fall=True)
    em = effort_metrics(ro, art)
    summary = summarise({**mm, **em}, art, ro)
    summary["pose_error_before_fall_m"] = {"mean": float(mb["pose_error_m"].mean()),
                                           "worst": float(mb["pose_error_m"].max())}
    summary.update(reference_scale(playback, art))
    summary["start_steps"] = starts.tolist()
    summary["per_start"] = [{"start_step": int(starts[i]), "fell": bool(ro.fell[i]),
                             "seconds_without_fall": float(ro.seconds_without_fall()[i]),
                             "pose_error_m": float(mm["pose_error_m"][i]),
                             "root_error_mean_m": float(mm["root_error_mean_m"][i])} for i in range(S)]
    # the clip's own start (world 0): the trajectory for the BVH, the preview, per-body errors
    q0 = ro.q[:, 0]
    n = ro.steps
    k0 = torch.as_tensor(ro.k[1:, 0])
    kin = env.observer.kinematics(torch.as_tensor(q0[1:], dtype=env.dtype), None)
    ref = playback.at(k0)
    bp, rp = kin["body_pos"].double(), ref["body_pos"].double()
    body_err = torch.linalg.vector_norm((bp - bp[:, :1]) - (rp - rp[:, :1]), dim=-1).numpy()
    phase = playback.phase(k0).double().numpy()
    bins = np.minimum((phase * 20).astype(int), 19)
    by_phase = np.stack([body_err[bins == b].mean(0) if np.any(bins == b) else np.full(art.body_count, np.nan)
                         for b in range(20)])
    traj = {"q": q0, "q_ref": playback.at(torch.as_tensor(ro.k[:, 0]))["q"].double().numpy(),
            "body_error": body_err, "body_error_by_phase": by_phase, "phase": phase,
            "pose_error_by_step": mm["pose_error_by_step"][:, 0], "fell_step": int(ro.fall_step[0]), "steps": n}
    env.close()
    return summary, traj


def robustness(policy, art, playback, env_cfg, loss_cfg, eval_cfg, rcfg: RobustnessConfig, *,
               progress: Callable[[str], None] | None = None, threads: int | None = None) -> dict:
    """pushes, noise, a changed world and MuJoCo (see the package docstring)"""
    t0 = time.perf_counter()
    fall = fall_height(art, eval_cfg)

    def make_env(W):
        return ImitationEnv(art, playback, env_cfg, loss_cfg, worlds=W, seed=0, sim_threads=threads)

    out = {"model_tests": run_model_tests(policy, make_env, rcfg, fall, progress)}
    t1 = time.perf_counter()
    pushes = run_pushes(policy, make_env, rcfg, fall, progress)
    for p in pushes.values():
        p["velocity_change_m_s"] = p["impulse_Ns"] / float(art.total_mass)
    out["pushes"] = pushes
    t2 = time.perf_counter()
    if rcfg.mujoco:
        from .transfer import mujoco_rollouts

        if progress:
            progress(f"MuJoCo: {rcfg.mujoco_starts} starts x {rcfg.mujoco_seconds:g} s")
        env1 = make_env(1)
        starts = playback.spread(rcfg.mujoco_starts)
        out["mujoco"] = mujoco_rollouts(policy, env1, starts, rcfg.mujoco_seconds, fall)
        env1.close()
    t3 = time.perf_counter()
    out["seconds"] = {"model_tests": t1 - t0, "pushes": t2 - t1, "mujoco": t3 - t2, "total": t3 - t0}
    return out
