"""The torch bridge: a control step of the Warp simulator as a torch autograd Function, so a
torch policy trains through rollouts; and batched forward kinematics in torch for rewards and
observations.

``TorchSim(model, substeps, dt).step(q, qd, target, strength)`` returns the state after one
control step (``substeps`` substeps of ``dt / substeps``). Its backward replays the Warp tape
recorded in the forward pass; the States and Scratch sets of a step come from a pool and go
back to it after the backward pass, so their recorded launches are replayed (see
``Simulator.step``). Tensors live on the CPU (or the model's CUDA device), with the
model's dtype; batch dimension = worlds.
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from .model import Control, Model, Scratch, Simulator, State, Tape


class _StepBuffers:
    """States, control and scratch of one control step (with gradients: one State and Scratch
    per substep), reused after the step's backward pass."""

    def __init__(self, model: Model, W: int, substeps: int, rg: bool):
        self.states = [model.state(W, requires_grad=rg) for _ in range(substeps + 1 if rg else 2)]
        self.control = model.control(W, requires_grad=rg)
        self.scratch = [Scratch(model, W, True) for _ in range(substeps)] if rg else []


class _ControlStep(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q, qd, target, strength, tau, sim: "TorchSim"):
        W = q.shape[0]
        rg = any(ctx.needs_input_grad[:5])
        bufs = sim._take(W, rg)
        states, control = bufs.states, bufs.control
        wp.copy(states[0].q, wp.from_torch(q.detach().contiguous()))
        wp.copy(states[0].qd, wp.from_torch(qd.detach().contiguous()))
        wp.copy(control.target, wp.from_torch(target.detach().contiguous()))
        wp.copy(control.strength, wp.from_torch(strength.detach().contiguous()))
        wp.copy(control.tau, wp.from_torch(tau.detach().contiguous()))
        h = sim.dt / sim.substeps
        if rg:
            tape = Tape()
            with tape:
                for s in range(sim.substeps):
                    sim.sim.step(states[s], states[s + 1], control, h, bufs.scratch[s])
            ctx.tape = tape
            ctx.bufs = bufs
            ctx.sim = sim
        else:
            sim.sim.simulate(states[0], states[-1], control, h, sim.substeps)
        out = wp.to_torch(states[-1].q).clone(), wp.to_torch(states[-1].qd).clone()
        if not rg:
            sim._give_back(bufs)
        return out

    @staticmethod
    def backward(ctx, gq, gqd):
        bufs = ctx.bufs
        s0, s1, c = bufs.states[0], bufs.states[-1], bufs.control
        ctx.tape.backward(grads={s1.q: wp.from_torch(gq.contiguous()), s1.qd: wp.from_torch(gqd.contiguous())})
        out = (wp.to_torch(s0.q.grad).clone(), wp.to_torch(s0.qd.grad).clone(), wp.to_torch(c.target.grad).clone(),
               wp.to_torch(c.strength.grad).clone(), wp.to_torch(c.tau.grad).clone(), None)
        ctx.tape.reset()  # zeroes every gradient of the buffers: they can be reused
        ctx.sim._give_back(bufs)
        del ctx.tape, ctx.bufs
        return out


