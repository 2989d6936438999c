"""Model, State, Control and the stepping of the simulator (Newton's split).

``Model`` is built once from an :class:`~diffwalk.character.Articulation` and never changes
(its parameter arrays may require gradients). ``State`` and ``Control`` are per step.
``Simulator.step(state_in, state_out, control, dt)`` never modifies its inputs.

Every batched array has shape ``(world_count, ...)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..character.articulation import Articulation, contact_points
from .kernels import make_kernels

DTYPES = {"float32": wp.float32, "float64": wp.float64}


@dataclass(frozen=True)
class SimOptions:
    """Physical and numerical options of the simulator (SI units)."""

    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    """[m/s^2]"""
    contact_stiffness: float = 1.0e5
    """normal penalty stiffness per contact point [N/m]"""
    contact_width: float = 2.0e-4
    """softplus width of the normal force [m]: the force is smooth over about this depth"""
    contact_damping_velocity: float = 0.1
    """Hunt-Crossley velocity scale [m/s]: f_n = f_spring * (1 - v_z / v_d), smoothly >= 0"""
    friction: float = 1.0
    """Coulomb coefficient"""
    friction_velocity: float = 5.0e-3
    """regularisation of friction [m/s]: f_t = -mu f_n v_t / sqrt(|v_t|^2 + eps^2)"""
    limit_stiffness: float = 1.0e5
    """joint limit spring [N m/rad]; 0 disables limits"""
    limit_damping: float = 100.0
    """joint limit damper [N m s/rad]"""
    limit_width: float = 2.0e-3
    """softplus width of the limit spring [rad]"""
    contact: bool = True
    """ground contact on or off"""

    @classmethod
    def from_dict(cls, d: dict) -> "SimOptions":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown simulator option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return cls(**d)


class Model:
    """The simulator's immutable description of a character (warp arrays on ``device``).

    Parameters that gradients may be taken with respect to (``requires_grad=True``):
    ``body_mass`` (inertias scale with it: the shape stays, the density changes),
    ``dof_stiffness`` and ``dof_drive_damping`` (drive gains).
    """

    def __init__(self, art: Articulation, *, options: SimOptions | None = None, dtype: str = "float32",
                 device: str | None = None, requires_grad: bool = False, layout: str | None = None):
        if dtype not in DTYPES:
            raise ValueError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
        self.articulation = art
        self.options = options or SimOptions()
        self.dtype_name = dtype
        self.dtype = DTYPES[dtype]
        self.device = wp.get_device(device)
        self.requires_grad = requires_grad
        self.layout = layout or ("world_minor" if self.device.is_cuda else "world_major")
        """scratch layout (see kernels.LAYOUTS): world_minor on GPUs, world_major on the CPU"""
        self.kernels = make_kernels(self.dtype, self.layout)
        k = self.kernels
        nf = np.float64 if dtype == "float64" else np.float32
        dev = self.device

        def arr(x, dt, grad=False):
            return wp.array(np.ascontiguousarray(x), dtype=dt, device=dev, requires_grad=grad)

        self.body_count = art.body_count
        self.dof_count = art.dof_count
        self.coord_count = art.coord_count
        self.joint_count = art.joint_count
        self.body_parent = arr(art.body_parent, int)
        """parent body index, -1 for the root, shape (nb,)"""
        self.body_pos = arr(art.body_pos.astype(nf), k.vec3)
        """body origin in the parent frame at rest [m], shape (nb,)"""
        self.body_quat = arr(art.body_quat.astype(nf), k.quat)
        """body orientation in the parent frame (x, y, z, w), shape (nb,)"""
        self.body_mass = arr(art.body_mass.astype(nf), self.dtype, requires_grad)
        """[kg], shape (nb,)"""
        self.body_com = arr(art.body_com.astype(nf), k.vec3)
        """centre of mass in the body frame [m], shape (nb,)"""
        self.body_inertia_unit = arr((art.body_inertia / art.body_mass[:, None, None]).astype(nf), k.mat33)
        """inertia per unit mass about the centre of mass, body frame [m^2], shape (nb,)"""
        self.body_dof_start = arr(art.body_dof_start, int)
        self.body_dof_count = arr(art.body_dof_count, int)
        self.dof_body = arr(art.dof_body, int)
        self.dof_axis = arr(art.dof_axis.astype(nf), k.vec3)
        """hinge axis in the body frame, shape (nv,)"""
        self.dof_anchor = arr(art.dof_anchor.astype(nf), k.vec3)
        """hinge anchor in the body frame [m], shape (nv,)"""
        lo = np.where(np.isfinite(art.dof_lower), art.dof_lower, -1e6)
        hi = np.where(np.isfinite(art.dof_upper), art.dof_upper, 1e6)
        self.dof_lower = arr(lo.astype(nf), self.dtype)
        """[rad], shape (nv,)"""
        self.dof_upper = arr(hi.astype(nf), self.dtype)
        """[rad], shape (nv,)"""
        self.dof_armature = arr(art.dof_armature.astype(nf), self.dtype)
        """[kg m^2], shape (nv,)"""
        self.dof_damping = arr(art.dof_damping.astype(nf), self.dtype)
        """passive damping [N m s/rad], shape (nv,)"""
        self.dof_stiffness = arr(art.dof_stiffness.astype(nf), self.dtype, requires_grad)
        """drive spring [N m/rad], shape (nv,)"""
        self.dof_drive_damping = arr(art.dof_drive_damping.astype(nf), self.dtype, requires_grad)
        """drive damper [N m s/rad], shape (nv,)"""
        self.dof_joint = arr(art.dof_joint, int)
        """driven joint of each dof (-1: undriven), shape (nv,)"""
        anc_start, anc_count, anc = [], [], []
        for d in range(art.dof_count):
            a = art.dof_ancestors(d)
            anc_start.append(len(anc))
            anc_count.append(len(a))
            anc.extend(a)
        self.dof_anc_start = arr(np.array(anc_start, dtype=np.int32), int)
        self.dof_anc_count = arr(np.array(anc_count, dtype=np.int32), int)
        self.dof_anc = arr(np.array(anc if anc else [0], dtype=np.int32), int)
        self.dof_pair_count = len(anc)
        """ancestor dofs of each dof, nearest first, flattened"""
        self.joint_max_force = arr(art.joint_max_force.astype(nf) if art.joint_count else np.zeros(1, nf), self.dtype)
        """maximum drive torque per driven joint [N m], shape (nj,)"""
        cb, cl, cr = contact_points(art)
        if not self.options.contact:
            cb, cl, cr = cb[:0], cl[:0], cr[:0]
        self.contact_point_count = len(cb)
        self.cp_body = arr(cb if len(cb) else np.zeros(0, np.int32), int)
        self.cp_local = arr(cl.astype(nf), k.vec3)
        self.cp_radius = arr(cr.astype(nf), self.dtype)
        self._np_dtype = nf

    # ------------------------------------------------------------------------------------
    def state(self, world_count: int = 1, *, requires_grad: bool | None = None) -> "State":
        """A state at the rest pose of the character in every world."""
        rg = self.requires_grad if requires_grad is None else requires_grad
        q = np.tile(self.articulation.rest_q(), (world_count, 1)).astype(self._np_dtype)
        return State(
            q=wp.array(q, dtype=self.dtype, device=self.device, requires_grad=rg),
            qd=wp.zeros((world_count, self.dof_count), dtype=self.dtype, device=self.device, requires_grad=rg),
        )

    def control(self, world_count: int = 1, *, requires_grad: bool | None = None) -> "Control":
        """Drives holding the rest pose at full strength, no external force."""
        rg = self.requires_grad if requires_grad is None else requires_grad
        z = lambda *s: wp.zeros(s, dtype=self.dtype, device=self.device, requires_grad=rg)  # noqa: E731
        c = Control(target=z(world_count, self.dof_count), strength=z(world_count, max(self.joint_count, 1)),
                    tau=z(world_count, self.dof_count))
        c.strength.fill_(1.0)
        return c


@dataclass
class State:
    """Per-step state of all worlds."""

    q: wp.array
    """generalized coordinates: root position [m], root quaternion (x, y, z, w), hinge angles
    [rad]; shape (world_count, nq)"""
    qd: wp.array
    """generalized velocities: root linear velocity (world) [m/s], root angular velocity (body
    frame) [rad/s], hinge rates [rad/s]; shape (world_count, nv)"""

    @property
    def world_count(self) -> int:
        return self.q.shape[0]

    def assign(self, other: "State") -> None:
        wp.copy(self.q, other.q)
        wp.copy(self.qd, other.qd)

    def clone(self, requires_grad: bool | None = None) -> "State":
        rg = self.q.requires_grad if requires_grad is None else requires_grad
        return State(q=wp.clone(self.q, requires_grad=rg), qd=wp.clone(self.qd, requires_grad=rg))


@dataclass
class Control:
    """Per-step control of all worlds."""

    target: wp.array
    """drive target angle per dof [rad] (root entries unused); shape (world_count, nv)"""
    strength: wp.array
    """drive strength per driven joint in [0, 1], scaling its maximum force; shape (world_count, nj)"""
    tau: wp.array
    """external generalized force per dof [N or N m]; shape (world_count, nv)"""

    @property
    def world_count(self) -> int:
        return self.target.shape[0]


class Scratch:
    """Intermediate arrays of one substep (one set per substep on a tape)."""

    def __init__(self, model: Model, world_count: int, requires_grad: bool):
        k = model.kernels
        nb, nv, ncp = model.body_count, model.dof_count, max(model.contact_point_count, 1)
        dev = model.device

        minor = model.layout == "world_minor"

        def z(shape, dt):
            if minor:  # (item, world): neighbouring worlds contiguous
                shape = tuple(shape[1:]) + (shape[0],)
            return wp.zeros(shape, dtype=dt, device=dev, requires_grad=requires_grad)

        W = world_count
        self.world_count = W
        self.x_pos = z((W, nb), k.vec3)
        self.x_rot = z((W, nb), k.quat)
        self.s_ang = z((W, nv), k.vec3)
        self.s_lin = z((W, nv), k.vec3)
        self.v_ang = z((W, nb), k.vec3)
        self.v_lin = z((W, nb), k.vec3)
        self.a_ang = z((W, nb), k.vec3)
        self.a_lin = z((W, nb), k.vec3)
        self.f_ang = z((W, nb), k.vec3)
        self.f_lin = z((W, nb), k.vec3)
        self.c_ww = z((W, nb), k.mat33)
        self.c_wv = z((W, nb), k.mat33)
        self.c_vv = z((W, nb), k.mat33)
        self.cp_force = z((W, ncp), k.vec3)
        """contact force per contact point (world) [N], shape (world_count, points)"""
        npair = max(model.dof_pair_count, 1)
        self.hdiag = z((W, nv), model.dtype)
        """mass matrix diagonal (plus implicit terms), factorised in place"""
        self.hoff = z((W, npair), model.dtype)
        """mass matrix entries (dof, ancestor dof) in the order of Model.dof_anc"""
        self.lmat = z((W, npair), model.dtype)
        self.dvec = z((W, nv), model.dtype)
        self.rhs = z((W, nv), model.dtype)
        self.dqd = z((W, nv), model.dtype)

        self.data = model.kernels.ScratchData()
        """the launch struct holding these arrays"""
        for name in ("x_pos", "x_rot", "s_ang", "s_lin", "v_ang", "v_lin", "a_ang", "a_lin", "f_ang", "f_lin",
                     "c_ww", "c_wv", "c_vv", "cp_force", "hdiag", "hoff", "lmat", "dvec", "rhs", "dqd"):
            setattr(self.data, name, getattr(self, name))
        if requires_grad:
            self.data_adjoint = _adjoint_struct(model.kernels.ScratchData, self.data)
            _PREBUILT_ADJOINTS[id(self.data)] = self.data_adjoint

    def __del__(self):
        _PREBUILT_ADJOINTS.pop(id(getattr(self, "data", None)), None)

    def contact_forces(self) -> np.ndarray:
        """contact force per world and contact point (world frame) [N], shape (W, points, 3)"""
        f = self.cp_force.numpy()
        return f if f.shape[0] == self.world_count else np.swapaxes(f, 0, 1)


class Tape(wp.Tape):
    """``wp.Tape`` that reuses the adjoint of a launch struct instead of rebuilding it at every
    recorded launch (the Model's and each Scratch's struct hold dozens of arrays). Gradients are
    the same as with ``wp.Tape``; the backward pass of a rollout is several times cheaper in Python."""

    def get_adjoint(self, a):
        if wp._src.types.is_struct(a):
            adj = self.gradients.get(a)
            if adj is None:
                adj = _PREBUILT_ADJOINTS.get(id(a))
                if adj is not None:
                    self.gradients[a] = adj
            if adj is not None:
                return adj
        return super().get_adjoint(a)


_PREBUILT_ADJOINTS: dict = {}
"""id(launch struct) -> its adjoint struct, built once by the owner of the struct"""


def _adjoint_struct(struct_type, src):
    """the adjoint of a launch struct: the same fields with each array's .grad"""
    adj = struct_type()
    for name in src._cls.vars:
        v = getattr(src, name)
        if isinstance(v, wp.array):
            setattr(adj, name, v.grad)
    return adj


