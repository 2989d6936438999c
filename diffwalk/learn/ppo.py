"""The PPO baseline: stable-baselines3 on the same simulator, observations, actions and rewards.

The Gymnasium vector environment (:class:`diffwalk.envs.vec_env.ImitationVectorEnv`) is adapted
to stable-baselines3's own ``VecEnv`` interface (:class:`SB3VecEnv`: SB3 does not take Gymnasium
vector environments). SB3's ``VecNormalize`` standardises observations (as the gradient
method's running normaliser does) and rewards. The policy and value networks are MLPs of the
same hidden sizes as the gradient method's policy; the Gaussian's mean is the action (clipped to
[-1, 1] by SB3, then mapped like the gradient policy's output).

Environment steps are counted as for the gradient method: one decision of one world.
``train_ppo`` evaluates the deterministic policy with the same looped-playback evaluation every
``eval_every_steps`` (five times as often during the first ten of those intervals, as the
gradient method does) and reports the metrics through ``progress_fn``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from ..envs.vec_env import ImitationVectorEnv
from .config import PolicyConfig, PPOConfig


class SB3VecEnv(VecEnv):
    """A Gymnasium ``ImitationVectorEnv`` seen through stable-baselines3's VecEnv interface."""

    def __init__(self, venv: ImitationVectorEnv):
        self.venv = venv
        self.render_mode = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions = None

    def reset(self):
        seed = self._seeds[0]
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        return obs.astype(np.float32)

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        done = term | trunc
        infos = [{"pose_error_m": float(info["pose_error_m"][i]), "nonfinite": bool(info["nonfinite"][i])}
                 for i in range(self.num_envs)]
        if "final_obs" in info:
            for i in np.nonzero(info["_final_obs"])[0]:
                infos[i]["terminal_observation"] = info["final_obs"][i].astype(np.float32)
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs.astype(np.float32), rew.astype(np.float32), done, infos

    def close(self):
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        if attr_name == "render_mode":
            return [None] * len(self._get_indices(indices))
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))

    def seed(self, seed=None):
        self._seeds = [seed] * self.num_envs
        return self._seeds

    def get_images(self):
        return []


class PPOPolicyFn:
    """The deterministic PPO policy as ``obs (B, D) tensor -> action (B, A) tensor`` (with the
    VecNormalize statistics frozen at the time of the call)."""

    def __init__(self, model: PPO, norm: VecNormalize):
        self.model = model
        self.norm = norm

    @property
    def obs_std(self) -> torch.Tensor:
        """the standard deviation of each observation (VecNormalize's running statistics)"""
        return torch.as_tensor(np.sqrt(np.asarray(self.norm.obs_rms.var) + self.norm.epsilon))

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        o = self.norm.normalize_obs(obs.detach().to(torch.float32).numpy())
        a, _ = self.model.predict(o, deterministic=True)
        return torch.as_tensor(np.clip(a, -1.0, 1.0))


