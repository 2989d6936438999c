"""The policy: running observation normalisation and an MLP with a tanh output (actions in
[-1, 1]), on the CPU. Its ``state_dict`` holds only tensors (weights and the normaliser's
statistics), so ``torch.load(..., weights_only=True)`` restores it."""

from __future__ import annotations

import torch
from torch import nn

from .config import PolicyConfig

ACTIVATIONS = {"elu": nn.ELU, "tanh": nn.Tanh, "relu": nn.ReLU}


class RunningNorm(nn.Module):
    """Running mean and variance of observations (parallel Welford, float64); ``forward``
    standardises and clips. The statistics change only through ``update`` (no gradient)."""

    def __init__(self, size: int, clip: float = 10.0, eps: float = 1e-4):
        super().__init__()
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.clip = clip
        self.eps = eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().to(torch.float64).reshape(-1, self.mean.shape[0])
        x = x[torch.isfinite(x).all(1)]
        n = x.shape[0]
        if n == 0:
            return
        m = x.mean(0)
        v = x.var(0, unbiased=False)
        tot = self.count + n
        delta = m - self.mean
        self.mean += delta * n / tot
        self.var.copy_((self.var * self.count + v * n + delta * delta * self.count * n / tot) / tot)
        self.count.fill_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var.to(x.dtype) + self.eps)
        return ((x - mean) / std).clamp(-self.clip, self.clip)


class MLPPolicy(nn.Module):
    """obs (B, obs_size) -> action (B, action_size) in [-1, 1] (deterministic)."""

    def __init__(self, obs_size: int, action_size: int, cfg: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.obs_size = obs_size
        self.action_size = action_size
        self.norm = RunningNorm(obs_size, cfg.obs_clip)
        layers: list[nn.Module] = []
        last = obs_size
        for h in cfg.hidden:
            layers += [nn.Linear(last, h), ACTIVATIONS[cfg.activation]()]
            last = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(last, action_size)
        with torch.no_grad():
            self.head.weight.mul_(cfg.output_init_scale)
            self.head.bias.zero_()

    @property
    def obs_std(self) -> torch.Tensor:
        """the standard deviation of each observation (the running normaliser's)"""
        return torch.sqrt(self.norm.var + self.norm.eps)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.norm(obs.to(self.head.weight.dtype))
        return torch.tanh(self.head(self.body(x)))


class Critic(nn.Module):
    """Cost-to-go estimate C(obs) of the imitation loss (SHAC's critic, for losses instead of
    rewards). It reads the observations standardised by the policy's normaliser."""

    def __init__(self, obs_size: int, cfg: PolicyConfig = PolicyConfig()):
        super().__init__()
        layers: list[nn.Module] = []
        last = obs_size
        for h in cfg.hidden:
            layers += [nn.Linear(last, h), ACTIVATIONS[cfg.activation]()]
            last = h
        layers.append(nn.Linear(last, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, obs_normalised: torch.Tensor) -> torch.Tensor:
        return self.net(obs_normalised).squeeze(-1)


def load_policy(path, obs_size: int, action_size: int, cfg: PolicyConfig = PolicyConfig()) -> MLPPolicy:
    """A policy from a ``policy.pt`` state dict (loaded with ``weights_only=True``)."""
    p = MLPPolicy(obs_size, action_size, cfg)
    p.load_state_dict(torch.load(path, weights_only=True))
    p.eval()
    return p
