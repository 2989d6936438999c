"""Write a heightmap as an OpenEXR file the way another program would: numpy and the OpenEXR
package only (no diffwalk), one FLOAT channel ``Y`` of heights in metres, image row 0 the
largest y, no diffwalk attributes (the pixel size and origin are given when the file is used).

    python examples/write_heightmap_exr.py heights.exr [--seed 0]
    diffwalk evaluate RUN --terrain '{exr: heights.exr, pixel_size_m: 0.05, origin_m: [-5, -5]}'

The ground: level for 2 m, then rolling hills (two sines along x, slopes up to 10 degrees),
a 5 cm rise or drop every 1.2 m (each edge a 10 cm ramp) and rough noise of +-3 cm (random
values on a 0.4 m lattice, interpolated bicubically), over 50 m x 10 m at 5 cm pixels.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

PIXEL = 0.05
ORIGIN = (-5.0, -5.0)
SIZE = (50.0, 10.0)


def heights(seed: int = 0) -> np.ndarray:
    """(ny, nx) heights [m], row j at y = ORIGIN[1] + j PIXEL, column i at x = ORIGIN[0] + i PIXEL"""
    rng = np.random.default_rng(seed)
    nx, ny = int(SIZE[0] / PIXEL) + 1, int(SIZE[1] / PIXEL) + 1
    x = ORIGIN[0] + PIXEL * np.arange(nx)
    y = ORIGIN[1] + PIXEL * np.arange(ny)
    s = np.clip(x - 2.0, 0.0, None)                       # level up to x = 2 m
    ramp = np.clip(s / 2.0, 0.0, 1.0)                     # features fade in over 2 m
    # hills: a + b with slopes a' + b' <= tan(10 deg)
    k1, k2 = 2 * math.pi / 7.0, 2 * math.pi / 3.1
    t = math.tan(math.radians(10.0))
    a1, a2 = 0.6 * t / k1, 0.4 * t / k2
    hills = a1 * np.sin(k1 * s + rng.uniform(0, 2 * math.pi)) + a2 * np.sin(k2 * s + rng.uniform(0, 2 * math.pi))
    hills -= hills[0]
    # steps: +-5 cm every 1.2 m, each a smoothstep ramp of 10 cm
    n_steps = int(s.max() / 1.2) + 1
    signs = rng.choice([-1.0, 1.0], n_steps)
    steps = np.zeros_like(s)
    for i in range(1, n_steps):
        u = np.clip((s - 1.2 * i) / 0.1 + 0.5, 0.0, 1.0)
        steps += signs[i] * 0.05 * u * u * (3 - 2 * u)
    profile = ramp * hills + steps * (s > 0)
    # rough: a 0.4 m lattice of uniform noise, bicubic (Catmull-Rom) between lattice points
    lat = 0.4
    gx, gy = int(SIZE[0] / lat) + 4, int(SIZE[1] / lat) + 4
    g = rng.uniform(-1.0, 1.0, (gy, gx))

    def cubic(g, u, axis):
        i = np.floor(u).astype(int)
        f = u - i
        w = [(-f + 2 * f * f - f ** 3) / 2, (2 - 5 * f * f + 3 * f ** 3) / 2,
             (f + 4 * f * f - 3 * f ** 3) / 2, (-f * f + f ** 3) / 2]
        out = 0
        for k in range(4):
            idx = np.clip(i + k, 0, g.shape[axis] - 1)
            out = out + np.take(g, idx, axis=axis) * (w[k][None, :] if axis == 1 else w[k][:, None])
        return out

    r = cubic(cubic(g, (x - ORIGIN[0]) / lat, 1), (y - ORIGIN[1]) / lat, 0)
    r *= 0.03 / max(np.abs(r).max(), 1e-9)
    rough = r * ramp[None, :]
    return profile[None, :] + rough


def write(path: str, h: np.ndarray) -> None:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    image = np.ascontiguousarray(h[::-1], dtype=np.float32)  # image row 0: the largest y
    with OpenEXR.File(header, {"Y": image}) as f:
        f.write(path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="the EXR file to write")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    h = heights(a.seed)
    write(a.out, h)
    dz = np.degrees(np.arctan(np.abs(np.diff(h, axis=1)).max() / PIXEL))
    print(f"wrote {a.out}: {h.shape[1]} x {h.shape[0]} pixels of {PIXEL} m, origin {ORIGIN}, "
          f"heights {h.min():+.3f}..{h.max():+.3f} m (steepest pixel {dz:.0f} deg)")


if __name__ == "__main__":
    main()
