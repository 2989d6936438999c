"""Model, State, Control and the stepping of the simulator (Newton's split).

``Model`` is built once from an :class:`~diffwalk.character.Articulation` and never changes
(its parameter arrays may require gradients). ``State`` and ``Control`` are per step.
``Simulator.step(state_in, state_out, control, dt)`` never modifies its inputs.

Every batched array has shape ``(world_count, ...)``.
"""

from __future__ import annotations

import ctypes
import dataclasses
from dataclasses import dataclass

import numpy as np
import warp as wp
import warp._src.context as _wp_context

from ..character.articulation import Articulation, contact_points
from .kernels import make_kernels
from .terrain import Terrain, TerrainSet

_cpu_args_structs = getattr(_wp_context, "_build_cpu_args_structs", None)
"""Warp's packing of a CPU launch's arguments, which ``Launch.launch`` repeats at every call
(private to Warp; where it is missing, replays go through ``Launch.launch``)"""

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

    ``terrain``: the ground, a :class:`~diffwalk.sim.terrain.Terrain` or several (a
    ``TerrainSet``; each world stands on the one ``Control.terrain`` names); None: the plane
    z = 0 (the kernels' original contact code, unchanged).
    """

    def __init__(self, art: Articulation, *, options: SimOptions | None = None, dtype: str = "float32",
                 device: str | None = None, requires_grad: bool = False, layout: str | None = None,
                 terrain: "Terrain | TerrainSet | list[Terrain] | None" = None):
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
        """maximum drive torque per driven joint [N m] (a bound on the norm of its drive torques),
        shape (nj,)"""
        self.joint_body = arr(art.joint_body if art.joint_count else np.zeros(1, np.int32), int)
        """body of each driven joint, shape (nj,)"""
        cb, cl, cr = contact_points(art)
        if not self.options.contact:
            cb, cl, cr = cb[:0], cl[:0], cr[:0]
        self.contact_point_count = len(cb)
        self.cp_body = arr(cb if len(cb) else np.zeros(0, np.int32), int)
        self.cp_local = arr(cl.astype(nf), k.vec3)
        self.cp_radius = arr(cr.astype(nf), self.dtype)
        self._np_dtype = nf
        ts = None if terrain is None else (terrain if isinstance(terrain, TerrainSet) else TerrainSet(terrain))
        self.terrain = ts
        """the terrains (``TerrainSet``) or None (the plane z = 0)"""
        self.terrain_count = 0 if ts is None else len(ts)
        self.terrain_heights = arr(ts.heights.astype(nf) if ts else np.zeros(1, nf), self.dtype)
        """every terrain's padded height grid, flattened [m]"""
        self.terrain_start = arr(ts.start if ts else np.zeros(1, np.int32), int)
        self.terrain_nx = arr(ts.nx if ts else np.full(1, 2, np.int32), int)
        self.terrain_ny = arr(ts.ny if ts else np.full(1, 2, np.int32), int)
        self.terrain_geo = arr(ts.geo.astype(nf) if ts else np.array([[0, 0, 1, 1]], nf), k.vec4)
        """per terrain (x0, y0, 1/dx, 1/dy) [m, m, 1/m, 1/m]"""
        self.terrain_top = arr(ts.top.astype(nf) if ts else np.zeros(1, nf), self.dtype)
        """per terrain an upper bound of its height [m]"""

    # ------------------------------------------------------------------------------------
    def effort(self, world_count: int = 1) -> wp.array:
        """a zeroed effort accumulator for ``Simulator.simulate(..., effort=)`` (see ``Effort``)"""
        return wp.zeros((world_count, effort_size(self)), dtype=self.dtype, device=self.device)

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
                    tau=z(world_count, self.dof_count),
                    scale=wp.ones((world_count, SCALE_COUNT), dtype=self.dtype, device=self.device),
                    terrain=wp.zeros(world_count, dtype=int, device=self.device))
        c.strength.fill_(1.0)
        return c


