"""Samples per second of the simulator paths that ``diffwalk imitate`` uses.

    python -m diffwalk.learn.speed [--worlds 32 64 128] [--threads 2] [--repeats 3]

For each world count, in environment steps (decisions of one world = 5 physics steps of 8
substeps) per second of wall time, the median of ``--repeats`` timings:

- ``nograd``: ``DecisionSim.step_nograd`` (``Simulator.simulate``), the PPO / evaluation path;
- ``taped_forward``: the differentiable step's forward pass (recorded on Warp tapes);
- ``forward_backward``: forward and backward of the differentiable step (a loss on the final
  state), the simulator's share of a gradient iteration;
- ``train_iteration``: a whole gradient-method window (policy, observations, kinematics, loss,
  backward through everything, Adam), per decision of every world;
- ``vec_env``: ``ImitationVectorEnv.step`` with random actions (observations, DeepMimic reward,
  resets included), the PPO baseline's environment.

The CPU is shared with whatever else runs; the numbers say what this machine gave at the time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch


def measure(worlds=(32, 64, 128), threads: int = 2, repeats: int = 3, decisions: int = 8) -> dict:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from ..character import load_character
    from ..envs.imitation import ImitationEnv
    from ..envs.vec_env import ImitationVectorEnv
    from .config import EnvConfig
    from .reference import load_reference
    from .playback import make_playback
    from .policy import MLPPolicy
    from .train import train

    torch.set_num_threads(1)
    art = load_character("walker")
    ref, _ = load_reference("mocap/walk.bvh", art)
    pb = make_playback(ref, art, episode="loop")
    cfg = EnvConfig(sim_threads=threads)
    out = {"threads": threads, "decisions_per_timing": decisions, "worlds": {}}
    for W in worlds:
        env = ImitationEnv(art, pb, cfg, worlds=W, seed=0)
        sim = env.sim
        q, qd = env.q.clone(), env.qd.clone()
        tg, st = env.actions_to_control(torch.zeros(W, art.action_size))
        res: dict[str, list[float]] = {k: [] for k in ("nograd", "taped_forward", "forward_backward",
                                                       "train_iteration", "vec_env")}
        pol = MLPPolicy(env.observation_size, env.action_size)
        venv = ImitationVectorEnv(ImitationEnv(art, pb, cfg, worlds=W, seed=0))
        venv.reset(seed=0)
        for r in range(repeats + 1):  # the first round warms up
            t0 = time.perf_counter()
            with torch.no_grad():
                a, b = q, qd
                for _ in range(decisions):
                    a, b = sim.step_nograd(a, b, tg, st)
            t1 = time.perf_counter()
            tgr = tg.clone().requires_grad_(True)
            a, b = q, qd
            for _ in range(decisions):
                a, b = sim.step(a, b, tgr, st)
            t2 = time.perf_counter()
            (a.sum() + b.sum()).backward()
            t3 = time.perf_counter()
            env.reset(torch.ones(W, dtype=torch.bool))
            t4 = time.perf_counter()
            train(env, policy=pol, horizon=decisions, max_env_steps=W * decisions, eval_fn=None, log=lambda s: None)
            t5 = time.perf_counter()
            acts = np.random.default_rng(r).uniform(-0.2, 0.2, size=(decisions, W, art.action_size)).astype(np.float32)
            t6 = time.perf_counter()
            for k in range(decisions):
                venv.step(acts[k])
            t7 = time.perf_counter()
            if r == 0:
                continue
            n = W * decisions
            res["nograd"].append(n / (t1 - t0))
            res["taped_forward"].append(n / (t2 - t1))
            res["forward_backward"].append(n / (t3 - t1))
            res["train_iteration"].append(n / (t5 - t4))
            res["vec_env"].append(n / (t7 - t6))
        out["worlds"][W] = {k: round(statistics.median(v), 1) for k, v in res.items()}
        env.close()
        venv.close()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, nargs="+", default=[32, 64, 128])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(json.dumps(measure(tuple(args.worlds), args.threads, args.repeats), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
