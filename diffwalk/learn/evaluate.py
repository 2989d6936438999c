"""Evaluation of a controller: looped playback of the reference from its start pose.

One world starts on the reference's first frame and runs for ``seconds`` of simulated time
with the deterministic policy, *without* resets or replay (a fall stays a fall). At every
physics step (75 Hz) it measures:

- ``eval/pose_error_m``: DiffMimic's pose error, the mean L2 distance of root-relative body
  positions to the reference [m], averaged over every physics step of the playback;
- ``eval/deepmimic_reward``: DeepMimic's imitation reward (0-1) at the end of every decision
  (it needs velocities, which the state has there), averaged over the playback;
- ``eval/seconds_without_fall``: time until the first fall (root below
  ``fall_height_m`` or a part other than feet and shins on the ground), or the whole
  playback;
- ``eval/pose_error_before_fall_m``: the pose error averaged up to that time;
- per-body errors by phase of the clip (for the per-joint error plot).

The simulated trajectory (q at every physics step) comes back for the BVH and the preview.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ..character import Articulation
from ..envs.imitation import ImitationEnv
from ..rewards import pose_error_m
from .config import EnvConfig, EvalConfig
from .playback import Playback


def evaluate(policy: Callable[[torch.Tensor], torch.Tensor], art: Articulation, playback: Playback,
             env_cfg: EnvConfig, cfg: EvalConfig = EvalConfig(), *, seconds: float | None = None,
             env: ImitationEnv | None = None, phase_bins: int = 20) -> tuple[dict, dict]:
    """Returns (metrics, trajectory): trajectory holds ``q`` (n + 1, nq) of the simulation and
    ``q_ref`` of the reference at every physics step, ``body_error`` (n, nb) [m],
    ``body_error_by_phase`` (phase_bins, nb) and ``phase`` (n,)."""
    seconds = cfg.seconds if seconds is None else seconds
    own = env is None
    if own:
        env = ImitationEnv(art, playback, env_cfg, worlds=1, seed=0, sim_threads=1)
    decisions = int(np.ceil(seconds / env_cfg.decision_seconds))
    env.reset(torch.ones(1, dtype=torch.bool), phase_steps=torch.tensor(0))
    qs = [env.q[0].detach().clone()]
    ks, rew = [], []
    obs_fn = env.observer
    with torch.no_grad():
        for _ in range(decisions):
            obs = env.observe()
            a = policy(obs)
            k0 = int(env.k[0])
            r = env.step(a, substates=True)
            for j, qj in enumerate(r.substates):
                qs.append(qj[0].clone())
                ks.append(k0 + j + 1)
            # DeepMimic's reward needs velocities: at the decision's end state
            rew.extend([float(env.deepmimic(env.kinematics(), env.ref(env.k))[0][0])] * len(r.substates))
        # positions at every physics step, in one batch
        q_all = torch.stack(qs[1:])
        k_all = torch.as_tensor(ks, dtype=torch.long)
        kin = obs_fn.kinematics(q_all, torch.zeros(len(ks), art.dof_count, dtype=q_all.dtype))
        ref = env.ref(k_all)
        bp, rp = kin["body_pos"], ref["body_pos"]
        body_err = torch.linalg.vector_norm((bp - bp[:, :1]) - (rp - rp[:, :1]), dim=-1).double().numpy()
        pe = pose_error_m(bp, rp).double().numpy()
        phase = env.playback.phase(k_all).double().numpy()
        fell = ((q_all[:, 2] < cfg.fall_height_m) | obs_fn.bad_contact(kin)).numpy()
        fall_step = int(np.argmax(fell)) + 1 if fell.any() else None
    pe_arr = np.array(pe)
    n = len(pe_arr)
    fall_at = n if fall_step is None else fall_step
    dt = 1.0 / env_cfg.physics_hz
    bins = np.minimum((phase * phase_bins).astype(int), phase_bins - 1)
    by_phase = np.stack([body_err[bins == b].mean(0) if np.any(bins == b) else np.full(art.body_count, np.nan)
                         for b in range(phase_bins)])
    metrics = {
        "eval/pose_error_m": float(pe_arr.mean()),
        "eval/deepmimic_reward": float(np.mean(rew)),
        "eval/seconds_without_fall": float(fall_at * dt),
        "eval/pose_error_before_fall_m": float(pe_arr[:max(fall_at, 1)].mean()),
        "eval/seconds": float(n * dt),
        "eval/fell": fall_step is not None,
    }
    traj = {"q": torch.stack(qs).double().numpy(), "q_ref": playback.q_numpy(n + 1, 0),
            "body_error": body_err, "body_error_by_phase": by_phase, "phase": phase}
    if own:
        env.close()
    return metrics, traj


def robustness(policy: Callable[[torch.Tensor], torch.Tensor], art: Articulation, playback: Playback,
               env_cfg: EnvConfig, cfg: EvalConfig = EvalConfig(), *, starts: int = 16,
               seconds: float | None = None, env: ImitationEnv | None = None) -> dict:
    """Looped playbacks from ``starts`` phases spread over the cycle (one world each, no resets):
    ``eval/starts_without_fall`` (the share that run ``seconds`` without falling) and
    ``eval/starts_pose_error_m`` (the mean pose error over all of them, at the decisions)."""
    seconds = cfg.seconds if seconds is None else seconds
    own = env is None
    if own:
        env = ImitationEnv(art, playback, env_cfg, worlds=starts, seed=0)
    starts = env.worlds
    env.reset(torch.ones(starts, dtype=torch.bool),
              phase_steps=(torch.arange(starts) * playback.frames) // starts)
    fell = torch.zeros(starts, dtype=torch.bool)
    pe = []
    with torch.no_grad():
        for _ in range(int(np.ceil(seconds / env_cfg.decision_seconds))):
            r = env.step(policy(env.observe()))
            kin = env.kinematics()
            fell |= (env.q[:, 2] < cfg.fall_height_m) | env.observer.bad_contact(kin)
            pe.append(r.pose_error)
    if own:
        env.close()
    return {"eval/starts_without_fall": float((~fell).float().mean()),
            "eval/starts_pose_error_m": float(torch.stack(pe).mean()), "eval/starts": starts}
