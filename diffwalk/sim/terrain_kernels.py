"""Warp functions of the terrain contact, made once per scalar type (``make_terrain_funcs``)
and called from the step kernels' contact stage (``kernels.py``, section 3) when the model
has a terrain (``ModelData.terrain_count > 0``; without one the kernels run the plane z = 0's
code unchanged).

Height: bicubic Catmull-Rom over a terrain's padded grid (``terrain.TerrainSet``), the
coordinates clamped to the grid (level ground outside it). Returned with its slopes, which
give the upward normal ``n = (-h_x, -h_y, 1) / |.|``.

Contact law (the plane's, turned to the local normal): the gap of a contact sphere is its
centre's height above the ground under it times ``n_z``, the distance to the tangent plane
there (exact on planes), the depth ``radius - gap``; the normal force is the same softplus
spring with Hunt-Crossley damping on the normal velocity ``u . n``, along ``n``; friction is
regularised Coulomb in the tangent plane; the implicit velocity Jacobian is
``h (c_t (I - n n^T) + c_n n n^T)``: the plane's diagonal, turned. On a flat grid every term is
the plane's (n = (0, 0, 1)): the forces are the same numbers.
"""


import functools
from types import SimpleNamespace

import warp as wp


@functools.cache
def make_terrain_funcs(dtype):
    vec3 = wp.types.vector(3, dtype)
    vec4 = wp.types.vector(4, dtype)
    mat33 = wp.types.matrix((3, 3), dtype)

    @wp.func
    def cr_weights(t: dtype):
        """Catmull-Rom weights of the samples p-1, p0, p1, p2 at t in [0, 1]"""
        t2 = t * t
        t3 = t2 * t
        half = dtype(0.5)
        return vec4(half * (-t + dtype(2.0) * t2 - t3), half * (dtype(2.0) - dtype(5.0) * t2 + dtype(3.0) * t3),
                    half * (t + dtype(4.0) * t2 - dtype(3.0) * t3), half * (t3 - t2))

    @wp.func
    def cr_slopes(t: dtype):
        """d/dt of cr_weights"""
        t2 = t * t
        half = dtype(0.5)
        return vec4(half * (dtype(-1.0) + dtype(4.0) * t - dtype(3.0) * t2), half * (dtype(9.0) * t2 - dtype(10.0) * t),
                    half * (dtype(1.0) + dtype(8.0) * t - dtype(9.0) * t2), half * (dtype(3.0) * t2 - dtype(2.0) * t))

    @wp.func
    def row4(hs: wp.array(dtype=dtype), k: int, wt: vec4):
        return wt[0] * hs[k] + wt[1] * hs[k + 1] + wt[2] * hs[k + 2] + wt[3] * hs[k + 3]

    @wp.func
    def grid_axis(u: dtype, n: int):
        """cell index, local coordinate in [0, 1] and 1 inside the grid (0 outside) of a grid coordinate"""
        hi = dtype(n - 1)
        inside = dtype(1.0)
        if u < dtype(0.0) or u > hi:
            inside = dtype(0.0)
        uc = wp.clamp(u, dtype(0.0), hi)
        i = wp.clamp(int(uc), 0, n - 2)
        return i, uc - dtype(i), inside

    @wp.func
    def terrain_sample(hs: wp.array(dtype=dtype), start: int, nx: int, ny: int, geo: vec4, x: dtype, y: dtype):
        """(height [m], dh/dx, dh/dy) of the terrain at (x, y)"""
        i, tx, inx = grid_axis((x - geo[0]) * geo[2], nx)
        j, ty, iny = grid_axis((y - geo[1]) * geo[3], ny)
        stride = nx + 2
        k = start + j * stride + i  # padded sample (i - 1, j - 1): the stencil's corner
        wx = cr_weights(tx)
        dwx = cr_slopes(tx)
        wy = cr_weights(ty)
        dwy = cr_slopes(ty)
        r0 = row4(hs, k, wx)
        r1 = row4(hs, k + stride, wx)
        r2 = row4(hs, k + 2 * stride, wx)
        r3 = row4(hs, k + 3 * stride, wx)
        d0 = row4(hs, k, dwx)
        d1 = row4(hs, k + stride, dwx)
        d2 = row4(hs, k + 2 * stride, dwx)
        d3 = row4(hs, k + 3 * stride, dwx)
        h = wy[0] * r0 + wy[1] * r1 + wy[2] * r2 + wy[3] * r3
        hx = (wy[0] * d0 + wy[1] * d1 + wy[2] * d2 + wy[3] * d3) * geo[2] * inx
        hy = (dwy[0] * r0 + dwy[1] * r1 + dwy[2] * r2 + dwy[3] * r3) * geo[3] * iny
        return vec3(h, hx, hy)

    @wp.func
    def softplus_t(x: dtype):
        if x > dtype(0.0):
            return x + wp.log(dtype(1.0) + wp.exp(-x))
        return wp.log(dtype(1.0) + wp.exp(x))

    @wp.func
    def sigmoid_t(x: dtype):
        if x > dtype(0.0):
            return dtype(1.0) / (dtype(1.0) + wp.exp(-x))
        e = wp.exp(x)
        return e / (dtype(1.0) + e)

    @wp.func
    def terrain_contact(hs: wp.array(dtype=dtype), start: int, nx: int, ny: int, geo: vec4, top: dtype,
                        xw: vec3, uc: vec3, radius: dtype, ke: dtype, width: dtype, vd: dtype, mu: dtype,
                        eps: dtype, h: dtype):
        """contact force [N] (world) on a sphere at xw moving at uc, and h times its implicit
        velocity Jacobian -df/du (world, symmetric); zeros farther than 25 softplus widths"""
        f = vec3(dtype(0.0), dtype(0.0), dtype(0.0))
        C = mat33(dtype(0.0))
        far = -dtype(25.0) * width
        if xw[2] - radius - top > -far:
            return f, C
        g = terrain_sample(hs, start, nx, ny, geo, xw[0], xw[1])
        norm = wp.sqrt(dtype(1.0) + g[1] * g[1] + g[2] * g[2])
        n = vec3(-g[1] / norm, -g[2] / norm, dtype(1.0) / norm)
        depth = radius - (xw[2] - g[0]) / norm
        if depth < far:
            return f, C
        x = depth / width
        fs = ke * width * softplus_t(x)
        dfs = ke * sigmoid_t(x)
        beta = dtype(10.0)
        un = wp.dot(uc, n)
        gz = dtype(1.0) - un / vd
        damp = softplus_t(beta * gz) / beta
        fn = fs * damp
        kn = dfs * damp
        cn = fs * sigmoid_t(beta * gz) / vd + h * kn
        ut = uc - n * un
        ct = mu * fn / wp.sqrt(wp.dot(ut, ut) + eps * eps)
        # normal force predicted at the end of the step (-h kn u_n), friction with the current one
        f = n * (fn - h * kn * un) - ut * ct
        nn = wp.outer(n, n)
        C = (wp.identity(n=3, dtype=dtype) - nn) * (ct * h) + nn * (cn * h)
        return f, C

    return SimpleNamespace(terrain_sample=terrain_sample, terrain_contact=terrain_contact, vec4=vec4)
