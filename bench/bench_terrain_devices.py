"""The terrain contact on two devices: the same walker worlds on generated rough terrains (one
terrain per world, ``TerrainSet``), simulated on the CPU and on a GPU with the same drive
targets; prints the largest state difference between the devices (float64, after each
horizon), the gradient of a taped rollout on each device and their cosine, and the substeps
per second of each with their ratio (the GPU's over the CPU's, measured in this run).

    python bench/bench_terrain_devices.py --device cuda:0 [--worlds 64 4096] [--format json]
"""

import argparse
import json
import sys
import time

import numpy as np
import warp as wp

from diffwalk.character import load_character
from diffwalk.sim import Model, Simulator, Tape
from diffwalk.sim.rollout import Rollout
from diffwalk.sim.terrain import Terrain, TerrainSet, place_on


def _terrains(n: int):
    return [Terrain.generate(slope_deg=6.0, rough_m=0.03, steps_m=0.05, feature_m=0.4, seed=i, size_m=(6.0, 6.0),
                             origin_m=(-3.0, -3.0), pixel_m=0.05, flat_start_m=-10.0) for i in range(n)]


def _start(art, terrains, W, seed):
    rng = np.random.default_rng(seed)
    q = np.stack([place_on(terrains[w % len(terrains)], art, art.rest_q(), clearance=0.0005) for w in range(W)])
    q[:, 7:] += rng.uniform(-0.05, 0.05, size=q[:, 7:].shape)
    targets = rng.uniform(-0.3, 0.3, size=(W, art.dof_count))
    targets[:, :6] = 0.0
    return q, targets


def forward(art, terrains, device, W, control_steps, seed=0, dtype="float64"):
    """(final q, substeps per second) of W worlds, 8 substeps of 1/600 s per control step"""
    with wp.ScopedDevice(device):
        m = Model(art, dtype=dtype, terrain=TerrainSet(terrains))
        sim = Simulator(m)
        q, targets = _start(art, terrains, W, seed)
        a, b, c = m.state(W), m.state(W), m.control(W)
        c.target.assign(targets)
        c.terrain.assign(np.arange(W, dtype=np.int32) % len(terrains))
        a.q.assign(q)
        sim.simulate(a, b, c, 1 / 600, 8)  # compile and warm up
        a.q.assign(q)
        a.qd.zero_()
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        for _ in range(control_steps):
            sim.simulate(a, b, c, 1 / 600, 8)
            a, b = b, a
        wp.synchronize_device(device)
        dt = time.perf_counter() - t0
        return a.q.numpy().copy(), W * control_steps * 8 / dt


def gradient(art, terrains, device, W, control_steps, seed=0):
    """d(sum of root heights after the rollout) / d(initial q), float64, on ``device``"""
    with wp.ScopedDevice(device):
        m = Model(art, dtype="float64", requires_grad=True, terrain=TerrainSet(terrains))
        sim = Simulator(m)
        q, targets = _start(art, terrains, W, seed)
        ro = Rollout(sim, W, control_steps, 8, 1 / 75)
        ro.initial.q.assign(q)
        for x in ro.controls:
            x.target.assign(targets)
            x.terrain.assign(np.arange(W, dtype=np.int32) % len(terrains))
        tape = Tape()
        with tape:
            ro.run()
        seed_grad = np.zeros((W, m.coord_count))
        seed_grad[:, 2] = 1.0
        tape.backward(grads={ro.final.q: wp.array(seed_grad, dtype=wp.float64)})
        return ro.initial.q.grad.numpy().copy()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--worlds", type=int, nargs="+", default=[64, 4096])
    p.add_argument("--steps", type=int, default=60, help="control steps (8 substeps of 1/600 s each)")
    p.add_argument("--terrains", type=int, default=8)
    p.add_argument("--grad-worlds", type=int, default=8)
    p.add_argument("--grad-steps", type=int, default=20)
    p.add_argument("--format", choices=("text", "json"), default="text")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    art = load_character("walker")
    terrains = _terrains(a.terrains)
    rows = []
    for W in a.worlds:
        q_cpu, sps_cpu = forward(art, terrains, "cpu", W, a.steps)
        q_dev, sps_dev = forward(art, terrains, a.device, W, a.steps)
        _, sps32_dev = forward(art, terrains, a.device, W, a.steps, dtype="float32")
        rows.append({"worlds": W, "control_steps": a.steps, "max_abs_q_difference": float(np.abs(q_cpu - q_dev).max()),
                     "cpu_substeps_per_s": sps_cpu, "device_substeps_per_s": sps_dev,
                     "device_float32_substeps_per_s": sps32_dev, "device_over_cpu": sps_dev / sps_cpu,
                     "finite": bool(np.isfinite(q_dev).all())})
    g_cpu = gradient(art, terrains, "cpu", a.grad_worlds, a.grad_steps)
    g_dev = gradient(art, terrains, a.device, a.grad_worlds, a.grad_steps)
    cos = float(np.sum(g_cpu * g_dev) / (np.linalg.norm(g_cpu) * np.linalg.norm(g_dev)))
    out = {"device": str(wp.get_device(a.device)), "rows": rows,
           "gradient": {"worlds": a.grad_worlds, "control_steps": a.grad_steps, "cosine_cpu_device": cos,
                        "max_abs_difference": float(np.abs(g_cpu - g_dev).max()),
                        "norm": float(np.linalg.norm(g_cpu))}}
    if a.format == "json":
        print(json.dumps(out, indent=1))
    else:
        for r in rows:
            print(f"{r['worlds']:6d} worlds: max |q_cpu - q_dev| {r['max_abs_q_difference']:.2e}; substeps/s cpu "
                  f"{r['cpu_substeps_per_s']:.3g}, {out['device']} {r['device_substeps_per_s']:.3g} (float32 "
                  f"{r['device_float32_substeps_per_s']:.3g}): {r['device_over_cpu']:.1f}x")
        g = out["gradient"]
        print(f"gradient over {g['control_steps']} control steps: cosine cpu/{out['device']} {g['cosine_cpu_device']:.12f}, "
              f"max difference {g['max_abs_difference']:.2e} (norm {g['norm']:.3g})")
    return 0 if all(r["finite"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
