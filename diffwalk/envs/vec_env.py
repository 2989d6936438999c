"""Gymnasium environments over the batched simulator (the PPO baseline's interface).

:class:`ImitationVectorEnv` is a ``gymnasium.vector.VectorEnv`` whose ``num_envs`` sub-
environments are the worlds of one :class:`~diffwalk.envs.imitation.ImitationEnv`, stepped
together on the non-differentiable path (``Simulator.simulate``, split over the simulator's
threads). Observations, actions, rewards and terminations are exactly the gradient method's:

- observation: :mod:`diffwalk.learn.observations` (float32, unbounded);
- action: ``Box(-1, 1, (action_size,))``, mapped like the gradient policy's output (the
  PD-target residual around the reference pose, or SPEC's absolute mapping);
- reward: DeepMimic's imitation reward in [0, 1] per decision, -1 at early termination;
- terminated: SPEC's early termination and the demonstration-replay thresholds; truncated:
  ``episode_seconds`` reached.

Autoreset is ``SAME_STEP``: a finished world is reset (reference state initialisation) within
the step that ended it; the observation returned is the new episode's first, and the last one
of the old episode is in ``infos["final_obs"]`` (masked by ``infos["_final_obs"]``).
``infos["pose_error_m"]`` holds every world's pose error after the step, ``infos["nonfinite"]``
whether its state became non-finite (NaN or inf: such a world terminates and is reset like any
other; its final observation is zeros, its pose error NaN, its reward -1).

:class:`ImitationGymEnv` is the same with one world, a plain ``gymnasium.Env`` (it passes
``gymnasium.utils.env_checker.check_env``).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .imitation import ImitationEnv


def _spaces(env: ImitationEnv):
    obs = spaces.Box(-np.inf, np.inf, (env.observation_size,), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, (env.action_size,), dtype=np.float32)
    return obs, act


class ImitationVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` = the worlds of ``env`` (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, env: ImitationEnv):
        self.env = env
        self.num_envs = env.worlds
        self.single_observation_space, self.single_action_space = _spaces(env)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self.closed = False

    def _obs(self) -> np.ndarray:
        with torch.no_grad():
            return self.env.observe().detach().to(torch.float32).numpy().copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.generator.manual_seed(int(seed))
            self.action_space.seed(int(seed))
        self.env.reset(torch.ones(self.num_envs, dtype=torch.bool))
        return self._obs(), {}

    def step(self, actions):
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        with torch.no_grad():
            r = self.env.step(a)
            done = r.terminated | r.truncated
            obs = self._obs()
            nonfinite = r.causes["nonfinite"].numpy().copy()
            infos: dict = {"pose_error_m": r.pose_error.numpy().astype(np.float64), "nonfinite": nonfinite}
            if bool(done.any()):
                final = np.zeros_like(obs)
                mask = done.numpy()
                final[mask] = obs[mask]
                final[nonfinite] = 0.0  # never a NaN observation into the learner's buffers
                self.env.reset(done)
                obs = self._obs()
                infos["final_obs"] = final
                infos["_final_obs"] = mask
        return (obs, r.reward.numpy().astype(np.float64), r.terminated.numpy().copy(), r.truncated.numpy().copy(),
                infos)

    def close_extras(self, **kwargs):
        self.env.close()


class ImitationGymEnv(gym.Env):
    """One world as a ``gymnasium.Env``."""

    metadata = {"render_modes": []}

    def __init__(self, env: ImitationEnv):
        if env.worlds != 1:
            raise ValueError(f"ImitationGymEnv wraps one world, got {env.worlds}")
        self.env = env
        self.observation_space, self.action_space = _spaces(env)

    def _obs(self) -> np.ndarray:
        with torch.no_grad():
            return self.env.observe()[0].detach().to(torch.float32).numpy().copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.generator.manual_seed(int(seed))
        self.env.reset(torch.ones(1, dtype=torch.bool))
        return self._obs(), {}

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(1, -1)
        with torch.no_grad():
            r = self.env.step(a)
        info = {"pose_error_m": float(r.pose_error[0])}
        return self._obs(), float(r.reward[0]), bool(r.terminated[0]), bool(r.truncated[0]), info

    def close(self):
        self.env.close()
