"""Gradient policy learning through the simulator (Brax-like ``train(env, *, ...)``).

The method: DiffMimic's trajectory gradients with demonstration replay, in short windows as
in SHAC (without its critic):

- every world runs continuously; an *iteration* simulates ``horizon`` decisions of all worlds
  from where they are, through the differentiable simulator, with the policy in the loop;
- the loss is the imitation loss (:class:`~diffwalk.learn.config.LossConfig`) averaged over
  the window's decisions and worlds; its gradient w.r.t. the policy parameters flows back
  through the simulator, the observations and the policy at every decision of the window;
- demonstration replay: a world whose step terminates (pose error beyond
  ``env.reset_pose_error_m``, root height off, a part other than feet and shins on the
  ground, a non-finite state) is put back on the reference state at its current time, which
  also cuts its gradient there; episodes that reach ``episode_seconds`` restart at a random
  phase (reference state initialisation);
- a world whose state becomes non-finite (NaN or inf in q or qd: an exploding contact) is
  replayed like that, and besides: its loss of that step is left out (zero), and the gradient
  reaching the policy through its actions of the window is zero, so that one world's NaN
  never reaches the loss, the gradient or the other worlds; such resets are counted
  (``train/nan_world_resets``, cumulative);
- the gradient is clipped to a global norm; a batch whose loss or gradient is not finite is
  skipped (the parameters stay as they are) and reported; an update that would make a
  parameter non-finite is undone (the last finite parameters are restored, Adam's moments
  restarted) and counted as a skipped batch, so the policy is always finite;
- Adam with a cosine learning-rate decay over ``lr_decay_steps`` (default ``max_env_steps``), then
  held at ``lr_final``;
- optionally Gaussian noise on the training worlds' actions (``action_noise``), a perturbation
  that the policy learns to correct.

Metric names are namespaced: ``train/loss``, ``train/pose_error_m``, ``train/grad_norm``,
``train/replay_rate``, ``train/deepmimic_reward``, ``train/lr``, ``train/skipped_batches``,
``train/nan_world_resets``,
``time/env_steps``, ``time/wall_seconds``, ``time/env_steps_per_second``; ``eval/...`` from
``eval_fn``. ``progress_fn(step, metrics)`` is called after every iteration with the env step
count.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Callable

import torch

from ..envs.imitation import ImitationEnv
from .policy import Critic, MLPPolicy


def _lr_at(lr: float, lr_final: float, frac: float) -> float:
    frac = min(max(frac, 0.0), 1.0)
    return lr_final + 0.5 * (lr - lr_final) * (1.0 + math.cos(math.pi * frac))


def train(env: ImitationEnv, *, policy: MLPPolicy, horizon: int = 8, lr: float = 1e-3, lr_final: float = 1e-4,
          grad_clip: float = 1.0, weight_decay: float = 0.0, max_env_steps: int = 1_000_000,
          lr_decay_steps: int | None = None,
          max_minutes: float = 30.0, progress_fn: Callable[[int, dict], None] | None = None,
          eval_fn: Callable[[MLPPolicy], dict] | None = None, eval_every: int = 50,
          checkpoint_fn: Callable[[dict], None] | None = None, checkpoint_every: int = 25,
          resume: dict | None = None, log: Callable[[str], None] | None = None, action_noise: float = 0.0,
          seed: int = 0, critic: Critic | None = None, gamma: float = 0.95, lam: float = 0.95,
          critic_lr: float = 1e-3, critic_iters: int = 16, fall_penalty: float = 1.0, ema: float = 0.0,
          critic_warmup: int = 100, target_alpha: float = 0.2,
          stop_fn: Callable[[list[dict]], bool] | None = None,
          extend_fn: Callable[[list[dict]], bool] | None = None, extend_env_steps: int = 0,
          extend_minutes: float = 0.0) -> dict:
    """Train ``policy`` on ``env``; returns the final training state (see :func:`_state`).

    ``resume``: a state from a checkpoint (policy, optimizer, env, counters, history).
    ``eval_fn(policy) -> metrics`` runs every ``eval_every`` iterations and at the end;
    ``checkpoint_fn(state)`` every ``checkpoint_every`` iterations and at the end.
    ``action_noise``: standard deviation of Gaussian noise added to the training worlds' actions
    (a perturbation the policy learns to correct; the gradient flows through it unchanged).
    ``critic``: SHAC's terminal value: the window's objective becomes
    ``sum_t gamma^t l_t + w gamma^H C'(s_H)`` (divided by H), C fitted after every window to
    TD(lambda) targets of the losses (``fall_penalty`` at a termination) bootstrapped with the
    target critic C' (Polyak ``target_alpha``), in ``critic_iters`` minibatch steps; the weight
    w rises from 0 to 1 over the first ``critic_warmup`` iterations (an untrained critic's
    gradient is noise).
    ``ema`` > 0: Polyak averaging of the weights after every iteration; ``eval_fn`` sees the
    average, which the returned state holds as ``ema_policy`` (None without).
    ``stop_fn(history) -> bool``: checked after every iteration; True ends training (the state's
    ``stopped_early`` says so).
    ``extend_fn(history) -> bool``: a budget that adapts: once ``max_env_steps`` or
    ``max_minutes`` is spent, training goes on, by up to ``extend_env_steps`` and
    ``extend_minutes`` more, while it returns True (the state's ``extended`` says whether it did).
    """
    log = log or (lambda s: print(s, file=sys.stderr))
    opt = torch.optim.Adam(policy.parameters(), lr=lr, weight_decay=weight_decay)
    it, env_steps, wall0, skipped, nan_resets = 0, 0, 0.0, 0, 0
    history: list[dict] = []
    noise_gen = torch.Generator().manual_seed(int(seed) + 12345)
    copt = torch.optim.Adam(critic.parameters(), lr=critic_lr) if critic is not None else None
    target = None
    if critic is not None:
        import copy

        target = copy.deepcopy(critic)
        for p_ in target.parameters():
            p_.requires_grad_(False)
    if resume is not None:
        policy.load_state_dict(resume["policy"])
        opt.load_state_dict(resume["optimizer"])
        env.load_state_dict(resume["env"])
        torch.set_rng_state(resume["torch_rng"])
        it, env_steps, wall0 = int(resume["iteration"]), int(resume["env_steps"]), float(resume["wall_seconds"])
        skipped = int(resume["skipped_batches"])
        nan_resets = int(resume.get("nan_world_resets", 0))
        history = list(resume["history"])
        noise_gen.set_state(resume["noise_rng"])
        if critic is not None:
            critic.load_state_dict(resume["critic"])
            copt.load_state_dict(resume["critic_optimizer"])
            target.load_state_dict(resume.get("target_critic", resume["critic"]))
    avg = None
    if ema > 0:
        import copy

        avg = copy.deepcopy(policy)
        if resume is not None and resume.get("ema_policy") is not None:
            avg.load_state_dict(resume["ema_policy"])
        for p_ in avg.parameters():
            p_.requires_grad_(False)
    W = env.worlds
    t_start = time.perf_counter()
    last_eval: dict = {}

    def wall() -> float:
        return wall0 + time.perf_counter() - t_start

    def state() -> dict:
        st = {"policy": policy.state_dict(), "optimizer": opt.state_dict(), "env": env.state_dict(),
              "torch_rng": torch.get_rng_state(), "noise_rng": noise_gen.get_state(), "iteration": it,
              "env_steps": env_steps, "wall_seconds": wall(), "skipped_batches": skipped,
              "nan_world_resets": nan_resets, "history": history}
        if critic is not None:
            st["critic"] = critic.state_dict()
            st["critic_optimizer"] = copt.state_dict()
            st["target_critic"] = target.state_dict()
        st["ema_policy"] = None if avg is None else avg.state_dict()
        st["stopped_early"] = stopped
        st["extended"] = extended
        return st

    stopped = bool(resume.get("stopped_early", False)) if resume is not None else False
    last_finite = [p.detach().clone() for p in policy.parameters()]
    nan_logged = False
    extended = bool(resume.get("extended", False)) if resume is not None else False

    def budget_left() -> bool:
        nonlocal extended
        if env_steps < max_env_steps and wall() < max_minutes * 60.0:
            return True
        if (extend_fn is None or env_steps >= max_env_steps + extend_env_steps
                or wall() >= (max_minutes + extend_minutes) * 60.0 or not extend_fn(history)):
            return False
        if not extended:
            log(f"the budget is spent at {env_steps} environment steps and {wall() / 60:.1f} min, but the "
                f"validation still improves: going on (up to {max_env_steps + extend_env_steps} steps, "
                f"{max_minutes + extend_minutes:g} min)")
        extended = True
        return True

    while not stopped and budget_left():
        cur_lr = _lr_at(lr, lr_final, env_steps / (lr_decay_steps or max_env_steps))
        for g in opt.param_groups:
            g["lr"] = cur_lr
        t_it = time.perf_counter()
        total = 0.0
        pe_sum = torch.zeros(())
        rew_sum = torch.zeros(())
        replays = 0
        obs_seen, losses, dones = [], [], []
        causes: dict[str, int] = {}
        nan_worlds = torch.zeros(W, dtype=torch.bool)  # worlds whose state went non-finite in this window
        for t in range(horizon):
            obs = env.observe()
            obs_seen.append(obs.detach())
            action = policy(obs)
            if action_noise > 0:
                action = action + action_noise * torch.randn(action.shape, generator=noise_gen, dtype=action.dtype)
            if action.requires_grad:  # a NaN world's gradient stops at its actions (see the module docstring)
                action.register_hook(lambda g, bad=nan_worlds: torch.where(bad[:, None], torch.zeros_like(g), g))
            r = env.step(action)
            nonfinite = r.causes["nonfinite"]
            if bool(nonfinite.any()):
                nan_worlds |= nonfinite  # in place: the hooks see it at backward time
                nan_resets += int(nonfinite.sum())
            step_loss = torch.where(nonfinite, torch.zeros_like(r.loss), r.loss)
            total = total + (gamma ** t if critic is not None else 1.0) * step_loss.mean()
            losses.append(step_loss.detach())
            dones.append(r.terminated)
            pe_sum += torch.where(nonfinite, torch.zeros_like(r.pose_error), r.pose_error).sum() / max(
                int((~nonfinite).sum()), 1)
            rew_sum += r.reward.mean()
            replays += int(r.terminated.sum())
            for c, v in r.causes.items():
                causes[c] = causes.get(c, 0) + int(v.sum())
            env.replay(r.terminated)
            env.reset(r.truncated)
        if critic is not None:
            obs_end = env.observe()
            obs_seen.append(obs_end.detach())
            weight = min(1.0, it / max(critic_warmup, 1))
            total = total + weight * gamma ** horizon * target(policy.norm(obs_end)).mean()
        loss = total / horizon
        opt.zero_grad(set_to_none=True)
        ok = bool(torch.isfinite(loss))
        gnorm = float("nan")
        if ok:
            loss.backward()
            grads = [p.grad for p in policy.parameters() if p.grad is not None]
            gnorm = float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])))
            ok = math.isfinite(gnorm)
        if ok:
            torch.nn.utils.clip_grad_norm_(policy.parameters(), grad_clip)
            opt.step()
            if all(bool(torch.isfinite(p).all()) for p in policy.parameters()):
                last_finite = [p.detach().clone() for p in policy.parameters()]
            else:
                with torch.no_grad():
                    for p, keep in zip(policy.parameters(), last_finite):
                        p.copy_(keep)
                opt.state.clear()
                skipped += 1
                ok = False
                log(f"train: iteration {it}: the update made parameters non-finite; restored the last finite "
                    f"ones and restarted Adam's moments ({skipped} batches skipped so far)")
        else:
            skipped += 1
            opt.zero_grad(set_to_none=True)
            log(f"train: iteration {it}: loss {float(loss.detach()):.4g}, gradient norm {gnorm:.4g}: not finite, "
                f"batch skipped ({skipped} so far); the policy is unchanged")
        closs = float("nan")
        if critic is not None and ok:
            closs = _fit_critic(critic, target, copt, policy, obs_seen, losses, dones, gamma, lam, fall_penalty,
                                critic_iters)
            with torch.no_grad():
                for pt, pc in zip(target.parameters(), critic.parameters()):
                    pt.mul_(target_alpha).add_(pc.detach(), alpha=1.0 - target_alpha)
            obs_seen = obs_seen[:-1]
        elif critic is not None:
            obs_seen = obs_seen[:-1]
        env.detach()
        bad = ~(torch.isfinite(env.q).all(1) & torch.isfinite(env.qd).all(1))
        if bool(bad.any()):
            env.replay(bad)
            nan_resets += int(bad.sum())
        if bool(nan_worlds.any()) and not nan_logged:  # said once a run; the metrics count them all
            nan_logged = True
            log(f"train: iteration {it}: {int(nan_worlds.sum())} world(s) with a non-finite state reset to the "
                f"reference; their loss left out, their gradient zero (train/nan_world_resets counts them)")
        policy.norm.update(torch.cat(obs_seen))
        if avg is not None:
            with torch.no_grad():
                for pa, pp in zip(avg.parameters(), policy.parameters()):
                    pa.mul_(ema).add_(pp.detach(), alpha=1.0 - ema)
                avg.norm.load_state_dict(policy.norm.state_dict())
        it += 1
        env_steps += W * horizon
        dt = time.perf_counter() - t_it
        m = {
            "train/loss": float(loss.detach()) if math.isfinite(float(loss.detach())) else float("nan"),
            "train/pose_error_m": float(pe_sum) / horizon,
            "train/deepmimic_reward": float(rew_sum) / horizon,
            "train/grad_norm": gnorm,
            "train/replay_rate": replays / (W * horizon),
            **{f"train/replay_{c}": v / (W * horizon) for c, v in causes.items()},
            "train/lr": cur_lr,
            "train/skipped_batches": skipped,
            "train/nan_world_resets": nan_resets,
            **({"train/critic_loss": closs} if critic is not None else {}),
            "time/env_steps": env_steps,
            "time/wall_seconds": wall(),
            "time/env_steps_per_second": W * horizon / dt,
            "time/iteration": it,
        }
        if eval_fn is not None and (it % eval_every == 0):
            last_eval = eval_fn(policy if avg is None else avg)
            m.update(last_eval)
        history.append(m)
        if progress_fn is not None:
            progress_fn(env_steps, m)
        if stop_fn is not None and stop_fn(history):
            stopped = True
        if checkpoint_fn is not None and it % checkpoint_every == 0:
            checkpoint_fn(state())
    final = state()
    if checkpoint_fn is not None:
        checkpoint_fn(final)
    return final


def _fit_critic(critic: Critic, target: Critic, copt, policy: MLPPolicy, obs_seen: list, losses: list,
                dones: list, gamma: float, lam: float, fall_penalty: float, iters: int, minibatches: int = 4) -> float:
    """TD(lambda) targets of the window's losses (bootstrapped with the target critic), then
    ``iters`` Adam steps on random minibatches"""
    H = len(losses)
    with torch.no_grad():
        x = policy.norm(torch.stack(obs_seen))  # (H + 1, W, D)
        v = target(x)  # (H + 1, W)
        G = torch.zeros_like(v[:H])
        nxt = v[H]
        for t in range(H - 1, -1, -1):
            boot = (1.0 - lam) * v[t + 1] + lam * nxt
            g = torch.where(dones[t], losses[t] + fall_penalty, losses[t] + gamma * boot)
            G[t] = g
            nxt = g
        xs, ys = x[:H].reshape(-1, x.shape[-1]), G.reshape(-1)
        ok = torch.isfinite(ys) & torch.isfinite(xs).all(1)
        xs, ys = xs[ok], ys[ok]
    last = float("nan")
    n = len(ys)
    size = max(n // minibatches, 1)
    for _ in range(iters):
        idx = torch.randperm(n)[:size]
        copt.zero_grad(set_to_none=True)
        lv = ((critic(xs[idx]) - ys[idx]) ** 2).mean()
        lv.backward()
        torch.nn.utils.clip_grad_norm_(critic.parameters(), 1.0)
        copt.step()
        last = float(lv.detach())
    return last
