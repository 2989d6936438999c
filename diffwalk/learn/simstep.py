"""One policy decision of the simulator as a torch autograd Function, split over threads.

A *decision* holds one control (drive targets and strengths) for ``frame_skip`` physics steps
of ``substeps`` substeps each (SPEC: physics at 75 Hz, a decision every 5 physics steps; 8
substeps: 40 substeps of 1/600 s per decision).

Why not :class:`diffwalk.sim.torch_bridge.TorchSim` directly: it runs everything on one
thread. Here the worlds are split into ``threads`` chunks; each chunk's substeps are launched
from its own Python thread (Warp releases the GIL inside a CPU launch, so two chunks run on
two cores), forward and backward: every substep's launches are recorded once per buffer set
(``Simulator.record``: the taped step without Warp's process-global tape) and replayed. States
and scratch buffers come from a pool and are reused after their backward pass (their
gradients are zeroed there). The arithmetic is the simulator's own ``Simulator.step`` /
``Simulator.simulate``.

``DecisionSim.step(q, qd, target, strength)`` is differentiable w.r.t. all four inputs when
any of them requires grad; otherwise it takes the fast non-differentiable path
(``Simulator.simulate``, one launch per decision and chunk).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
import warp as wp

from ..sim.model import Model, Scratch, Simulator


def _terrain_index(terrain):
    """a world's terrain indices as a contiguous int32 tensor (None stays None)"""
    return None if terrain is None else torch.as_tensor(terrain).detach().to(torch.int32).contiguous()


def _copy_terrain(control, terrain, lo: int, hi: int) -> None:
    """worlds lo..hi's terrain indices into a Control (zeros without)"""
    if terrain is None:
        control.terrain.zero_()
    else:
        wp.copy(control.terrain, wp.from_torch(terrain[lo:hi].contiguous()))


class _Buffers:
    """States, scratch and control for one chunk's taped decision."""

    def __init__(self, model: Model, W: int, n_sub: int):
        self.states = [model.state(W, requires_grad=True) for _ in range(n_sub + 1)]
        self.scratch = [Scratch(model, W, True) for _ in range(n_sub)]
        self.control = model.control(W, requires_grad=True)
        self.recs: list | None = None
        """the substeps' recorded launches (``Simulator.record``), made on first use"""
        grads = [a.grad for s in self.states for a in (s.q, s.qd)]
        grads += [a.grad for a in (self.control.target, self.control.strength, self.control.tau)]
        grads += [sc.buffer.grad for sc in self.scratch]  # each scratch set's gradients are one array
        self.grads = [g for g in grads if g is not None]

    def zero_grads(self):
        """zero every gradient of these buffers (whatever the tape's bookkeeping)"""
        for g in self.grads:
            g.zero_()


class _Lease:
    """The buffers of one forward call; returns them to the pool when released or collected."""

    def __init__(self, pool: "DecisionSim", bufs: list[_Buffers]):
        self.pool = pool
        self.bufs = bufs

    def release(self):
        if self.bufs is not None:
            self.pool._give_back(self.bufs)
            self.bufs = None

    def __del__(self):  # a graph dropped without backward: its forward left no gradients behind
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


class _DecisionFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q, qd, target, strength, dsim: "DecisionSim", tau, scale, terrain):
        lease = dsim._forward_taped(q, qd, target, strength, tau, scale, terrain)
        ctx.lease = lease
        ctx.dsim = dsim
        return dsim._gather(lease.bufs)

    @staticmethod
    def backward(ctx, gq, gqd):
        dsim, lease = ctx.dsim, ctx.lease
        out = dsim._backward(lease.bufs, gq, gqd)
        lease.release()
        ctx.lease = None
        return out + (None, None, None, None)


