"""Warp kernels of the simulator, generated once per scalar type (float32, float64) and
scratch layout (world-major for the CPU, world-minor for GPUs).

One thread simulates one world. A substep does, in order:

1. forward kinematics of the hinge chains and the motion subspace of every dof,
2. body velocities and velocity-product accelerations,
3. smooth ground contact: forces and their implicit (velocity) Jacobian as a spatial
   6x6 "contact inertia" per body (the plane z = 0, or the model's terrain: a heightfield
   per world, ``terrain_kernels.py``),
4. composite inertias (bodies + contact) and the mass matrix by CRBA, tree sparse,
5. bias forces by RNEA with gravity and the contact forces as external forces,
6. drives, joint limits, joint damping: explicit part into the right-hand side and their
   position/velocity derivatives into the diagonal (linearly implicit Euler),
7. a tree-sparse LTDL factorisation and solve for the velocity change,
8. semi-implicit integration of the coordinates (quaternion exponential for the root).

Spatial vectors are (angular, linear) pairs expressed in world axes at the root's origin
``p0`` (an inertial frame momentarily coincident with it), which keeps float32 accurate far
from the world origin.

The stages are wp.funcs (``stage_kinematics`` 1-2, ``stage_dynamics`` 3-6, ``stage_solve`` 7,
``stage_integrate`` 8). Off a tape, ``step_kernel`` runs them in one launch and
``multi_step_kernel`` runs several substeps in one launch. On a tape a substep is three
kernels with the stages' bodies inlined (a kernel calling a wp.func replays the function's
forward once more in its adjoint): kinematics and dynamics in one, the solve, the
integration; the solve has a hand-written adjoint (``solve_adjoint_kernel``: one more solve
with the factors and an outer product) instead of Warp's replay of the factorisation.

Differentiability: every intermediate is written once to a scratch array (or initialised
once and then only accumulated with atomic adds) before it is read, within one kernel — an
array stored by one kernel and accumulated by another breaks Warp's adjoint (the adjoint of a
store zeroes the gradient of the element stored) — and loops over bodies and dofs run over
index ranges, never over mutated locals. That is what Warp's reverse mode needs to replay
dynamic loops correctly. And a ``continue`` skips the adjoint of everything its iteration did
before it: it may only follow work without gradients (the plane's "too far" test; the terrain
branch has none).
"""


import functools
import inspect
import linecache
import textwrap
from types import SimpleNamespace

import warp as wp

from .terrain_kernels import make_terrain_funcs

_OPTIONS = {"optimization_level": 3}


def _inline_kernel(funcs, namespace: dict, dtype):
    """A kernel whose body is the bodies of ``funcs`` one after the other, with ``w = wp.tid()``;
    each ``func(w, *args)`` is a wp.func of the same module. Its parameters are those of the
    funcs, merged keeping each func's order (a name means the same argument in every func; a
    new one goes before the next parameter already there). Built from the functions' source text."""
    params, types, bodies = [], {}, []
    for func in funcs:
        src = textwrap.dedent(inspect.getsource(func.func))
        lines = src.splitlines()
        start = next(i for i, ln in enumerate(lines) if ln.startswith("def "))
        end = next(i for i, ln in enumerate(lines) if ln.rstrip().endswith("):") and i >= start)
        header = lines[start + 1:end]
        if not header or header[0].strip() != "w: int,":
            raise ValueError(f"{func.key}: expected 'w: int' as the first parameter, one parameter per line")
        own = [tuple(x.strip() for x in ln.strip().rstrip(",").partition(":")[::2]) for ln in header[1:]]
        for i, (pname, annotation) in enumerate(own):
            if pname in types:
                if types[pname] != annotation:
                    raise ValueError(f"{func.key}: parameter {pname} differs from an earlier stage's")
                continue
            later = [params.index(q) for q, _ in own[i + 1:] if q in types]
            params.insert(min(later) if later else len(params), pname)
            types[pname] = annotation
        bodies.append("\n".join(lines[end + 1:]))
    name = "_".join(f.func.__name__ for f in funcs) + "_kernel"
    text = (f"def {name}(\n" + "".join(f"    {k}: {types[k]},\n" for k in params) + "):\n"
            + "    w = wp.tid()\n" + "\n".join(bodies) + "\n")
    filename = f"<diffwalk {name} {dtype.__name__} {id(funcs[0])}>"
    linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
    exec(compile(text, filename, "exec"), namespace)
    return wp.kernel(namespace[name], module="unique", module_options=_OPTIONS)


LAYOUTS = ("world_major", "world_minor")
"""Scratch layouts: ``world_major`` arrays are (world, item) — each world's data contiguous,
best for the CPU, where one thread runs one world after another; ``world_minor`` arrays are
(item, world) — neighbouring worlds' data contiguous, so that a GPU warp's loads coalesce."""

