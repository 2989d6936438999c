"""Perturbations of the worlds: pushes on the pelvis and domain randomisation of the model.

``push_generalized_force`` turns a world-frame force on the root body's centre of mass into
the generalized force of the free joint. ``Randomizer`` draws, per world and from the env's
seeded generator, the pushes of a training run (Poisson in time, uniform in force up to a
limit per kg, random horizontal direction, held for ``push_seconds``) and the per-world model
factors at every episode start (``Control.scale``: masses, ground stiffness and damping,
friction), and the start states of episodes moved off the reference, as ``RandomizeConfig``
says.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..rewards.quat import quat_rotate_inv


def push_generalized_force(art, q: torch.Tensor, force: torch.Tensor) -> torch.Tensor:
    """generalized force (W, nv) of a world-frame force (W, 3) [N] on the root body's centre of
    mass: the force on the root's translation, its moment about the root origin in the root's
    frame on its rotation (MuJoCo's free-joint convention)"""
    W = q.shape[0]
    tau = torch.zeros(W, art.dof_count, dtype=q.dtype)
    quat = q[:, 3:7] / q[:, 3:7].norm(dim=-1, keepdim=True)
    com = torch.tensor(np.array(art.body_com[0]), dtype=q.dtype).expand(W, 3)
    tau[:, 0:3] = force
    tau[:, 3:6] = torch.cross(com, quat_rotate_inv(quat, force), dim=-1)
    return tau


class Randomizer:
    """Pushes and model factors of W training worlds (see the module docstring)."""

    def __init__(self, cfg, art, worlds: int, decision_seconds: float, generator: torch.Generator,
                 dtype=torch.float32):
        self.cfg = cfg
        self.art = art
        self.W = worlds
        self.dt = decision_seconds
        self.gen = generator
        self.dtype = dtype
        self.force = torch.zeros(worlds, 3, dtype=dtype)
        """the push acting on each world [N] (0: none)"""
        self.left = torch.zeros(worlds, dtype=torch.long)
        """decisions the push still lasts"""
        self.scale = torch.ones(worlds, 4, dtype=dtype)
        self.pushes = 0
        """pushes started so far"""

    def _u(self, n: int) -> torch.Tensor:
        return torch.rand(n, generator=self.gen, dtype=torch.float64)

    def reset(self, mask: torch.Tensor) -> None:
        """new episodes in the masked worlds: no push, new model factors"""
        self.force[mask] = 0.0
        self.left[mask] = 0
        if not self.cfg.scales:
            return
        n = int(mask.sum())
        if n == 0:
            return
        cols = []
        for key, log in (("mass", False), ("contact_stiffness", True), ("contact_damping", True), ("friction", False)):
            lo, hi = getattr(self.cfg, key)
            u = self._u(n)
            cols.append(torch.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))) if log else lo + u * (hi - lo))
        self.scale[mask] = torch.stack(cols, 1).to(self.dtype)

    def perturb_start(self, mask: torch.Tensor, q: torch.Tensor, qd: torch.Tensor):
        """the masked worlds' start states moved off the reference: the root shifted horizontally
        (uniform in a disc of ``start_offset_m``), its velocity with Gaussian noise"""
        n = int(mask.sum())
        if n == 0:
            return q, qd
        q, qd = q.clone(), qd.clone()
        r = self.cfg.start_offset_m * torch.sqrt(self._u(n))
        a = self._u(n) * 2 * math.pi
        shift = torch.stack([r * torch.cos(a), r * torch.sin(a)], 1).to(q.dtype)
        q[mask, 0:2] = q[mask, 0:2] + shift
        if self.cfg.start_velocity_m_s > 0:
            noise = torch.randn((n, 3), generator=self.gen, dtype=torch.float64) * self.cfg.start_velocity_m_s
            noise[:, 2] *= 0.3  # mostly horizontal
            qd[mask, 0:3] = qd[mask, 0:3] + noise.to(qd.dtype)
        return q, qd

    def tau(self, q: torch.Tensor) -> torch.Tensor | None:
        """the push forces of this decision as generalized forces (W, nv), or None"""
        if not self.cfg.pushes:
            return None
        start = (self.left == 0) & (self._u(self.W) < self.cfg.push_rate * self.dt)
        n = int(start.sum())
        if n:
            mag = self._u(n) * self.cfg.push_max_n_per_kg * float(self.art.total_mass)
            ang = self._u(n) * 2 * math.pi
            f = torch.stack([mag * torch.cos(ang), mag * torch.sin(ang), torch.zeros(n, dtype=mag.dtype)], 1)
            self.force[start] = f.to(self.dtype)
            self.left[start] = max(1, int(round(self.cfg.push_seconds / self.dt)))
            self.pushes += n
        active = self.left > 0
        if not bool(active.any()):
            return None
        force = torch.where(active[:, None], self.force, torch.zeros_like(self.force))
        self.left = (self.left - 1).clamp(min=0)
        return push_generalized_force(self.art, q.detach().to(self.dtype), force)

    def state_dict(self) -> dict:
        return {"force": self.force.clone(), "left": self.left.clone(), "scale": self.scale.clone(),
                "pushes": self.pushes}

    def load_state_dict(self, d: dict) -> None:
        self.force, self.left, self.scale = d["force"].clone(), d["left"].clone(), d["scale"].clone()
        self.pushes = int(d["pushes"])