class TorchSim:
    """Control steps of a Model as differentiable torch operations."""

    def __init__(self, model: Model, substeps: int = 8, dt: float = 1.0 / 75.0):
        self.model = model
        self.sim = Simulator(model)
        self.substeps = substeps
        self.dt = dt
        self.torch_dtype = torch.float64 if model.dtype_name == "float64" else torch.float32
        self._pool: dict[tuple[int, bool], list[_StepBuffers]] = {}

    def _take(self, W: int, rg: bool) -> _StepBuffers:
        free = self._pool.get((W, rg))
        return free.pop() if free else _StepBuffers(self.model, W, self.substeps, rg)

    def _give_back(self, bufs: _StepBuffers) -> None:
        self._pool.setdefault((bufs.control.world_count, bool(bufs.scratch)), []).append(bufs)

    def step(self, q: torch.Tensor, qd: torch.Tensor, target: torch.Tensor, strength: torch.Tensor,
             tau: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """q (W, nq), qd (W, nv), target (W, nv) [rad], strength (W, nj) in [0, 1], tau (W, nv)"""
        if tau is None:
            tau = torch.zeros_like(qd)
        return _ControlStep.apply(q, qd, target, strength, tau, self)

    def actions_to_control(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SPEC's action mapping: per driven axis a in [-1, 1] -> target in [low, high]; per driven
        joint s in [-1, 1] -> strength (s + 1) / 2. actions: (W, action_size), driven axes first
        (in dof order), then one strength per driven joint."""
        art = self.model.articulation
        driven = np.nonzero(art.dof_joint >= 0)[0]
        na = len(driven)
        lo = torch.tensor(art.dof_lower[driven], dtype=actions.dtype)
        hi = torch.tensor(art.dof_upper[driven], dtype=actions.dtype)
        a = actions[:, :na].clamp(-1, 1)
        tg = torch.zeros(actions.shape[0], art.dof_count, dtype=actions.dtype)
        tg = tg.index_copy(1, torch.as_tensor(driven), lo + (a + 1) * 0.5 * (hi - lo))
        strength = (actions[:, na:].clamp(-1, 1) + 1) * 0.5
        return tg, strength


# ------------------------------------------------------------------------------------------
# forward kinematics in torch (differentiable by torch autograd)


def _quat_mul(a, b):
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack([aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw,
                        aw * bw - ax * bx - ay * by - az * bz], -1)


def quat_rotate(q, v):
    """rotate v by unit quaternion q (x, y, z, w); broadcasting over leading dims"""
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * torch.cross(u, v.expand_as(u) if v.shape != u.shape else v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


class TorchKinematics:
    """World body frames and velocities of an Articulation for batched (q, qd) in torch."""

    def __init__(self, art, dtype=torch.float32):
        self.art = art
        self.dtype = dtype
        t = lambda x: torch.tensor(np.array(x), dtype=dtype)  # noqa: E731
        self.body_pos = t(art.body_pos)
        self.body_quat = t(art.body_quat)
        self.body_com = t(art.body_com)
        self.dof_axis = t(art.dof_axis)
        self.dof_anchor = t(art.dof_anchor)

    def __call__(self, q: torch.Tensor, qd: torch.Tensor | None = None) -> dict:
        """body_pos (W, nb, 3) frame origins, body_quat (W, nb, 4), com_pos (W, nb, 3); with qd
        also com_vel (W, nb, 3) [m/s] and body_angvel (W, nb, 3) [rad/s], world frame."""
        art = self.art
        W = q.shape[0]
        pos = [q[:, 0:3]]
        rot = [q[:, 3:7] / q[:, 3:7].norm(dim=-1, keepdim=True)]
        angvel, linvel = None, None
        if qd is not None:
            angvel = [quat_rotate(rot[0], qd[:, 3:6])]
            linvel = [qd[:, 0:3]]  # velocity of the body origin
        for b in range(1, art.body_count):
            p = int(art.body_parent[b])
            r = _quat_mul(rot[p], self.body_quat[b].expand(W, 4))
            x = pos[p] + quat_rotate(rot[p], self.body_pos[b].expand(W, 3))
            if qd is not None:
                w = angvel[p]
                v = linvel[p] + torch.cross(w, x - pos[p], dim=-1)
            s, c = int(art.body_dof_start[b]), int(art.body_dof_count[b])
            for d in range(s, s + c):
                ax = quat_rotate(r, self.dof_axis[d].expand(W, 3))
                anc = x + quat_rotate(r, self.dof_anchor[d].expand(W, 3))
                half = 0.5 * q[:, d + 1:d + 2]
                rq = torch.cat([self.dof_axis[d].expand(W, 3) * torch.sin(half), torch.cos(half)], -1)
                r = _quat_mul(r, rq)
                x_new = anc - quat_rotate(r, self.dof_anchor[d].expand(W, 3))
                if qd is not None:
                    # the anchor is fixed in the frames before and after the hinge
                    v_anc = v + torch.cross(w, anc - x, dim=-1)
                    w = w + ax * qd[:, d:d + 1]
                    v = v_anc + torch.cross(w, x_new - anc, dim=-1)
                x = x_new
            pos.append(x)
            rot.append(r)
            if qd is not None:
                angvel.append(w)
                linvel.append(v)
        out = {"body_pos": torch.stack(pos, 1), "body_quat": torch.stack(rot, 1)}
        out["com_pos"] = out["body_pos"] + quat_rotate(out["body_quat"], self.body_com.expand(W, -1, 3))
        if qd is not None:
            wv = torch.stack(angvel, 1)
            vo = torch.stack(linvel, 1)
            out["body_angvel"] = wv
            out["com_vel"] = vo + torch.cross(wv, out["com_pos"] - out["body_pos"], dim=-1)
        return out


__all__ = ["TorchSim", "TorchKinematics", "quat_rotate", "State", "Control"]