_WORLD_MINOR_NAMES = r"(?:scr\.\w+|xvec|ybuf|adj_dqd|adj_rhs|adj_hdiag|adj_hoff)"


def _to_world_minor(src: str) -> str:
    """rewrite ``scr.x[w, i]`` (and the solve adjoint's buffers) as ``scr.x[i, w]``"""
    import re

    out, pos = [], 0
    for m in re.finditer(_WORLD_MINOR_NAMES + r"\[w, ", src):
        if m.start() < pos:
            continue
        depth, j = 1, m.end()
        while depth:
            depth += {"[": 1, "]": -1}.get(src[j], 0)
            j += 1
        rest = src[m.end():j - 1]
        out.append(src[pos:m.start()])
        out.append(src[m.start():m.end() - 3] + _to_world_minor(rest) + ", w]")
        pos = j
    out.append(src[pos:])
    return "".join(out)


@functools.cache
def make_kernels(dtype, layout: str = "world_major"):
    """Kernels and vector types for ``dtype`` (``wp.float32`` or ``wp.float64``) and a scratch
    layout (``LAYOUTS``)."""
    if layout == "world_minor":
        return _world_minor_factory()(dtype, layout)
    if layout != "world_major":
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    return _make_kernels(dtype, layout)


@functools.cache
def _world_minor_factory():
    """_make_kernels with every scratch index transposed, compiled from its own source"""
    src = textwrap.dedent(inspect.getsource(_make_kernels))
    text = _to_world_minor(src).replace("def _make_kernels(", "def _make_kernels_world_minor(", 1)
    filename = "<diffwalk kernels world_minor>"
    linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
    ns = dict(globals())
    exec(compile(text, filename, "exec"), ns)
    return ns["_make_kernels_world_minor"]


