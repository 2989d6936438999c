"""Robustness of a controller: DeepMimic's push protocol, noise, and a changed world.

- **Pushes** (DeepMimic, Peng et al. 2018, its Table 3): a force on the pelvis for 0.2 s at a
  random phase of the cycle, forward, backward, to the left and to the right of the
  reference's walking direction, raised in 10 N steps; the result per direction is the
  largest force that the controller survives (no fall within 5 s of the push) at every phase
  tried, at that force and every smaller one. Force levels are simulated as batches of worlds.
- **Noise**: Gaussian noise on the actions and on the observations, 20 s from 16 phase starts.
- **A changed world**: the ground's stiffness and damping, friction and the body masses scaled,
  20 s from 16 phase starts.

Every world of the noise and model tests runs in one batch (per-world factors of the model:
``Control.scale``).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..envs.imitation import ImitationEnv
from ..learn.playback import spread_starts
from .config import RobustnessConfig
from .metrics import motion_metrics
from .rollout import Perturbation, playback_rollout


def path_frame(env: ImitationEnv) -> tuple[np.ndarray, np.ndarray]:
    """(forward, left) unit vectors of the reference's walking direction (its heading at the
    start where it walks in place)"""
    d = env.playback.displacement.double().numpy()[:2]
    if np.linalg.norm(d) < 1e-6:
        x, y, z, w = env.playback.q[0, 3:7].double().numpy()
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        d = np.array([np.cos(yaw), np.sin(yaw)])
    f = d / np.linalg.norm(d)
    return np.array([f[0], f[1], 0.0]), np.array([-f[1], f[0], 0.0])


def model_tests(cfg: RobustnessConfig) -> list[tuple[str, dict]]:
    """(name, perturbation of one world) of the noise and model-change tests, baseline first"""
    tests = [("baseline", {})]
    tests += [(f"action_noise_{s:g}", {"action_noise": s}) for s in cfg.action_noise]
    tests += [(f"obs_noise_{s:g}", {"obs_noise": s}) for s in cfg.obs_noise]
    for key, col in (("contact_stiffness", 1), ("contact_damping", 2), ("friction", 3), ("mass", 0)):
        for f in getattr(cfg, key):
            sc = [1.0, 1.0, 1.0, 1.0]
            sc[col] = f
            tests.append((f"{key}_x{f:g}", {"scale": sc}))
    return tests


def run_model_tests(policy: Callable, make_env: Callable[[int], ImitationEnv], cfg: RobustnessConfig,
                    fall_height_m: float, progress: Callable[[str], None] | None = None) -> dict:
    """every noise and model-change test in one batch: per test falls, seconds without a fall,
    pose error and root error (mean and worst over the starts)"""
    tests = model_tests(cfg)
    S = cfg.starts
    W = len(tests) * S
    env = make_env(W)
    starts = np.tile(env.playback.spread(S), len(tests))
    an = np.zeros(W)
    on = np.zeros(W)
    sc = np.ones((W, 4))
    for i, (_, p) in enumerate(tests):
        sl = slice(i * S, (i + 1) * S)
        an[sl] = p.get("action_noise", 0.0)
        on[sl] = p.get("obs_noise", 0.0)
        sc[sl] = p.get("scale", [1.0] * 4)
    if progress:
        progress(f"noise and model tests: {len(tests)} tests x {S} starts, {cfg.seconds:g} s")
    ro = playback_rollout(policy, env, starts, cfg.seconds,
                          Perturbation(action_noise=an, obs_noise=on, scale=sc, seed=cfg.seed),
                          fall_height_m=fall_height_m)
    mm = motion_metrics(ro, env, until_fall=True)
    env.close()
    out = {}
    swf = ro.seconds_without_fall()
    for i, (name, p) in enumerate(tests):
        sl = slice(i * S, (i + 1) * S)
        out[name] = {"perturbation": p, "starts": S, "falls": int(ro.fell[sl].sum()),
                     "passed": bool(not ro.fell[sl].any()),
                     "seconds_without_fall": {"mean": float(swf[sl].mean()), "worst": float(swf[sl].min())},
                     "pose_error_m": {"mean": float(mm["pose_error_m"][sl].mean()),
                                      "worst": float(mm["pose_error_m"][sl].max())},
                     "root_error_mean_m": {"mean": float(mm["root_error_mean_m"][sl].mean()),
                                           "worst": float(mm["root_error_mean_m"][sl].max())}}
    return out


def run_push_test(policy: Callable, make_env: Callable[[int], ImitationEnv], cfg: RobustnessConfig,
                  direction: str, fall_height_m: float, progress: Callable[[str], None] | None = None) -> dict:
    """the largest force [N] survived in ``direction`` (see the module docstring)"""
    levels_all = np.arange(1, int(cfg.push_max_n / cfg.push_step_n) + 1) * cfg.push_step_n
    rng = np.random.default_rng(cfg.seed + {"forward": 0, "backward": 1, "left": 2, "right": 3}[direction])
    P = cfg.push_phases
    survived_at = []
    first_fail = None
    for b0 in range(0, len(levels_all), cfg.push_batch):
        levels = levels_all[b0:b0 + cfg.push_batch]
        W = len(levels) * P
        env = make_env(W)
        fwd, left = path_frame(env)
        unit = {"forward": fwd, "backward": -fwd, "left": left, "right": -left}[direction]
        # the same random phases at every force: the push lands at phase ph of the cycle
        phase = rng.uniform(0.0, 1.0, size=P)
        frames = env.playback.frames
        warm = int(round(cfg.push_warmup_s * env.cfg.physics_hz))
        starts = np.tile(((phase * frames).astype(int) - warm) % frames, len(levels))
        force = np.repeat(levels, P)[:, None] * unit[None]
        if progress:
            progress(f"push {direction}: {levels[0]:g}-{levels[-1]:g} N x {P} phases")
        ro = playback_rollout(policy, env, starts, cfg.push_warmup_s + cfg.push_watch_s,
                              Perturbation(push_force=force, push_start=np.full(W, cfg.push_warmup_s),
                                           push_seconds=cfg.push_seconds, seed=cfg.seed),
                              fall_height_m=fall_height_m)
        env.close()
        ok = ~ro.fell.reshape(len(levels), P)
        early = (ro.fall_step >= 0) & (ro.fall_step / ro.hz < cfg.push_warmup_s - 1e-9)
        if early.any():  # fell before the push: the controller does not walk from there
            ok &= ~early.reshape(len(levels), P)
        for L, row in zip(levels, ok):
            survived_at.append((float(L), int(row.sum())))
        bad = np.nonzero(~ok.all(1))[0]
        if len(bad):
            first_fail = float(levels[bad[0]])
            break
    largest = (first_fail - cfg.push_step_n) if first_fail is not None else float(levels_all[-1])
    return {"direction": direction, "largest_survived_N": max(largest, 0.0), "first_fall_N": first_fail,
            "phases": P, "step_N": cfg.push_step_n, "max_tried_N": float(levels_all[-1]),
            "impulse_Ns": max(largest, 0.0) * cfg.push_seconds,
            "survived_phases_by_force": survived_at}


def run_pushes(policy, make_env, cfg: RobustnessConfig, fall_height_m: float, progress=None) -> dict:
    return {d: run_push_test(policy, make_env, cfg, d, fall_height_m, progress) for d in cfg.push_directions}


def default_fall_height(art) -> float:
    """a fall: the root below half its rest height"""
    return 0.5 * float(art.body_pos[0][2])


__all__ = ["run_model_tests", "run_push_test", "run_pushes", "path_frame", "spread_starts", "default_fall_height",
           "model_tests"]