def _active_tape():
    """the wp.Tape being recorded, if any"""
    from warp._src.context import runtime

    return getattr(runtime, "tape", None)


class Simulator:
    """Steps a Model: ``step`` is one substep (differentiable on a tape); ``simulate`` runs
    several substeps with one control in one launch (forward only)."""

    def __init__(self, model: Model, block_dim: int = 256):
        self.model = model
        self.block_dim = block_dim
        """threads per block of the launches on a GPU (one thread simulates one world)"""
        self._scratch: dict = {}
        self._model_structs: dict = {}

    def scratch(self, world_count: int, requires_grad: bool = False) -> Scratch:
        """a reusable scratch set (for steps that are not on a tape)"""
        key = (world_count, requires_grad)
        if key not in self._scratch:
            self._scratch[key] = Scratch(self.model, world_count, requires_grad)
        return self._scratch[key]

    def _model_data(self, dt: float):
        """the launch struct of the model for timestep dt (cached: a tape re-reads it on backward)"""
        sd = self._model_structs.get(dt)
        if sd is None:
            m, o, T = self.model, self.model.options, self.model.dtype
            sd = m.kernels.ModelData()
            for name in ("body_parent", "body_pos", "body_quat", "body_mass", "body_com", "body_inertia_unit",
                         "body_dof_start", "body_dof_count", "dof_body", "dof_axis", "dof_anchor", "dof_lower",
                         "dof_upper", "dof_armature", "dof_damping", "dof_stiffness", "dof_drive_damping",
                         "dof_joint", "dof_anc_start", "dof_anc_count", "dof_anc", "joint_max_force",
                         "cp_body", "cp_local", "cp_radius"):
                setattr(sd, name, getattr(m, name))
            sd.gravity = m.kernels.vec3(*o.gravity)
            sd.contact_ke = T(o.contact_stiffness)
            sd.contact_width = T(o.contact_width)
            sd.contact_vd = T(o.contact_damping_velocity)
            sd.friction_mu = T(o.friction)
            sd.friction_eps = T(o.friction_velocity)
            sd.limit_ke = T(o.limit_stiffness)
            sd.limit_kd = T(o.limit_damping)
            sd.limit_width = T(o.limit_width)
            sd.h = T(dt)
            self._model_structs[dt] = sd
        return sd

    def step(self, state_in: State, state_out: State, control: Control, dt: float,
             scratch: Scratch | None = None) -> Scratch:
        """Advance every world by one substep of ``dt`` seconds; returns the scratch used.

        On a ``wp.Tape`` pass a fresh ``Scratch`` per substep (``Rollout`` does), so that no
        array read earlier on the tape is overwritten.
        """
        m = self.model
        W = state_in.world_count
        if scratch is None:
            scratch = self.scratch(W, state_in.q.requires_grad)
        md = self._model_data(dt)
        tape = _active_tape()
        if tape is None:
            wp.launch(m.kernels.step, dim=W, device=m.device,
                      inputs=[md, state_in.q, state_in.qd, control.target, control.strength, control.tau, scratch.data],
                      outputs=[state_out.q, state_out.qd])
            return scratch
        # on a tape: the stages as separate launches, the linear solve with a hand-written adjoint
        k = m.kernels
        wp.launch(k.kinematics, dim=W, device=m.device, inputs=[md, state_in.q, state_in.qd, scratch.data])
        wp.launch(k.dynamics, dim=W, device=m.device,
                  inputs=[md, state_in.q, state_in.qd, control.target, control.strength, control.tau, scratch.data])
        wp.launch(k.solve, dim=W, device=m.device, inputs=[md, scratch.data], record_tape=False)
        ybuf = self._ybuf(W)

        def solve_adjoint(md=md, scratch=scratch, W=W):
            wp.launch(k.solve_adjoint, dim=W, device=m.device,
                      inputs=[md, scratch.data, scratch.dqd.grad, scratch.rhs.grad, scratch.hdiag.grad,
                              scratch.hoff.grad, ybuf])

        tape.record_func(backward=solve_adjoint, arrays=[scratch.dqd, scratch.rhs, scratch.hdiag, scratch.hoff])
        wp.launch(k.integrate, dim=W, device=m.device, inputs=[md, state_in.q, state_in.qd, scratch.data],
                  outputs=[state_out.q, state_out.qd])
        return scratch

    def _ybuf(self, W: int):
        key = ("ybuf", W)
        if key not in self._scratch:
            shape = (W, self.model.dof_count) if self.model.layout == "world_major" else (self.model.dof_count, W)
            self._scratch[key] = wp.zeros(shape, dtype=self.model.dtype, device=self.model.device)
        return self._scratch[key]

    def simulate(self, state_in: State, state_out: State, control: Control, dt: float, substeps: int) -> None:
        """``substeps`` substeps of ``dt`` with one control in one launch (not differentiable)."""
        m = self.model
        W = state_in.world_count
        scratch = self.scratch(W, False)
        key = ("tmp", W)
        if key not in self._scratch:
            self._scratch[key] = m.state(W, requires_grad=False)
        tmp = self._scratch[key]
        wp.launch(
            m.kernels.multi_step, dim=W, device=m.device, block_dim=self.block_dim,
            inputs=[self._model_data(dt), state_in.q, state_in.qd, control.target, control.strength, control.tau,
                    scratch.data, state_out.q, state_out.qd, tmp.q, tmp.qd, int(substeps)],
        )