def _make_kernels(dtype, layout: str):
    vec3 = wp.types.vector(3, dtype)
    quat = wp.types.quaternion(dtype)
    mat33 = wp.types.matrix((3, 3), dtype)
    tf = make_terrain_funcs(dtype)
    vec4 = tf.vec4
    terrain_contact = tf.terrain_contact

    @wp.func
    def softplus(x: dtype):
        # log(1 + exp(x)), stable for large |x|
        if x > dtype(0.0):
            return x + wp.log(dtype(1.0) + wp.exp(-x))
        return wp.log(dtype(1.0) + wp.exp(x))

    @wp.func
    def sigmoid(x: dtype):
        if x > dtype(0.0):
            return dtype(1.0) / (dtype(1.0) + wp.exp(-x))
        e = wp.exp(x)
        return e / (dtype(1.0) + e)

    @wp.func
    def clamp_scale_sq(n2: dtype, fmax: dtype):
        """smooth factor a in (0, 1] with a*|tau| ~ min(|tau|, fmax) for a torque vector of squared
        norm n2: (1 + x^8)^(-1/8), x = |tau|/fmax, without a square root below the limit (finite
        gradients at tau = 0)"""
        fm = fmax + dtype(1.0e-9)
        x2 = n2 / (fm * fm)
        if x2 < dtype(1.0):
            x4 = x2 * x2
            return wp.pow(dtype(1.0) + x4 * x4, dtype(-0.125))
        y2 = dtype(1.0) / x2
        y4 = y2 * y2
        return wp.pow(y4 * y4 + dtype(1.0), dtype(-0.125)) * wp.sqrt(y2)

    @wp.func
    def quat_exp_local(q: quat, w: vec3, h: dtype):
        """q * exp(h w / 2): rotate by angle |w| h about w, w in the body frame"""
        half = w * (dtype(0.5) * h)
        n2 = wp.dot(half, half)
        n = wp.sqrt(n2 + dtype(1.0e-30))
        s = dtype(1.0) - n2 / dtype(6.0)
        c = dtype(1.0) - n2 / dtype(2.0)
        if n > dtype(1.0e-4):
            s = wp.sin(n) / n
            c = wp.cos(n)
        dq = quat(half[0] * s, half[1] * s, half[2] * s, c)
        return wp.normalize(q * dq)

    @wp.struct
    class ModelData:
        """the Model's arrays and options, one launch argument"""

        body_parent: wp.array(dtype=int)
        body_pos: wp.array(dtype=vec3)
        body_quat: wp.array(dtype=quat)
        body_mass: wp.array(dtype=dtype)
        body_com: wp.array(dtype=vec3)
        body_inertia_unit: wp.array(dtype=mat33)
        body_dof_start: wp.array(dtype=int)
        body_dof_count: wp.array(dtype=int)
        dof_body: wp.array(dtype=int)
        dof_axis: wp.array(dtype=vec3)
        dof_anchor: wp.array(dtype=vec3)
        dof_lower: wp.array(dtype=dtype)
        dof_upper: wp.array(dtype=dtype)
        dof_armature: wp.array(dtype=dtype)
        dof_damping: wp.array(dtype=dtype)
        dof_stiffness: wp.array(dtype=dtype)
        dof_drive_damping: wp.array(dtype=dtype)
        dof_joint: wp.array(dtype=int)
        dof_anc_start: wp.array(dtype=int)
        dof_anc_count: wp.array(dtype=int)
        dof_anc: wp.array(dtype=int)
        joint_max_force: wp.array(dtype=dtype)
        joint_body: wp.array(dtype=int)
        cp_body: wp.array(dtype=int)
        cp_local: wp.array(dtype=vec3)
        cp_radius: wp.array(dtype=dtype)
        terrain_heights: wp.array(dtype=dtype)
        terrain_start: wp.array(dtype=int)
        terrain_nx: wp.array(dtype=int)
        terrain_ny: wp.array(dtype=int)
        terrain_geo: wp.array(dtype=vec4)
        terrain_top: wp.array(dtype=dtype)
        terrain_count: int
        gravity: vec3
        contact_ke: dtype
        contact_width: dtype
        contact_vd: dtype
        friction_mu: dtype
        friction_eps: dtype
        limit_ke: dtype
        limit_kd: dtype
        limit_width: dtype
        h: dtype

    @wp.struct
    class ScratchData:
        """intermediates of one substep, written once each"""

        x_pos: wp.array2d(dtype=vec3)
        x_rot: wp.array2d(dtype=quat)
        s_ang: wp.array2d(dtype=vec3)
        s_lin: wp.array2d(dtype=vec3)
        v_ang: wp.array2d(dtype=vec3)
        v_lin: wp.array2d(dtype=vec3)
        a_ang: wp.array2d(dtype=vec3)
        a_lin: wp.array2d(dtype=vec3)
        f_ang: wp.array2d(dtype=vec3)
        f_lin: wp.array2d(dtype=vec3)
        c_ww: wp.array2d(dtype=mat33)
        c_wv: wp.array2d(dtype=mat33)
        c_vv: wp.array2d(dtype=mat33)
        cp_force: wp.array2d(dtype=vec3)
        hdiag: wp.array2d(dtype=dtype)
        hoff: wp.array2d(dtype=dtype)
        lmat: wp.array2d(dtype=dtype)
        dvec: wp.array2d(dtype=dtype)
        rhs: wp.array2d(dtype=dtype)
        dqd: wp.array2d(dtype=dtype)
        drive_tau: wp.array2d(dtype=dtype)
        drive_k: wp.array2d(dtype=dtype)

    @wp.func
    def stage_kinematics(
        w: int,
        model: ModelData,
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        scr: ScratchData,
    ):
        """kinematics, motion subspaces, velocities, velocity-product accelerations"""
        nb = model.body_parent.shape[0]
        zero3 = vec3(dtype(0.0), dtype(0.0), dtype(0.0))
        p0 = vec3(q_in[w, 0], q_in[w, 1], q_in[w, 2])
        r0 = wp.normalize(quat(q_in[w, 3], q_in[w, 4], q_in[w, 5], q_in[w, 6]))
        v0 = vec3(qd_in[w, 0], qd_in[w, 1], qd_in[w, 2])
        w0 = wp.quat_rotate(r0, vec3(qd_in[w, 3], qd_in[w, 4], qd_in[w, 5]))


        # 1-2. kinematics, motion subspaces, velocities, velocity-product accelerations
        scr.x_pos[w, 0] = p0
        scr.x_rot[w, 0] = r0
        scr.v_ang[w, 0] = w0
        scr.v_lin[w, 0] = v0
        scr.a_ang[w, 0] = zero3
        scr.a_lin[w, 0] = -model.gravity - wp.cross(w0, v0)
        ex = vec3(dtype(1.0), dtype(0.0), dtype(0.0))
        ey = vec3(dtype(0.0), dtype(1.0), dtype(0.0))
        ez = vec3(dtype(0.0), dtype(0.0), dtype(1.0))
        scr.s_lin[w, 0] = ex
        scr.s_lin[w, 1] = ey
        scr.s_lin[w, 2] = ez
        scr.s_ang[w, 3] = wp.quat_rotate(r0, ex)
        scr.s_ang[w, 4] = wp.quat_rotate(r0, ey)
        scr.s_ang[w, 5] = wp.quat_rotate(r0, ez)
        for k in range(3):
            scr.s_ang[w, k] = zero3
            scr.s_lin[w, 3 + k] = zero3
        for b in range(1, nb):
            p = model.body_parent[b]
            rot = scr.x_rot[w, p] * model.body_quat[b]
            pos = scr.x_pos[w, p] + wp.quat_rotate(scr.x_rot[w, p], model.body_pos[b])
            va = scr.v_ang[w, p]
            vl = scr.v_lin[w, p]
            aa = scr.a_ang[w, p]
            al = scr.a_lin[w, p]
            d0 = model.body_dof_start[b]
            cnt = model.body_dof_count[b]
            for k in range(3):
                if k < cnt:
                    d = d0 + k
                    ax = wp.quat_rotate(rot, model.dof_axis[d])
                    anc = pos + wp.quat_rotate(rot, model.dof_anchor[d])
                    sl = wp.cross(anc - p0, ax)
                    scr.s_ang[w, d] = ax
                    scr.s_lin[w, d] = sl
                    qdd = qd_in[w, d]
                    va = va + ax * qdd
                    vl = vl + sl * qdd
                    # d/dt S = v x S (spatial motion cross product)
                    aa = aa + wp.cross(va, ax) * qdd
                    al = al + (wp.cross(va, sl) + wp.cross(vl, ax)) * qdd
                    rq = wp.quat_from_axis_angle(model.dof_axis[d], q_in[w, d + 1])
                    rot_new = rot * rq
                    pos = anc - wp.quat_rotate(rot_new, model.dof_anchor[d])
                    rot = rot_new
            scr.x_pos[w, b] = pos
            scr.x_rot[w, b] = rot
            scr.v_ang[w, b] = va
            scr.v_lin[w, b] = vl
            scr.a_ang[w, b] = aa
            scr.a_lin[w, b] = al


    @wp.func
    def stage_dynamics(
        w: int,
        model: ModelData,
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        target_in: wp.array2d(dtype=dtype),
        strength_in: wp.array2d(dtype=dtype),
        tau_in: wp.array2d(dtype=dtype),
        scale_in: wp.array2d(dtype=dtype),
        terrain_in: wp.array(dtype=int),
        scr: ScratchData,
    ):
        """body inertias and RNEA body forces, contact, composite inertias, mass matrix (CRBA), right-hand side"""
        nb = model.body_parent.shape[0]
        nv = model.dof_body.shape[0]
        ncp = model.cp_body.shape[0]
        zero3 = vec3(dtype(0.0), dtype(0.0), dtype(0.0))
        p0 = vec3(q_in[w, 0], q_in[w, 1], q_in[w, 2])
        # this world's scale factors of the masses and of the ground's stiffness, damping, friction
        mass_scale = scale_in[w, 0]
        ke_w = model.contact_ke * scale_in[w, 1]
        vd_w = model.contact_vd / scale_in[w, 2]
        mu_w = model.friction_mu * scale_in[w, 3]

        # composite-inertia init: body spatial inertia about p0 in world axes
        for b in range(nb):
            m = model.body_mass[b] * mass_scale
            R = wp.quat_to_matrix(scr.x_rot[w, b])
            c = scr.x_pos[w, b] + R * model.body_com[b] - p0
            hm = c * m
            Ic = R * (model.body_inertia_unit[b] * m) * wp.transpose(R)
            Ib = Ic + (wp.identity(n=3, dtype=dtype) * wp.dot(c, c) - wp.outer(c, c)) * m
            scr.c_ww[w, b] = Ib
            scr.c_wv[w, b] = wp.skew(hm)
            scr.c_vv[w, b] = wp.identity(n=3, dtype=dtype) * m
            # RNEA body force: I a + v x* (I v)
            va = scr.v_ang[w, b]
            vl = scr.v_lin[w, b]
            aa = scr.a_ang[w, b]
            al = scr.a_lin[w, b]
            L = Ib * va + wp.cross(hm, vl)
            P = vl * m - wp.cross(hm, va)
            fa = Ib * aa + wp.cross(hm, al) + wp.cross(va, L) + wp.cross(vl, P)
            fl = al * m - wp.cross(hm, aa) + wp.cross(va, P)
            scr.f_ang[w, b] = fa
            scr.f_lin[w, b] = fl

        # 3. smooth ground contact (plane z = 0): explicit force, implicit velocity Jacobian
        for i in range(ncp):
            b = model.cp_body[i]
            R = wp.quat_to_matrix(scr.x_rot[w, b])
            xw = scr.x_pos[w, b] + R * model.cp_local[i]
            if model.terrain_count > 0:
                # 3'. the world's terrain instead (terrain_kernels.py: the same law along its normal);
                # no `continue` after differentiable work (Warp's adjoint would skip the iteration's)
                rt = xw - p0
                tt = wp.clamp(terrain_in[w], 0, model.terrain_count - 1)
                ft, Ct = terrain_contact(model.terrain_heights, model.terrain_start[tt], model.terrain_nx[tt],
                                         model.terrain_ny[tt], model.terrain_geo[tt], model.terrain_top[tt], xw,
                                         scr.v_lin[w, b] + wp.cross(scr.v_ang[w, b], rt), model.cp_radius[i], ke_w,
                                         model.contact_width, vd_w, mu_w, model.friction_eps, model.h)
                scr.cp_force[w, i] = ft
                scr.f_ang[w, b] -= wp.cross(rt, ft)
                scr.f_lin[w, b] -= ft
                Srt = wp.skew(rt)
                SrCt = Srt * Ct
                scr.c_ww[w, b] -= SrCt * Srt
                scr.c_wv[w, b] += SrCt
                scr.c_vv[w, b] += Ct
            else:
                depth = model.cp_radius[i] - xw[2]
                if depth < -dtype(25.0) * model.contact_width:
                    # farther than 25 softplus widths: the force is below 1e-10 of k * width
                    scr.cp_force[w, i] = zero3
                    continue
                r = xw - p0
                uc = scr.v_lin[w, b] + wp.cross(scr.v_ang[w, b], r)
                x = depth / model.contact_width
                fs = ke_w * model.contact_width * softplus(x)
                dfs = ke_w * sigmoid(x)
                beta = dtype(10.0)
                gz = dtype(1.0) - uc[2] / vd_w
                damp = softplus(beta * gz) / beta
                fn = fs * damp
                kn = dfs * damp
                cn = fs * sigmoid(beta * gz) / vd_w + model.h * kn
                ut = vec3(uc[0], uc[1], dtype(0.0))
                ct = mu_w * fn / wp.sqrt(wp.dot(ut, ut) + model.friction_eps * model.friction_eps)
                # normal force predicted at the end of the step (-h kn u_z), friction with the current one
                f = vec3(dtype(0.0), dtype(0.0), fn - model.h * kn * uc[2]) - ut * ct
                scr.cp_force[w, i] = f
                # external force enters RNEA with a minus sign
                scr.f_ang[w, b] -= wp.cross(r, f)
                scr.f_lin[w, b] -= f
                # contact "inertia" h * G^T C G with G = [-[r]x, I], C = diag(ct, ct, cn) * h
                ch = ct * model.h
                C = mat33(ch, dtype(0.0), dtype(0.0), dtype(0.0), ch, dtype(0.0), dtype(0.0), dtype(0.0), cn * model.h)
                Sr = wp.skew(r)
                SrC = Sr * C
                scr.c_ww[w, b] -= SrC * Sr
                scr.c_wv[w, b] += SrC
                scr.c_vv[w, b] += C

        # 4-5. accumulate composite inertia and forces from the leaves to the root
        for kk in range(nb - 1):
            b = nb - 1 - kk
            p = model.body_parent[b]
            scr.c_ww[w, p] += scr.c_ww[w, b]
            scr.c_wv[w, p] += scr.c_wv[w, b]
            scr.c_vv[w, p] += scr.c_vv[w, b]
            scr.f_ang[w, p] += scr.f_ang[w, b]
            scr.f_lin[w, p] += scr.f_lin[w, b]

        # mass matrix (CRBA, ancestor pairs only) and right-hand side
        for d in range(nv):
            b = model.dof_body[d]
            sa = scr.s_ang[w, d]
            sl = scr.s_lin[w, d]
            Fa = scr.c_ww[w, b] * sa + scr.c_wv[w, b] * sl
            Fl = wp.transpose(scr.c_wv[w, b]) * sa + scr.c_vv[w, b] * sl
            diag = wp.dot(sa, Fa) + wp.dot(sl, Fl) + model.dof_armature[d] + model.h * model.dof_damping[d]
            bias = wp.dot(sa, scr.f_ang[w, b]) + wp.dot(sl, scr.f_lin[w, b])
            force = tau_in[w, d] - bias - model.dof_damping[d] * qd_in[w, d]
            # the drive torque as applied (at the new velocity): drive_tau - drive_k * dqd
            dtau = dtype(0.0)
            dk = dtype(0.0)
            if d >= 6:
                qj = q_in[w, d + 1]
                vj = qd_in[w, d]
                j = model.dof_joint[d]
                if j >= 0:
                    ke = model.dof_stiffness[d]
                    kd = model.dof_drive_damping[d]
                    tnom = ke * (target_in[w, d] - qj - model.h * vj) - kd * vj
                    # the joint's limit bounds the norm of its drive torques (all its axes)
                    # (a constant range: unrolled, so the sum is differentiable as a chain of locals)
                    n2 = dtype(0.0)
                    e0 = model.body_dof_start[b]
                    ne = model.body_dof_count[b]
                    for k in range(3):
                        if k < ne:
                            e = e0 + k
                            te = model.dof_stiffness[e] * (target_in[w, e] - q_in[w, e + 1] - model.h * qd_in[w, e]) \
                                - model.dof_drive_damping[e] * qd_in[w, e]
                            n2 = n2 + te * te
                    # the limit scales the whole drive, spring and damper: a weaker servo, implicit
                    # like the unsaturated one (stable at the thesis' stiff gains)
                    alpha = clamp_scale_sq(n2, strength_in[w, j] * model.joint_max_force[j])
                    g = kd + model.h * ke
                    force = force + alpha * tnom
                    diag = diag + model.h * alpha * g
                    dtau = alpha * tnom
                    dk = alpha * g
                # soft limits
                elo = (model.dof_lower[d] - qj) / model.limit_width
                ehi = (qj - model.dof_upper[d]) / model.limit_width
                slo = sigmoid(elo)
                shi = sigmoid(ehi)
                sl2 = slo + shi
                force = force + model.limit_ke * model.limit_width * (softplus(elo) - softplus(ehi))
                force = force - (model.limit_kd + model.h * model.limit_ke) * sl2 * vj
                diag = diag + sl2 * (model.h * model.h * model.limit_ke + model.h * model.limit_kd)
            scr.hdiag[w, d] = diag
            scr.rhs[w, d] = model.h * force
            scr.drive_tau[w, d] = dtau
            scr.drive_k[w, d] = dk
            for t in range(model.dof_anc_start[d], model.dof_anc_start[d] + model.dof_anc_count[d]):
                i = model.dof_anc[t]
                scr.hoff[w, t] = wp.dot(scr.s_ang[w, i], Fa) + wp.dot(scr.s_lin[w, i], Fl)

    @wp.func
    def ltdl_solve(w: int, model: ModelData, scr: ScratchData, xvec: wp.array2d(dtype=dtype)):
        """x <- H^-1 x in place with the factors of stage_solve (H = L^T D L); not for Warp's
        autodiff (the solve's adjoint is solve_adjoint_kernel)"""
        nv = model.dof_body.shape[0]
        # L^T y = x (leaves to root)
        for kk in range(nv):
            k = nv - 1 - kk
            yk = xvec[w, k]
            for t in range(model.dof_anc_start[k], model.dof_anc_start[k] + model.dof_anc_count[k]):
                xvec[w, model.dof_anc[t]] -= scr.lmat[w, t] * yk
        for d in range(nv):
            xvec[w, d] = xvec[w, d] / scr.dvec[w, d]
        # L x = z (root to leaves)
        for d in range(nv):
            for t in range(model.dof_anc_start[d], model.dof_anc_start[d] + model.dof_anc_count[d]):
                xvec[w, d] -= scr.lmat[w, t] * xvec[w, model.dof_anc[t]]

    @wp.func
    def stage_solve(
        w: int,
        model: ModelData,
        scr: ScratchData,
    ):
        """LTDL factorisation of the (implicit) mass matrix in place, solve for the velocity change"""
        nv = model.dof_body.shape[0]
        # 7. LTDL factorisation (Featherstone): H = L^T D L, L unit lower, tree sparse
        for kk in range(nv):
            k = nv - 1 - kk
            dk = scr.hdiag[w, k]
            scr.dvec[w, k] = dk
            a0 = model.dof_anc_start[k]
            a1 = a0 + model.dof_anc_count[k]
            for t in range(a0, a1):
                i = model.dof_anc[t]
                a = scr.hoff[w, t] / dk
                scr.lmat[w, t] = a
                scr.hdiag[w, i] -= a * scr.hoff[w, t]
                # the ancestors of i are the tail of k's list: pair (i, anc[t2]) sits at base + t2
                base = model.dof_anc_start[i] - (t + 1)
                for t2 in range(t + 1, a1):
                    scr.hoff[w, base + t2] -= a * scr.hoff[w, t2]
        for d in range(nv):
            scr.dqd[w, d] = scr.rhs[w, d]
        ltdl_solve(w, model, scr, scr.dqd)


    @wp.func
    def stage_integrate(
        w: int,
        model: ModelData,
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        scr: ScratchData,
        q_out: wp.array2d(dtype=dtype),
        qd_out: wp.array2d(dtype=dtype),
    ):
        """semi-implicit Euler with the new velocities; the root quaternion by the exponential map"""
        nv = model.dof_body.shape[0]
        p0 = vec3(q_in[w, 0], q_in[w, 1], q_in[w, 2])
        r0 = wp.normalize(quat(q_in[w, 3], q_in[w, 4], q_in[w, 5], q_in[w, 6]))
        # 8. integrate
        for d in range(nv):
            qd_out[w, d] = qd_in[w, d] + scr.dqd[w, d]
        vn = vec3(qd_out[w, 0], qd_out[w, 1], qd_out[w, 2])
        wn = vec3(qd_out[w, 3], qd_out[w, 4], qd_out[w, 5])
        pn = p0 + vn * model.h
        rn = quat_exp_local(r0, wn, model.h)
        q_out[w, 0] = pn[0]
        q_out[w, 1] = pn[1]
        q_out[w, 2] = pn[2]
        q_out[w, 3] = rn[0]
        q_out[w, 4] = rn[1]
        q_out[w, 5] = rn[2]
        q_out[w, 6] = rn[3]
        for d in range(6, nv):
            q_out[w, d + 1] = q_in[w, d + 1] + model.h * qd_out[w, d]

    @wp.func
    def substep(
        w: int,
        model: ModelData,
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        target_in: wp.array2d(dtype=dtype),
        strength_in: wp.array2d(dtype=dtype),
        tau_in: wp.array2d(dtype=dtype),
        scale_in: wp.array2d(dtype=dtype),
        terrain_in: wp.array(dtype=int),
        scr: ScratchData,
        q_out: wp.array2d(dtype=dtype),
        qd_out: wp.array2d(dtype=dtype),
    ):
        """one substep of world w: (q_in, qd_in) -> (q_out, qd_out)"""
        stage_kinematics(w, model, q_in, qd_in, scr)
        stage_dynamics(w, model, q_in, qd_in, target_in, strength_in, tau_in, scale_in, terrain_in, scr)
        stage_solve(w, model, scr)
        stage_integrate(w, model, q_in, qd_in, scr, q_out, qd_out)

    @wp.kernel(enable_backward=False, module="unique", module_options=_OPTIONS)
    def step_kernel(
        model: ModelData,
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        target_in: wp.array2d(dtype=dtype),
        strength_in: wp.array2d(dtype=dtype),
        tau_in: wp.array2d(dtype=dtype),
        scale_in: wp.array2d(dtype=dtype),
        terrain_in: wp.array(dtype=int),
        scr: ScratchData,
        q_out: wp.array2d(dtype=dtype),
        qd_out: wp.array2d(dtype=dtype),
    ):
        w = wp.tid()
        substep(w, model, q_in, qd_in, target_in, strength_in, tau_in, scale_in, terrain_in, scr, q_out, qd_out)

    # the differentiable stages as kernels with the stages' bodies inlined (a kernel calling a
    # wp.func replays the function's forward once more in its adjoint: inlining saves ~35 %);
    # kinematics and dynamics in one kernel (one launch less per substep and its adjoint)
    ns = dict(wp=wp, dtype=dtype, vec3=vec3, quat=quat, mat33=mat33, ModelData=ModelData, ScratchData=ScratchData,
              softplus=softplus, sigmoid=sigmoid, clamp_scale_sq=clamp_scale_sq,
              quat_exp_local=quat_exp_local, terrain_contact=terrain_contact)
    kinematics_dynamics_kernel = _inline_kernel([stage_kinematics, stage_dynamics], ns, dtype)
    integrate_kernel = _inline_kernel([stage_integrate], ns, dtype)

    @wp.kernel(enable_backward=False, module="unique", module_options=_OPTIONS)
    def solve_kernel(model: ModelData, scr: ScratchData):
        """stage_solve alone; its adjoint is solve_adjoint_kernel (registered on the tape by hand)"""
        stage_solve(wp.tid(), model, scr)

    @wp.kernel(enable_backward=False, module="unique", module_options=_OPTIONS)
    def solve_adjoint_kernel(
        model: ModelData,
        scr: ScratchData,
        adj_dqd: wp.array2d(dtype=dtype),
        adj_rhs: wp.array2d(dtype=dtype),
        adj_hdiag: wp.array2d(dtype=dtype),
        adj_hoff: wp.array2d(dtype=dtype),
        ybuf: wp.array2d(dtype=dtype),
    ):
        """adjoint of x = H^-1 b with H = L^T D L: y = H^-1 adj_x, adj_b += y, adj_H -= y x^T
        (symmetric: an off-diagonal pair gets both products)"""
        w = wp.tid()
        nv = model.dof_body.shape[0]
        for d in range(nv):
            ybuf[w, d] = adj_dqd[w, d]
        ltdl_solve(w, model, scr, ybuf)
        for d in range(nv):
            xd = scr.dqd[w, d]
            yd = ybuf[w, d]
            adj_rhs[w, d] += yd
            adj_hdiag[w, d] -= yd * xd
            for t in range(model.dof_anc_start[d], model.dof_anc_start[d] + model.dof_anc_count[d]):
                i = model.dof_anc[t]
                adj_hoff[w, t] -= yd * scr.dqd[w, i] + ybuf[w, i] * xd

    @wp.func
    def applied_drive(w: int, model: ModelData, scr: ScratchData, d: int):
        """dof d's drive torque as the substep applied it (at the new velocity) [N m]"""
        return scr.drive_tau[w, d] - scr.drive_k[w, d] * scr.dqd[w, d]

    @wp.func
    def accumulate_effort(
        w: int,
        model: ModelData,
        strength_in: wp.array2d(dtype=dtype),
        scr: ScratchData,
        qd_new: wp.array2d(dtype=dtype),
        effort_out: wp.array2d(dtype=dtype),
    ):
        """one substep's drive torques (as applied: at the new velocity) into the effort sums"""
        nv = model.dof_body.shape[0]
        nj = model.joint_body.shape[0]
        h = model.h
        base0 = 3 * nv
        for d in range(nv):
            t = applied_drive(w, model, scr, d)
            effort_out[w, d] += t * h
            effort_out[w, nv + d] += t * t * h
            effort_out[w, 2 * nv + d] = wp.max(effort_out[w, 2 * nv + d], wp.abs(t))
        for j in range(nj):
            b = model.joint_body[j]
            e0 = model.body_dof_start[b]
            n2 = dtype(0.0)
            c2 = dtype(0.0)
            power = dtype(0.0)
            for e in range(e0, e0 + model.body_dof_count[b]):
                t = applied_drive(w, model, scr, e)
                n2 += t * t
                c2 += scr.drive_tau[w, e] * scr.drive_tau[w, e]
                power += t * qd_new[w, e]
            n = wp.sqrt(n2)
            effort_out[w, base0 + 4 * nj + j] = wp.max(effort_out[w, base0 + 4 * nj + j], wp.sqrt(c2))
            base = base0
            effort_out[w, base + j] += wp.abs(power) * h
            effort_out[w, base + nj + j] = wp.max(effort_out[w, base + nj + j], n)
            fm = strength_in[w, j] * model.joint_max_force[j]
            if fm > dtype(0.0) and n >= dtype(0.95) * fm:
                effort_out[w, base + 2 * nj + j] += h
            effort_out[w, base + 3 * nj + j] += n2 * h
        effort_out[w, base0 + 5 * nj] += h

    @wp.kernel(enable_backward=False, module="unique", module_options=_OPTIONS)
    def multi_step_kernel(
        model: ModelData,
        q_in: wp.array2d(dtype=dtype),
        qd_in: wp.array2d(dtype=dtype),
        target_in: wp.array2d(dtype=dtype),
        strength_in: wp.array2d(dtype=dtype),
        tau_in: wp.array2d(dtype=dtype),
        scale_in: wp.array2d(dtype=dtype),
        terrain_in: wp.array(dtype=int),
        scr: ScratchData,
        q_out: wp.array2d(dtype=dtype),
        qd_out: wp.array2d(dtype=dtype),
        q_tmp: wp.array2d(dtype=dtype),
        qd_tmp: wp.array2d(dtype=dtype),
        substeps: int,
        effort_out: wp.array2d(dtype=dtype),
        record: int,
    ):
        """``substeps`` substeps with one control, not differentiable (one launch per control step);
        with ``record`` the drives' effort is accumulated into ``effort_out`` (see EFFORT_FIELDS)"""
        w = wp.tid()
        for i in range(q_in.shape[1]):
            q_tmp[w, i] = q_in[w, i]
        for i in range(qd_in.shape[1]):
            qd_tmp[w, i] = qd_in[w, i]
        for s in range(substeps):
            if s % 2 == 0:
                substep(w, model, q_tmp, qd_tmp, target_in, strength_in, tau_in, scale_in, terrain_in, scr, q_out,
                        qd_out)
                if record != 0:
                    accumulate_effort(w, model, strength_in, scr, qd_out, effort_out)
            else:
                substep(w, model, q_out, qd_out, target_in, strength_in, tau_in, scale_in, terrain_in, scr, q_tmp,
                        qd_tmp)
                if record != 0:
                    accumulate_effort(w, model, strength_in, scr, qd_tmp, effort_out)
        if substeps % 2 == 0:
            for i in range(q_in.shape[1]):
                q_out[w, i] = q_tmp[w, i]
            for i in range(qd_in.shape[1]):
                qd_out[w, i] = qd_tmp[w, i]

    return SimpleNamespace(
        layout=layout, dtype=dtype, vec3=vec3, vec4=vec4, quat=quat, mat33=mat33, step=step_kernel,
        multi_step=multi_step_kernel,
        kinematics_dynamics=kinematics_dynamics_kernel, solve=solve_kernel,
        solve_adjoint=solve_adjoint_kernel, integrate=integrate_kernel,
        ModelData=ModelData, ScratchData=ScratchData, accumulate_effort=accumulate_effort,
        softplus=softplus, sigmoid=sigmoid, quat_exp_local=quat_exp_local,
    )
