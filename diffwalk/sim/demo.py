"""``diffwalk demo``: the character stands on its drives, then its drives go limp and it falls.

Writes into the run directory: ``motion.bvh`` (the simulated motion on the character's
skeleton, opens in Blender), ``frames.png`` (a filmstrip), ``metrics.json``.
"""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from ..character import load_character
from ..rundir import make_run_dir, write_json
from .export import clip_from_trajectory
from .model import Model, Simulator
from .rollout import PHYSICS_HZ


def add_arguments(parser) -> None:
    parser.add_argument("--character", default="walker", help="built-in name or character file (default walker)")
    parser.add_argument("--stand", type=float, default=2.0, help="seconds standing on full-strength drives")
    parser.add_argument("--fall", type=float, default=2.0, help="seconds after the drives go limp")
    parser.add_argument("--substeps", type=int, default=8, help="physics substeps per control step (8: 1/600 s)")
    parser.add_argument("--out", default=None, help="run directory (default runs/demo-<time>)")
    parser.add_argument("--overwrite", action="store_true", help="replace files in an existing --out")


def run(args) -> int:
    from ..motion.bvh import write_bvh
    from ..render import render_frames

    art = load_character(args.character)
    out = make_run_dir(args.out, "demo", args.overwrite)
    model = Model(art)
    sim = Simulator(model)
    a, b, c = model.state(1), model.state(1), model.control(1)
    steps_stand = int(round(args.stand * PHYSICS_HZ))
    steps = steps_stand + int(round(args.fall * PHYSICS_HZ))
    h = 1.0 / PHYSICS_HZ / args.substeps
    qs = [a.q.numpy()[0].copy()]
    t0 = time.perf_counter()
    for t in tqdm(range(steps), desc="simulating", unit="step", leave=False):
        if t == steps_stand:
            c.strength.fill_(0.0)
        sim.simulate(a, b, c, h, args.substeps)
        a, b = b, a
        qs.append(a.q.numpy()[0].copy())
    seconds = time.perf_counter() - t0
    qs = np.array(qs)
    write_bvh(clip_from_trajectory(art, qs, PHYSICS_HZ, source=f"diffwalk demo {art.name}"), out / "motion.bvh")
    picks = np.linspace(0, len(qs) - 1, 5).astype(int)
    render_frames(art, qs[picks], out / "frames.png", titles=[f"t = {i / PHYSICS_HZ:.1f} s" for i in picks])
    metrics = {
        "character": art.name,
        "physics_hz": PHYSICS_HZ,
        "substeps": args.substeps,
        "standing_drift_m": float(np.linalg.norm(qs[steps_stand, :2] - qs[0, :2])),
        "root_height_standing_m": float(qs[steps_stand, 2]),
        "root_height_end_m": float(qs[-1, 2]),
        "wall_seconds": round(seconds, 3),
        "substeps_per_second": round(steps * args.substeps / seconds, 1),
    }
    write_json(out / "metrics.json", metrics)
    print(f"{out}: motion.bvh, frames.png, metrics.json")
    print(f"stood {args.stand:g} s (drift {metrics['standing_drift_m'] * 100:.2f} cm, root at "
          f"{metrics['root_height_standing_m']:.3f} m), fell to {metrics['root_height_end_m']:.3f} m")
    return 0
