"""Forward kinematics with velocities as one Warp kernel, a torch autograd op.

The same quantities and arithmetic as :class:`diffwalk.sim.torch_bridge.TorchKinematics` --
body frame origins and orientations,
centre-of-mass positions and velocities, angular velocities, world frame -- for batched
``(q, qd)``, but one thread per world walks the tree in a kernel, and the backward pass is
Warp's adjoint of that kernel. A policy's observations and losses need these at every
decision; in torch they are a few hundred small operations whose overhead dominates at tens
of worlds, here they are two launches.
"""



import functools

import numpy as np
import torch
import warp as wp


@functools.cache
def _kernel(dtype):
    vec3 = wp.types.vector(3, dtype)
    quat = wp.types.quaternion(dtype)

    @wp.kernel(module="unique")
    def fk(
        # Model:
        body_parent: wp.array(dtype=int),
        body_pos: wp.array(dtype=vec3),
        body_quat: wp.array(dtype=quat),
        body_com: wp.array(dtype=vec3),
        body_dof_start: wp.array(dtype=int),
        body_dof_count: wp.array(dtype=int),
        dof_axis: wp.array(dtype=vec3),
        dof_anchor: wp.array(dtype=vec3),
        # In:
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        # Out:
        pos_out: wp.array2d(dtype=vec3),
        rot_out: wp.array2d(dtype=quat),
        com_out: wp.array2d(dtype=vec3),
        lin_out: wp.array2d(dtype=vec3),
        ang_out: wp.array2d(dtype=vec3),
        comv_out: wp.array2d(dtype=vec3),
    ):
        w = wp.tid()
        nb = body_parent.shape[0]
        p0 = vec3(q_in[w, 0], q_in[w, 1], q_in[w, 2])
        r0 = wp.normalize(quat(q_in[w, 3], q_in[w, 4], q_in[w, 5], q_in[w, 6]))
        w0 = wp.quat_rotate(r0, vec3(qd_in[w, 3], qd_in[w, 4], qd_in[w, 5]))
        v0 = vec3(qd_in[w, 0], qd_in[w, 1], qd_in[w, 2])
        pos_out[w, 0] = p0
        rot_out[w, 0] = r0
        lin_out[w, 0] = v0
        ang_out[w, 0] = w0
        c0 = wp.quat_rotate(r0, body_com[0])
        com_out[w, 0] = p0 + c0
        comv_out[w, 0] = v0 + wp.cross(w0, c0)
        for b in range(1, nb):
            p = body_parent[b]
            pr = rot_out[w, p]
            pp = pos_out[w, p]
            rot = pr * body_quat[b]
            x = pp + wp.quat_rotate(pr, body_pos[b])
            om = ang_out[w, p]
            v = lin_out[w, p] + wp.cross(om, x - pp)
            d0 = body_dof_start[b]
            cnt = body_dof_count[b]
            for k in range(3):
                if k < cnt:
                    d = d0 + k
                    anc = x + wp.quat_rotate(rot, dof_anchor[d])
                    ax = wp.quat_rotate(rot, dof_axis[d])
                    rot_new = rot * wp.quat_from_axis_angle(dof_axis[d], q_in[w, d + 1])
                    x_new = anc - wp.quat_rotate(rot_new, dof_anchor[d])
                    v_anc = v + wp.cross(om, anc - x)
                    om = om + ax * qd_in[w, d]
                    v = v_anc + wp.cross(om, x_new - anc)
                    x = x_new
                    rot = rot_new
            pos_out[w, b] = x
            rot_out[w, b] = rot
            lin_out[w, b] = v
            ang_out[w, b] = om
            c = wp.quat_rotate(rot, body_com[b])
            com_out[w, b] = x + c
            comv_out[w, b] = v + wp.cross(om, c)

    return fk, vec3, quat


class _Model:
    def __init__(self, art, dtype, device):
        wdt = wp.float64 if dtype == torch.float64 else wp.float32
        self.kernel, self.vec3, self.quat = _kernel(wdt)
        nf = np.float64 if dtype == torch.float64 else np.float32
        self.wdt = wdt

        def arr(x, t):
            return wp.array(np.ascontiguousarray(x), dtype=t, device=device)

        self.args = [arr(art.body_parent, int), arr(np.asarray(art.body_pos, nf), self.vec3),
                     arr(np.asarray(art.body_quat, nf), self.quat), arr(np.asarray(art.body_com, nf), self.vec3),
                     arr(art.body_dof_start, int), arr(art.body_dof_count, int),
                     arr(np.asarray(art.dof_axis, nf), self.vec3), arr(np.asarray(art.dof_anchor, nf), self.vec3)]
        self.nb = art.body_count
        self.device = device


def _run(q, qd, m, grad: bool):
    W = q.shape[0]
    dev = m.device
    qa = wp.from_torch(q.detach().contiguous(), dtype=m.wdt, requires_grad=grad)
    qda = wp.from_torch(qd.detach().contiguous(), dtype=m.wdt, requires_grad=grad)
    outs = [wp.zeros((W, m.nb), dtype=t, device=dev, requires_grad=grad)
            for t in (m.vec3, m.quat, m.vec3, m.vec3, m.vec3, m.vec3)]
    tape = wp.Tape() if grad else None
    if grad:
        with tape:
            wp.launch(m.kernel, dim=W, inputs=m.args + [qa, qda], outputs=outs, device=dev)
    else:
        wp.launch(m.kernel, dim=W, inputs=m.args + [qa, qda], outputs=outs, device=dev)
    return tape, (qa, qda, outs), tuple(wp.to_torch(o).clone() for o in outs)


class _FK(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q, qd, m):
        ctx.tape, ctx.arrays, res = _run(q, qd, m, True)
        return res

    @staticmethod
    def backward(ctx, *grads):
        qa, qda, outs = ctx.arrays
        gmap = {}
        for o, g in zip(outs, grads):
            if g is None:
                g = torch.zeros(wp.to_torch(o).shape, dtype=wp.to_torch(o).dtype)
            gmap[o] = wp.from_torch(g.contiguous().to(wp.to_torch(o).dtype), dtype=o.dtype)
        ctx.tape.backward(grads=gmap)
        gq = wp.to_torch(qa.grad).clone()
        gqd = wp.to_torch(qda.grad).clone()
        ctx.tape.reset()
        ctx.tape = None
        return gq, gqd, None


class WarpKinematics:
    """``(q, qd=None) -> {body_pos, body_quat, com_pos[, com_vel, body_angvel]}`` (world frame;
    shapes (W, nb, 3) and (W, nb, 4)), differentiable in q and qd, as TorchKinematics."""

    def __init__(self, art, dtype=torch.float32, device: str = "cpu"):
        self.art = art
        self.dtype = dtype
        self._m = _Model(art, dtype, wp.get_device(device))

    def __call__(self, q: torch.Tensor, qd=None) -> dict:
        q = q.to(self.dtype)
        vel = qd is not None
        qd = torch.zeros(q.shape[0], self.art.dof_count, dtype=self.dtype) if qd is None else qd.to(self.dtype)
        if torch.is_grad_enabled() and (q.requires_grad or qd.requires_grad):
            pos, rot, com, _lin, ang, comv = _FK.apply(q, qd, self._m)
        else:
            pos, rot, com, _lin, ang, comv = _run(q, qd, self._m, False)[2]
        out = {"body_pos": pos, "body_quat": rot, "com_pos": com}
        if vel:
            out["body_angvel"] = ang
            out["com_vel"] = comv
        return out
