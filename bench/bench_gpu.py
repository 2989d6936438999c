"""GPU scaling of the simulator: substeps per second of the walker against the world count,
for both scratch layouts (world_major: the CPU's; world_minor: coalesced for GPUs), forward
(``Simulator.simulate``) and forward+backward (a taped ``Rollout`` and ``tape.backward``).

    python bench/bench_gpu.py --device cuda:0 --worlds 1024 4096 16384 65536 --format json

MuJoCo is not run here (see ``diffwalk bench sim`` for the side-by-side CPU comparison).
"""

import argparse
import json
import statistics
import sys
import time

import warp as wp

from diffwalk.bench import Scenario, WarpBench, _interleave
from diffwalk.character import load_character


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    p.add_argument("--layouts", nargs="+", default=["world_major", "world_minor"])
    p.add_argument("--steps", type=int, default=10, help="control steps per forward measurement")
    p.add_argument("--grad-steps", type=int, default=2, help="control steps per forward+backward measurement")
    p.add_argument("--grad-max-worlds", type=int, default=16384, help="largest world count for forward+backward")
    p.add_argument("--min-time", type=float, default=0.5)
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.add_argument("--fast-math", action="store_true", help="compile the simulator's kernels with CUDA fast math")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    art = load_character("walker")
    rows = []
    for layout in a.layouts:
        wb = WarpBench(art, a.device, layout=layout)
        if a.fast_math:
            for k in vars(wb.model.kernels).values():
                if isinstance(k, wp.Kernel):
                    k.module.options["fast_math"] = True
                    k.module.mark_modified()
        warm = wb.warmup(8)
        for W in a.worlds:
            sc = Scenario(art, W, a.steps, 8, 0)
            timers = {"simulate": wb.simulate_timer(sc)}
            if W <= a.grad_max_worlds:
                timers["grad"] = wb.grad_timer(Scenario(art, W, a.grad_steps, 8, 0))
            runs = _interleave(timers, a.min_time, 50, 2)
            row = {"device": str(wb.device), "layout": layout, "worlds": W, "warmup_s": round(warm, 1),
                   "fast_math": bool(a.fast_math),
                   "warp_substeps_per_s": sc.total_substeps / statistics.median(runs["simulate"])}
            if "grad" in runs:
                n = W * a.grad_steps * 8
                t_f = statistics.median(r[0] for r in runs["grad"])
                t_fb = statistics.median(r[1] for r in runs["grad"])
                row.update(warp_step_substeps_per_s=n / t_f, warp_grad_substeps_per_s=n / t_fb,
                           grad_over_forward=t_fb / t_f)
            rows.append(row)
            print(json.dumps(row) if a.format == "text" else "", file=sys.stderr, flush=True)
    if a.format == "json":
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            print(f"{r['layout']:12s} {r['worlds']:7d} worlds: simulate {r['warp_substeps_per_s']:12,.0f}/s"
                  + (f"  fwd+bwd {r['warp_grad_substeps_per_s']:12,.0f}/s  (x{r['grad_over_forward']:.2f})"
                     if "grad_over_forward" in r else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