SCALES = ("mass", "contact_stiffness", "contact_damping", "friction")
"""the per-world factors of ``Control.scale``, in order"""
SCALE_COUNT = len(SCALES)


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
    scale: wp.array | None = None
    """per-world factors (see ``SCALES``): body masses (inertias scale with them), ground contact
    stiffness, ground contact damping, friction coefficient; shape (world_count, 4), ones for the
    model as it is (domain randomisation sets them per world; not differentiated)"""
    terrain: wp.array | None = None
    """per world the index of its terrain in the model's ``TerrainSet`` (clamped to it; unused
    without a terrain); int, shape (world_count,), zeros by default"""

    def __post_init__(self):
        if self.scale is None:
            self.scale = wp.ones((self.target.shape[0], SCALE_COUNT), dtype=self.target.dtype,
                                 device=self.target.device)
        if self.terrain is None:
            self.terrain = wp.zeros(self.target.shape[0], dtype=int, device=self.target.device)

    @property
    def world_count(self) -> int:
        return self.target.shape[0]


_SCRATCH_FIELDS = (
    ("x_pos", "vec3", "body"), ("x_rot", "quat", "body"), ("s_ang", "vec3", "dof"), ("s_lin", "vec3", "dof"),
    ("v_ang", "vec3", "body"), ("v_lin", "vec3", "body"), ("a_ang", "vec3", "body"), ("a_lin", "vec3", "body"),
    ("f_ang", "vec3", "body"), ("f_lin", "vec3", "body"), ("c_ww", "mat33", "body"), ("c_wv", "mat33", "body"),
    ("c_vv", "mat33", "body"), ("cp_force", "vec3", "contact"), ("hdiag", "scalar", "dof"),
    ("hoff", "scalar", "pair"), ("lmat", "scalar", "pair"), ("dvec", "scalar", "dof"), ("rhs", "scalar", "dof"),
    ("dqd", "scalar", "dof"), ("drive_tau", "scalar", "dof"), ("drive_k", "scalar", "dof"),
)
"""the arrays of a Scratch, the fields of kernels.ScratchData: name, element type, what it has one of"""


