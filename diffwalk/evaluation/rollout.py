"""Evaluation rollouts: W worlds play the looped reference with a deterministic policy, no
resets, no replay (a fall stays a fall), each from its own phase of the clip and with its own
perturbations:

- ``action_noise`` (W,): Gaussian noise on the policy's actions, in the action's units (the
  residual policy's 1 is ``env.residual_scale`` radians of drive target);
- ``obs_noise`` (W,): Gaussian noise on the observations, in units of each observation's
  standard deviation (the policy's running normaliser);
- a push: ``push_force`` (W, 3) [N] in the world frame on the root body's centre of mass for
  ``push_seconds`` from ``push_start`` (W,) [s];
- ``scale`` (W, 4): factors of the masses, ground stiffness, ground damping and friction.

Noise comes from ``seed`` alone, so a rollout repeats exactly. The state is recorded at every
physics step; the drives' effort (``diffwalk.sim.Effort``) at every decision, so that it can be
read up to a fall.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from ..envs.imitation import ImitationEnv
from ..envs.perturb import push_generalized_force


@dataclass
class Perturbation:
    """What disturbs each world of a rollout (see the module docstring)."""

    action_noise: np.ndarray | float = 0.0
    obs_noise: np.ndarray | float = 0.0
    push_force: np.ndarray | None = None
    push_start: np.ndarray | None = None
    push_seconds: float = 0.2
    scale: np.ndarray | None = None
    seed: int = 0


@dataclass
class Rollout:
    """What an evaluation rollout recorded."""

    q: np.ndarray
    """(n + 1, W, nq) the state at the start and after every physics step"""
    k: np.ndarray
    """(n + 1, W) the reference's physics step each state belongs to"""
    fall_step: np.ndarray
    """(W,) the first physics step (1..n) at which the world had fallen; -1: it did not"""
    effort: list | None
    """the effort accumulated up to the end of every decision (``sim.Effort``, one per decision)"""
    frame_skip: int
    hz: float
    """physics steps per second"""
    actions: np.ndarray | None = None
    """(decisions, W, action_size) the actions the simulator got (noise included)"""

    @property
    def steps(self) -> int:
        return self.q.shape[0] - 1

    @property
    def worlds(self) -> int:
        return self.q.shape[1]

    @property
    def fell(self) -> np.ndarray:
        return self.fall_step >= 0

    def seconds_without_fall(self) -> np.ndarray:
        return np.where(self.fell, self.fall_step, self.steps) / self.hz

    def effort_until_fall(self):
        """per world the effort up to the end of the decision in which it fell (or the end)"""
        from ..sim.model import Effort

        if not self.effort:
            return None
        last = len(self.effort) - 1
        idx = np.where(self.fell, np.minimum((self.fall_step - 1) // self.frame_skip, last), last)
        fields = {}
        for name in ("impulse", "square", "peak", "work", "joint_peak", "at_limit", "joint_square",
                     "joint_peak_commanded", "seconds"):
            stack = np.stack([getattr(e, name) for e in self.effort])  # (decisions, W, ...)
            fields[name] = stack[idx, np.arange(self.worlds)]
        return Effort(**fields)


def _per_world(x, W: int) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return np.full(W, float(a)) if a.ndim == 0 else a.reshape(W)


def playback_rollout(policy: Callable[[torch.Tensor], torch.Tensor], env: ImitationEnv, starts, seconds: float,
                     perturb: Perturbation | None = None, *, effort: bool = False, fall_height_m: float,
                     record_actions: bool = False) -> Rollout:
    """Run ``env.worlds`` worlds from the reference's physics steps ``starts`` (W,) for
    ``seconds``; see the module docstring. ``fall_height_m``: a world has fallen when its root is
    below this height or a part that may not touch the ground does."""
    p = perturb or Perturbation()
    W = env.worlds
    cfg = env.cfg
    art = env.art
    starts = torch.as_tensor(np.asarray(starts), dtype=torch.long).reshape(W)
    env.reset(torch.ones(W, dtype=torch.bool), phase_steps=starts)
    env.set_scale(None if p.scale is None else torch.as_tensor(np.asarray(p.scale, dtype=float)))
    gen = torch.Generator().manual_seed(int(p.seed))
    a_noise = torch.as_tensor(_per_world(p.action_noise, W), dtype=env.dtype)[:, None]
    o_noise = torch.as_tensor(_per_world(p.obs_noise, W), dtype=env.dtype)[:, None]
    obs_std = getattr(policy, "obs_std", None)
    obs_std = None if obs_std is None else torch.as_tensor(obs_std).to(env.dtype)
    push = p.push_force is not None
    if push:
        pf = torch.as_tensor(np.asarray(p.push_force, dtype=float), dtype=env.dtype).reshape(W, 3)
        ps = np.asarray(p.push_start, dtype=float).reshape(W)
    decisions = int(np.ceil(seconds / cfg.decision_seconds - 1e-9))
    dt = 1.0 / cfg.physics_hz
    qs = [env.q.detach().clone()]
    ks = [env.k.clone()]
    efforts, actions = [], []
    if effort:
        env.sim.reset_effort(W)
    with torch.no_grad():
        for d in range(decisions):
            obs = env.observe()
            if bool((o_noise > 0).any()):
                std = obs_std if obs_std is not None else torch.ones(obs.shape[1], dtype=obs.dtype)
                obs = obs + o_noise * std[None] * torch.randn(obs.shape, generator=gen, dtype=obs.dtype)
            a = policy(obs).to(env.dtype)
            if bool((a_noise > 0).any()):
                a = a + a_noise * torch.randn(a.shape, generator=gen, dtype=a.dtype)
            if record_actions:
                actions.append(a.clamp(-1, 1).numpy().copy())
            tau = None
            if push:
                step0 = d * cfg.frame_skip
                t = (step0 + np.arange(cfg.frame_skip)) * dt  # start of each physics step
                on = (t[:, None] >= ps[None] - 1e-9) & (t[:, None] < ps[None] + p.push_seconds - 1e-9)
                if on.any():
                    tau = torch.zeros(cfg.frame_skip, W, art.dof_count, dtype=env.dtype)
                    # the push's moment follows the root's rotation at the decision's start
                    full = push_generalized_force(art, env.q.detach(), pf)
                    tau = torch.where(torch.as_tensor(on)[:, :, None], full[None], tau)
            r = env.step(a, substates=True, tau=tau, effort=effort, metrics=False)
            k0 = ks[-1]
            for j, qj in enumerate(r.substates):
                qs.append(qj.clone())
                ks.append(k0 + j + 1)
            if effort:
                efforts.append(env.sim.effort(W))
    q_all = torch.stack(qs)  # (n + 1, W, nq)
    k_all = torch.stack(ks)
    n = q_all.shape[0] - 1
    # falls at every physics step, in one batch
    flat = q_all[1:].reshape(n * W, -1)
    # heights above the ground under the root and the parts (a terrain's: each world's own)
    fell = env.fell(flat, fall_height_m, index=env.terrain_index.repeat(n)).reshape(n, W).numpy()
    fall_step = np.where(fell.any(0), np.argmax(fell, axis=0) + 1, -1)
    env.set_scale(None)
    return Rollout(q=q_all.double().numpy(), k=k_all.numpy(), fall_step=fall_step, effort=efforts or None,
                   frame_skip=cfg.frame_skip, hz=cfg.physics_hz,
                   actions=np.stack(actions) if actions else None)