class DecisionSim:
    """Decisions of ``frame_skip`` physics steps of ``substeps`` substeps over ``threads`` chunks."""

    def __init__(self, model: Model, *, substeps: int = 8, frame_skip: int = 5, physics_hz: float = 75.0,
                 threads: int = 2):
        self.model = model
        self.substeps = int(substeps)
        self.frame_skip = int(frame_skip)
        self.physics_hz = float(physics_hz)
        self.h = 1.0 / self.physics_hz / self.substeps
        self.n_sub = self.substeps * self.frame_skip
        self.threads = max(1, int(threads))
        self.sims = [Simulator(model) for _ in range(self.threads)]
        self._pool: dict[int, list[_Buffers]] = {}
        self._lock = threading.Lock()
        self._exec = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self.torch_dtype = torch.float64 if model.dtype_name == "float64" else torch.float32
        self._nograd: dict[int, tuple] = {}
        self._warm = False

    # ------------------------------------------------------------------------------------
    def close(self):
        if self._exec is not None:
            self._exec.shutdown(wait=True)
            self._exec = None

    def _chunks(self, W: int) -> list[tuple[int, int]]:
        n = min(self.threads, W)
        edges = np.linspace(0, W, n + 1).round().astype(int)
        return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]

    def _map(self, fn, items):
        if self._exec is None or len(items) == 1:
            return [fn(*it) for it in items]
        return list(self._exec.map(lambda it: fn(*it), items))

    def _warmup(self):
        if not self._warm:
            # compile and load the kernels on the main thread before threads launch them
            m = self.model
            a, b, c = m.state(1), m.state(1), m.control(1)
            self.sims[0].simulate(a, b, c, self.h, 1)
            s = [m.state(1, requires_grad=True) for _ in range(2)]
            c = m.control(1, requires_grad=True)
            tape = wp.Tape()
            with tape:
                self.sims[0].step(s[0], s[1], c, self.h, Scratch(m, 1, True))
            tape.backward(grads={s[1].q: wp.zeros_like(s[1].q), s[1].qd: wp.zeros_like(s[1].qd)})
            self._warm = True

    def _take(self, W: int) -> _Buffers:
        with self._lock:
            free = self._pool.setdefault(W, [])
            if free:
                return free.pop()
        return _Buffers(self.model, W, self.n_sub)

    def _give_back(self, bufs: list[_Buffers]):
        with self._lock:
            for b in bufs:
                self._pool.setdefault(b.states[0].world_count, []).append(b)

    # ------------------------------------------------------------------------------------
    def step(self, q: torch.Tensor, qd: torch.Tensor, target: torch.Tensor, strength: torch.Tensor,
             tau: torch.Tensor | None = None, scale: torch.Tensor | None = None,
             terrain: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """q (W, nq), qd (W, nv), target (W, nv) [rad], strength (W, nj) in [0, 1] -> state after
        the decision (q, qd). ``tau`` (W, nv): external generalized force held over the decision
        (a push; not differentiated); ``scale`` (W, 4): per-world factors (``Control.scale``);
        ``terrain`` (W,) int: each world's terrain of the model (``Control.terrain``; None: 0)."""
        self._warmup()
        args = [x.to(self.torch_dtype).contiguous() for x in (q, qd, target, strength)]
        extra = [None if x is None else x.detach().to(self.torch_dtype).contiguous() for x in (tau, scale)]
        terrain = _terrain_index(terrain)
        if torch.is_grad_enabled() and any(x.requires_grad for x in args):
            return _DecisionFn.apply(*args, self, *extra, terrain)
        return self.step_nograd(*[x.detach() for x in args], tau=extra[0], scale=extra[1], terrain=terrain)

    def step_nograd(self, q, qd, target, strength, physics_steps: int | None = None, *,
                    tau: torch.Tensor | None = None, scale: torch.Tensor | None = None, effort: bool = False,
                    terrain: torch.Tensor | None = None):
        """the non-differentiable path: ``physics_steps`` (default frame_skip) physics steps;
        ``effort``: accumulate the drives' effort (``reset_effort``, ``effort``)"""
        self._warmup()
        W = q.shape[0]
        n = self.frame_skip if physics_steps is None else int(physics_steps)
        sets = self._sets(W)
        q = q.to(self.torch_dtype).contiguous()
        qd = qd.to(self.torch_dtype).contiguous()
        target = target.to(self.torch_dtype).contiguous()
        strength = strength.to(self.torch_dtype).contiguous()
        tau = None if tau is None else tau.to(self.torch_dtype).contiguous()
        scale = None if scale is None else scale.to(self.torch_dtype).contiguous()
        terrain = _terrain_index(terrain)

        def run(i, s):
            a, b, c, lo, hi, eff = s
            wp.copy(a.q, wp.from_torch(q[lo:hi]))
            wp.copy(a.qd, wp.from_torch(qd[lo:hi]))
            wp.copy(c.target, wp.from_torch(target[lo:hi]))
            wp.copy(c.strength, wp.from_torch(strength[lo:hi]))
            if tau is None:
                c.tau.zero_()
            else:
                wp.copy(c.tau, wp.from_torch(tau[lo:hi]))
            if scale is None:
                c.scale.fill_(1.0)
            else:
                wp.copy(c.scale, wp.from_torch(scale[lo:hi]))
            _copy_terrain(c, terrain, lo, hi)
            self.sims[i].simulate(a, b, c, self.h, self.substeps * n, effort=eff if effort else None)
            return wp.to_torch(b.q).clone(), wp.to_torch(b.qd).clone()

        outs = self._map(run, list(enumerate(sets)))
        return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])

    def _sets(self, W: int) -> list:
        if W not in self._nograd:
            m = self.model
            self._nograd[W] = [(m.state(hi - lo, requires_grad=False), m.state(hi - lo, requires_grad=False),
                                m.control(hi - lo, requires_grad=False), lo, hi, m.effort(hi - lo))
                               for lo, hi in self._chunks(W)]
        return self._nograd[W]

    def reset_effort(self, W: int) -> None:
        """zero the effort accumulated by ``step_nograd(..., effort=True)`` for batches of W worlds"""
        for s in self._sets(W):
            s[5].zero_()

    def effort(self, W: int):
        """the effort accumulated for batches of W worlds since ``reset_effort`` (``sim.Effort``)"""
        from ..sim.model import Effort

        return Effort.from_array(self.model, np.concatenate([s[5].numpy() for s in self._sets(W)]))

    # ------------------------------------------------------------------------------------
    def _forward_taped(self, q, qd, target, strength, tau=None, scale=None, terrain=None) -> _Lease:
        W = q.shape[0]
        chunks = self._chunks(W)
        bufs = [self._take(hi - lo) for lo, hi in chunks]
        for b, (lo, hi) in zip(bufs, chunks):
            wp.copy(b.states[0].q, wp.from_torch(q[lo:hi]))
            wp.copy(b.states[0].qd, wp.from_torch(qd[lo:hi]))
            wp.copy(b.control.target, wp.from_torch(target[lo:hi]))
            wp.copy(b.control.strength, wp.from_torch(strength[lo:hi]))
            if tau is None:
                b.control.tau.zero_()
            else:
                wp.copy(b.control.tau, wp.from_torch(tau[lo:hi].contiguous()))
            if scale is None:
                b.control.scale.fill_(1.0)
            else:
                wp.copy(b.control.scale, wp.from_torch(scale[lo:hi].contiguous()))
            _copy_terrain(b.control, terrain, lo, hi)

        # every substep's launches are recorded once per buffer set (Simulator.record, no global
        # tape), then each chunk's forward replays run on its own thread, as the backward ones do
        for i, b in enumerate(bufs):
            if b.recs is None:
                b.recs = [self.sims[i].record(b.states[k], b.states[k + 1], b.control, self.h, b.scratch[k])
                          for k in range(self.n_sub)]

        def run(i, b):
            for rec in b.recs:
                rec.forward()

        self._map(run, list(enumerate(bufs)))
        return _Lease(self, bufs)

    def _gather(self, bufs: list[_Buffers]):
        q = torch.cat([wp.to_torch(b.states[-1].q).clone() for b in bufs])
        qd = torch.cat([wp.to_torch(b.states[-1].qd).clone() for b in bufs])
        return q, qd

    def _backward(self, bufs: list[_Buffers], gq, gqd):
        gq = gq.to(self.torch_dtype).contiguous()
        gqd = gqd.to(self.torch_dtype).contiguous()
        offs = np.cumsum([0] + [b.states[0].world_count for b in bufs])

        def run(i, b):
            lo, hi = int(offs[i]), int(offs[i + 1])
            last = b.states[-1]
            wp.copy(last.q.grad, wp.from_torch(gq[lo:hi].contiguous()))
            wp.copy(last.qd.grad, wp.from_torch(gqd[lo:hi].contiguous()))
            for rec in reversed(b.recs):
                rec.backward()
            out = (wp.to_torch(b.states[0].q.grad).clone(), wp.to_torch(b.states[0].qd.grad).clone(),
                   wp.to_torch(b.control.target.grad).clone(), wp.to_torch(b.control.strength.grad).clone())
            b.zero_grads()
            return out

        outs = self._map(run, list(enumerate(bufs)))
        return tuple(torch.cat([o[k] for o in outs]) for k in range(4))