class Scratch:
    """Intermediate arrays of one substep (one set per substep on a tape), shape (world_count,
    items) (``world_minor`` layout: (items, world_count)); among them ``cp_force``, the contact
    force per contact point (world frame) [N]; ``hdiag``, the mass matrix diagonal (plus implicit
    terms), factorised in place; ``hoff``, its entries (dof, ancestor dof) in the order of
    ``Model.dof_anc``.

    The arrays are views of one allocation, ``buffer``, and their gradients views of
    ``buffer.grad``: a set is one allocation, and one memset zeroes all its gradients.
    """

    def __init__(self, model: Model, world_count: int, requires_grad: bool):
        k = model.kernels
        W = world_count
        counts = {"body": model.body_count, "dof": model.dof_count, "contact": max(model.contact_point_count, 1),
                  "pair": max(model.dof_pair_count, 1)}
        types = {"vec3": k.vec3, "quat": k.quat, "mat33": k.mat33, "scalar": model.dtype}
        minor = model.layout == "world_minor"
        align = max(64 // wp.types.type_size_in_bytes(model.dtype), 1)  # each array starts a cache line
        views, total = [], 0
        for name, tname, cname in _SCRATCH_FIELDS:
            dt = types[tname]
            inner = tuple(getattr(dt, "_shape_", ()))  # (3,) for vec3, (3, 3) for mat33, () for scalars
            shape = (counts[cname], W) if minor else (W, counts[cname])
            size = int(np.prod(shape + inner))
            views.append((name, dt, shape + inner, total, size))
            total += -(-size // align) * align
        self.buffer = wp.zeros(total, dtype=model.dtype, device=model.device, requires_grad=requires_grad)
        """the memory of every array of the set, in scalars of the model's dtype"""
        self.world_count = W
        self.requires_grad = requires_grad
        self.data = k.ScratchData()
        """the launch struct holding these arrays"""
        for name, dt, shape, offset, size in views:
            a = _view(self.buffer, offset, dt, shape[:2])
            setattr(self, name, a)
            setattr(self.data, name, a)
        self.data_adjoint = _adjoint_struct(k.ScratchData, self.data) if requires_grad else None
        """the same struct holding the arrays' gradients"""
        self._taped = None
        """the launches of the last taped substep that used this set (see Simulator.step)"""

    def contact_forces(self) -> np.ndarray:
        """contact force per world and contact point (world frame) [N], shape (W, points, 3)"""
        f = self.cp_force.numpy()
        return f if f.shape[0] == self.world_count else np.swapaxes(f, 0, 1)


def _view(buffer: wp.array, offset: int, dtype, shape: tuple) -> wp.array:
    """an array of ``dtype`` viewing ``buffer`` from its element ``offset`` on, its gradient the
    same view of ``buffer.grad`` (made as Warp makes its own views: slicing and reshaping
    would make several arrays each)"""
    grad = None if buffer.grad is None else _view(buffer.grad, offset, dtype, shape)
    ptr = buffer.ptr + offset * wp.types.type_size_in_bytes(buffer.dtype)
    a = wp.array(ptr=ptr, dtype=dtype, shape=shape, device=buffer.device, copy=False, grad=grad)
    a._ref = buffer  # keeps the memory alive
    return a


class Tape(wp.Tape):
    """``wp.Tape`` (kept for compatibility: ``Simulator.step`` records its own adjoint launches,
    so a plain ``wp.Tape`` is as fast)."""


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
    return _wp_context.runtime.tape


def _replay(launch):
    """(function, arguments) that run a launch made by ``wp.launch(..., record_cmd=True)``.

    On the CPU the kernel's entry point with argument structs packed once (what
    ``Launch.launch`` does, minus packing the structs again at every call: several times the
    cost of a small kernel at one world); elsewhere ``Launch.launch`` (on CUDA it packs nothing).
    """
    if launch.device.is_cpu and launch.block_dim <= 1 and _cpu_args_structs is not None:
        args, adj = _cpu_args_structs(launch.kernel, launch.hooks, launch.params, launch.adjoint)
        bounds = ctypes.byref(launch.params[0])
        if launch.adjoint:
            return launch.hooks.backward, (bounds, ctypes.byref(args), ctypes.byref(adj))
        return launch.hooks.forward, (bounds, ctypes.byref(args))
    return launch.launch, ()


class _TapedStep:
    """One substep on a tape: its forward launches and, in reverse order, their adjoints
    (Warp's generated adjoints of the stage kernels, the hand-written adjoint of the solve),
    made once for a Scratch and a pair of States and replayed."""

    def __init__(self, sim: "Simulator", key: tuple, state_in: State, state_out: State, control: Control,
                 scratch: Scratch, dt: float):
        m, k = sim.model, sim.model.kernels
        W, dev = state_in.world_count, m.device
        md, mda = sim._model_data(dt), sim._model_adjoint(dt)
        sd, sda = scratch.data, scratch.data_adjoint
        a, b, c = state_in, state_out, control
        g = lambda x: x.grad  # noqa: E731
        ybuf = sim._ybuf(W)

        def rec(kernel, inputs, outputs=(), adj_inputs=None, adj_outputs=()):
            return wp.launch(kernel, dim=W, device=dev, inputs=list(inputs), outputs=list(outputs),
                             adj_inputs=list(adj_inputs or ()), adj_outputs=list(adj_outputs),
                             adjoint=adj_inputs is not None, record_cmd=True)

        kd = [md, a.q, a.qd, c.target, c.strength, c.tau, c.scale, c.terrain, sd]
        integ_in, integ_out = [md, a.q, a.qd, sd], [b.q, b.qd]
        fwd = [rec(k.kinematics_dynamics, kd), rec(k.solve, [md, sd]), rec(k.integrate, integ_in, integ_out)]
        adj = [
            rec(k.integrate, integ_in, integ_out, [mda, g(a.q), g(a.qd), sda], [g(b.q), g(b.qd)]),
            rec(k.solve_adjoint, [md, sd, g(scratch.dqd), g(scratch.rhs), g(scratch.hdiag), g(scratch.hoff), ybuf]),
            rec(k.kinematics_dynamics, kd, (), [mda, g(a.q), g(a.qd), g(c.target), g(c.strength), g(c.tau), None,
                                                 None, sda]),
        ]
        self.key = key
        self.launches = (fwd, adj)
        """the recorded launches (they also hold the arrays that the replays point to)"""
        self.replays = ([_replay(x) for x in fwd], [_replay(x) for x in adj])
        arrays = [scratch.buffer, a.q, a.qd, b.q, b.qd, c.target, c.strength, c.tau,
                  m.body_mass, m.dof_stiffness, m.dof_drive_damping]
        self.gradients = {x: x.grad for x in arrays if x.grad is not None}
        """what the tape zeroes: the gradients the adjoints accumulate into"""

    def forward(self) -> None:
        self._run(0)

    def backward(self) -> None:
        self._run(1)

    def _run(self, i: int) -> None:
        if getattr(_wp_context.runtime, "_apic_capture", None) is None:
            for fn, args in self.replays[i]:
                fn(*args)
        else:  # a CPU graph capture sees only launches made through Warp
            for launch in self.launches[i]:
                launch.launch()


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
                         "dof_joint", "dof_anc_start", "dof_anc_count", "dof_anc", "joint_max_force", "joint_body",
                         "cp_body", "cp_local", "cp_radius", "terrain_heights", "terrain_start", "terrain_nx",
                         "terrain_ny", "terrain_geo", "terrain_top"):
                setattr(sd, name, getattr(m, name))
            sd.terrain_count = int(m.terrain_count)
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

    def _model_adjoint(self, dt: float):
        """the adjoint of ``_model_data(dt)``: the gradients of the model's parameters"""
        key = ("adjoint", dt)
        if key not in self._model_structs:
            self._model_structs[key] = _adjoint_struct(self.model.kernels.ModelData, self._model_data(dt))
        return self._model_structs[key]

    def step(self, state_in: State, state_out: State, control: Control, dt: float,
             scratch: Scratch | None = None) -> Scratch:
        """Advance every world by one substep of ``dt`` seconds; returns the scratch used.

        On a ``wp.Tape`` pass a fresh ``Scratch`` with gradients per substep (``Rollout``
        does), so that no array read earlier on the tape is overwritten. The taped step is
        three launches (kinematics and dynamics, the solve, the integration) and one backward
        function on the tape (their adjoints). They are recorded once per Scratch: a Scratch
        stepped again with the same States, Control and ``dt`` (a Rollout run again, on a new
        tape or after ``tape.reset()``) replays them, which costs a few microseconds of Python.
        """
        m = self.model
        W = state_in.world_count
        if scratch is None:
            scratch = self.scratch(W, state_in.q.requires_grad)
        tape = _active_tape()
        arrays = (state_in.q, state_in.qd, state_out.q, state_out.qd, control.target, control.strength, control.tau,
                  control.scale, control.terrain)
        if tape is not None and not scratch.requires_grad:
            if any(a.grad is not None for a in arrays):
                raise ValueError("Simulator.step on a tape needs a Scratch with requires_grad=True")
            tape = None  # nothing to differentiate
        if tape is None:
            wp.launch(m.kernels.step, dim=W, device=m.device,
                      inputs=[self._model_data(dt), state_in.q, state_in.qd, control.target, control.strength,
                              control.tau, control.scale, control.terrain, scratch.data],
                      outputs=[state_out.q, state_out.qd])
            return scratch
        key = (dt, *map(id, arrays), *(id(a.grad) for a in arrays[:-2]))
        rec = scratch._taped
        if rec is None or rec.key != key:
            rec = scratch._taped = _TapedStep(self, key, state_in, state_out, control, scratch, dt)
        rec.forward()
        # what tape.record_func(rec.backward, arrays) does, without checking the arrays every substep
        tape.launches.append(rec.backward)
        tape.gradients.update(rec.gradients)
        return scratch

    def record(self, state_in: State, state_out: State, control: Control, dt: float, scratch: Scratch) -> "_TapedStep":
        """The taped substep ``state_in -> state_out`` as replayable launches (``forward()``,
        ``backward()``), without a ``wp.Tape``: its backward accumulates into the gradients of
        the states, the control and the scratch, as the tape's would. Cached on ``scratch``."""
        if not scratch.requires_grad:
            raise ValueError("Simulator.record needs a Scratch with requires_grad=True")
        arrays = (state_in.q, state_in.qd, state_out.q, state_out.qd, control.target, control.strength, control.tau,
                  control.scale, control.terrain)
        key = (dt, *map(id, arrays), *(id(a.grad) for a in arrays[:-2]))
        rec = scratch._taped
        if rec is None or rec.key != key:
            rec = scratch._taped = _TapedStep(self, key, state_in, state_out, control, scratch, dt)
        return rec

    def _ybuf(self, W: int):
        key = ("ybuf", W)
        if key not in self._scratch:
            shape = (W, self.model.dof_count) if self.model.layout == "world_major" else (self.model.dof_count, W)
            self._scratch[key] = wp.zeros(shape, dtype=self.model.dtype, device=self.model.device)
        return self._scratch[key]

    def simulate(self, state_in: State, state_out: State, control: Control, dt: float, substeps: int,
                 effort: wp.array | None = None) -> None:
        """``substeps`` substeps of ``dt`` with one control in one launch (not differentiable).

        ``effort``: an array from ``Model.effort(W)`` into which the drives' effort over these
        substeps is accumulated (see ``Effort``)."""
        m = self.model
        W = state_in.world_count
        scratch = self.scratch(W, False)
        key = ("tmp", W)
        if key not in self._scratch:
            self._scratch[key] = m.state(W, requires_grad=False)
            self._scratch[("no_effort", W)] = wp.zeros((W, 1), dtype=m.dtype, device=m.device)
        tmp = self._scratch[key]
        record = effort is not None
        if record and tuple(effort.shape) != (W, effort_size(m)):
            raise ValueError(f"effort must have shape {(W, effort_size(m))}, got {tuple(effort.shape)}")
        wp.launch(
            m.kernels.multi_step, dim=W, device=m.device, block_dim=self.block_dim,
            inputs=[self._model_data(dt), state_in.q, state_in.qd, control.target, control.strength, control.tau,
                    control.scale, control.terrain, scratch.data, state_out.q, state_out.qd, tmp.q, tmp.qd,
                    int(substeps),
                    effort if record else self._scratch[("no_effort", W)], int(record)],
        )


def effort_size(model: Model) -> int:
    """columns of an effort array: 3 per dof, 5 per driven joint and the time"""
    return 3 * model.dof_count + 5 * max(model.joint_count, 1) + 1


@dataclass
class Effort:
    """What the drives did over a stretch of simulation, per world (from ``Simulator.simulate``
    with ``effort``). Drive torques as applied: the implicit drive law at the substep's new
    velocity, after the joint's torque limit."""

    impulse: np.ndarray
    """time integral of each dof's drive torque [N m s], (W, nv)"""
    square: np.ndarray
    """time integral of its square [N^2 m^2 s], (W, nv)"""
    peak: np.ndarray
    """largest |drive torque| per dof [N m], (W, nv)"""
    work: np.ndarray
    """time integral of each joint's absolute mechanical power |sum_dofs tau qd| [J], (W, nj)"""
    joint_peak: np.ndarray
    """largest norm of each joint's drive torques [N m], (W, nj)"""
    at_limit: np.ndarray
    """time each joint's torque norm was at 95 % of its limit or more [s], (W, nj)"""
    joint_square: np.ndarray
    """time integral of the squared norm of each joint's torques [N^2 m^2 s], (W, nj)"""
    joint_peak_commanded: np.ndarray
    """largest norm of each joint's drive torques as the drive law commands them at a substep's
    start state, at most the joint's limit [N m], (W, nj); the torque as applied (``joint_peak``)
    is that law at the substep's new velocity, and an impact in the substep can raise it above"""
    seconds: np.ndarray
    """time covered [s], (W,)"""

    @classmethod
    def from_array(cls, model: Model, a) -> "Effort":
        a = np.asarray(a.numpy() if hasattr(a, "numpy") else a, dtype=float)
        nv, nj = model.dof_count, max(model.joint_count, 1)
        b = 3 * nv
        return cls(impulse=a[:, :nv], square=a[:, nv:2 * nv], peak=a[:, 2 * nv:b], work=a[:, b:b + nj],
                   joint_peak=a[:, b + nj:b + 2 * nj], at_limit=a[:, b + 2 * nj:b + 3 * nj],
                   joint_square=a[:, b + 3 * nj:b + 4 * nj], joint_peak_commanded=a[:, b + 4 * nj:b + 5 * nj],
                   seconds=a[:, b + 5 * nj])