class _Callback(BaseCallback):
    def __init__(self, *, norm, eval_fn, eval_every, progress_fn, max_seconds, wall0, steps0, history, W):
        super().__init__()
        self.norm, self.eval_fn, self.eval_every = norm, eval_fn, eval_every
        self.progress_fn, self.max_seconds = progress_fn, max_seconds
        self.t0 = time.perf_counter()
        self.wall0 = wall0
        self.steps0 = steps0
        self.history = history
        self.dense_until = 10 * eval_every
        """evaluations five times as often up to this many steps (the gradient method's schedule)"""
        self.next_eval = self._next(steps0)
        self.pe_acc, self.rew_acc, self.n_acc = 0.0, 0.0, 0
        self.nan_resets = int(history[-1].get("train/nan_world_resets", 0)) if history else 0
        """worlds reset because their state became non-finite (cumulative, as the gradient method's)"""
        self.W = W
        self.t_last = time.perf_counter()
        self.steps_last = steps0

    def wall(self) -> float:
        return self.wall0 + time.perf_counter() - self.t0

    def _next(self, steps: int) -> int:
        every = self.eval_every if steps >= self.dense_until else max(self.eval_every // 5, 1)
        return (steps // every + 1) * every

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        if infos:
            pe = [i["pose_error_m"] for i in infos if not i.get("nonfinite")]
            self.nan_resets += len(infos) - len(pe)
            self.pe_acc += float(np.mean(pe)) if pe else 0.0
            self.n_acc += 1
        rew = self.locals.get("rewards")
        if rew is not None:
            self.rew_acc += float(np.mean(self.training_env.get_original_reward())) if hasattr(
                self.training_env, "get_original_reward") else float(np.mean(rew))
        steps = self.num_timesteps  # cumulative: a resumed model keeps counting
        if steps >= self.next_eval:
            self.next_eval = self._next(steps)
            now = time.perf_counter()
            m = {
                "train/pose_error_m": self.pe_acc / max(self.n_acc, 1),
                "train/deepmimic_reward": self.rew_acc / max(self.n_acc, 1),
                "train/nan_world_resets": self.nan_resets,
                "time/env_steps": steps, "time/wall_seconds": self.wall(),
                "time/env_steps_per_second": (steps - self.steps_last) / max(now - self.t_last, 1e-9),
            }
            self.t_last, self.steps_last = now, steps
            self.pe_acc, self.rew_acc, self.n_acc = 0.0, 0.0, 0
            if self.eval_fn is not None:
                m.update(self.eval_fn(PPOPolicyFn(self.model, self.norm)))
            self.history.append(m)
            if self.progress_fn is not None:
                self.progress_fn(steps, m)
        return self.wall() < self.max_seconds


def train_ppo(venv: ImitationVectorEnv, *, cfg: PPOConfig = PPOConfig(), policy_cfg: PolicyConfig = PolicyConfig(),
              seed: int = 0, max_env_steps: int | None = None, eval_fn: Callable | None = None,
              progress_fn: Callable[[int, dict], None] | None = None, resume: str | os.PathLike | None = None,
              checkpoint: str | os.PathLike | None = None) -> dict:
    """Train PPO; returns {"model", "norm", "history", "env_steps", "wall_seconds", "policy_fn"}.

    ``resume``: a checkpoint written by a previous call (``checkpoint``: policy, optimiser,
    normalisation statistics, counters and history; :func:`save_ppo_checkpoint`) to continue from."""
    total = cfg.max_env_steps if max_env_steps is None else int(max_env_steps)
    env = SB3VecEnv(venv)
    env.seed(seed)
    act = {"elu": torch.nn.ELU, "tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[policy_cfg.activation]
    history: list[dict] = []
    steps0, wall0 = 0, 0.0
    norm = VecNormalize(env, norm_obs=True, norm_reward=True, clip_obs=policy_cfg.obs_clip, gamma=cfg.gamma)
    n_steps = cfg.n_steps
    batch = min(cfg.batch_size, n_steps * venv.num_envs)
    model = PPO("MlpPolicy", norm, learning_rate=cfg.lr, n_steps=n_steps, batch_size=batch,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                ent_coef=cfg.ent_coef, max_grad_norm=cfg.max_grad_norm, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": {"pi": list(policy_cfg.hidden), "vf": list(policy_cfg.hidden)},
                               "activation_fn": act, "log_std_init": policy_cfg.log_std_init})
    if resume is not None:
        history, steps0, wall0 = _restore_ppo(model, norm, Path(resume))
    # SB3's default logger makes an empty /tmp/SB3-<time> folder at every learn(); ours records
    # its own history
    model.set_logger(Logger(folder=None, output_formats=[]))
    cb = _Callback(norm=norm, eval_fn=eval_fn, eval_every=cfg.eval_every_steps, progress_fn=progress_fn,
                   max_seconds=cfg.max_minutes * 60.0, wall0=wall0, steps0=steps0, history=history,
                   W=venv.num_envs)
    remaining = max(total - steps0, 0)
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=resume is None)
    env_steps = int(model.num_timesteps)
    out = {"model": model, "norm": norm, "history": history, "env_steps": env_steps, "wall_seconds": cb.wall(),
           "policy_fn": PPOPolicyFn(model, norm)}
    if checkpoint is not None:
        save_ppo_checkpoint(out, checkpoint)
    return out


def _rms(r) -> dict:
    return {"mean": torch.as_tensor(np.asarray(r.mean, dtype=np.float64)),
            "var": torch.as_tensor(np.asarray(r.var, dtype=np.float64)), "count": float(r.count)}


def _set_rms(r, d: dict) -> None:
    r.mean = d["mean"].numpy().astype(np.float64).reshape(np.shape(r.mean))
    r.var = d["var"].numpy().astype(np.float64).reshape(np.shape(r.var))
    r.count = float(d["count"])


def save_ppo_checkpoint(out: dict, path: str | os.PathLike) -> None:
    """One file, written atomically, of tensors and plain data only (``torch.load(...,
    weights_only=True)`` reads it; no pickled code, unlike SB3's zip and VecNormalize's pickle):
    the policy's and its optimiser's state, the observation and return statistics, the counters
    and the history."""
    path = Path(path)
    model, norm = out["model"], out["norm"]
    state = {"format": "diffwalk-ppo-1", "policy": model.policy.state_dict(),
             "optimizer": model.policy.optimizer.state_dict(), "num_timesteps": int(model.num_timesteps),
             "obs_rms": _rms(norm.obs_rms), "ret_rms": _rms(norm.ret_rms),
             "history": out["history"], "env_steps": int(out["env_steps"]), "wall_seconds": float(out["wall_seconds"])}
    from ..rundir import atomic_torch_save

    atomic_torch_save(state, path)


def _restore_ppo(model: PPO, norm: VecNormalize, path: Path) -> tuple[list[dict], int, float]:
    from ..errors import UsageError
    from ..rundir import error_line, load_weights

    st = load_weights(path, "cannot resume PPO from it")
    try:
        if not (isinstance(st, dict) and st.get("format") == "diffwalk-ppo-1"):
            raise ValueError("not a diffwalk PPO checkpoint")
        model.policy.load_state_dict(st["policy"])
        model.policy.optimizer.load_state_dict(st["optimizer"])
        _set_rms(norm.obs_rms, st["obs_rms"])
        _set_rms(norm.ret_rms, st["ret_rms"])
    except Exception as e:  # noqa: BLE001 - a foreign file is bad input
        raise UsageError(f"{path}: cannot resume PPO from it ({error_line(e)})") from None
    model.num_timesteps = int(st["num_timesteps"])
    return list(st["history"]), int(st["env_steps"]), float(st["wall_seconds"])


def ppo_state_dict(model: PPO, norm: VecNormalize) -> dict:
    """the PPO policy's weights and observation statistics as plain tensors (weights_only)"""
    sd = {f"policy.{k}": v.detach().clone() for k, v in model.policy.state_dict().items()}
    sd["obs_mean"] = torch.as_tensor(np.asarray(norm.obs_rms.mean, dtype=np.float64))
    sd["obs_var"] = torch.as_tensor(np.asarray(norm.obs_rms.var, dtype=np.float64))
    sd["obs_clip"] = torch.tensor(float(norm.clip_obs))
    return sd


def steps_to_reach(history: list[dict], threshold: float, key: str = "val/pose_error_m") -> int | None:
    """the env steps of the first evaluation at or below ``threshold`` (None: never)"""
    for m in history:
        v = m.get(key)
        if v is not None and math.isfinite(v) and v <= threshold:
            return int(m["time/env_steps"])
    return None


class _PPOStatePolicy:
    """A PPO policy from ``ppo_state_dict`` without stable-baselines3: the observation
    statistics, the policy MLP and the action head; the Gaussian's mean, clipped to [-1, 1]."""

    def __init__(self, sd: dict, policy_cfg: PolicyConfig, obs_size: int, action_size: int):
        act = {"elu": torch.nn.ELU, "tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[policy_cfg.activation]
        layers, last = [], obs_size
        for h in policy_cfg.hidden:
            layers += [torch.nn.Linear(last, h), act()]
            last = h
        self.pi = torch.nn.Sequential(*layers)
        self.head = torch.nn.Linear(last, action_size)
        own = {f"mlp_extractor.policy_net.{k}": v for k, v in self.pi.state_dict().items()}
        own.update({f"action_net.{k}": v for k, v in self.head.state_dict().items()})
        for k in own:
            if f"policy.{k}" not in sd or tuple(sd[f"policy.{k}"].shape) != tuple(own[k].shape):
                raise ValueError(f"not a PPO policy of this configuration (missing or different {k})")
        self.pi.load_state_dict({k.split("policy_net.", 1)[1]: sd[f"policy.{k}"] for k in own
                                 if k.startswith("mlp_extractor")})
        self.head.load_state_dict({k.split("action_net.", 1)[1]: sd[f"policy.{k}"] for k in own
                                   if k.startswith("action_net")})
        self.mean = sd["obs_mean"].to(torch.float32)
        self.var = sd["obs_var"].to(torch.float32)
        self.clip = float(sd["obs_clip"])
        self.eps = 1e-8  # VecNormalize's

    @property
    def obs_std(self) -> torch.Tensor:
        return torch.sqrt(self.var + self.eps)

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        x = ((obs.to(torch.float32) - self.mean) / self.obs_std).clamp(-self.clip, self.clip)
        return self.head(self.pi(x)).clamp(-1.0, 1.0)


def ppo_policy_from_state_dict(sd: dict, policy_cfg: PolicyConfig, obs_size: int, action_size: int):
    """the deterministic PPO policy of a ``ppo_policy.pt``"""
    from ..errors import UsageError

    try:
        return _PPOStatePolicy(sd, policy_cfg, obs_size, action_size)
    except (KeyError, ValueError, RuntimeError) as e:
        raise UsageError(f"ppo_policy.pt: {e}") from None
