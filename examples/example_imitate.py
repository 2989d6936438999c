"""Imitate a walk clip with gradients through the simulator, from Python.

    python examples/example_imitate.py                 # about 10 minutes on two CPU cores
    python examples/example_imitate.py --test          # a few iterations, checks the result

The walker tracks ``mocap/walk.bvh`` (retargeted with ``diffwalk.motion.retarget``, looped at
the physics rate): a torch MLP policy outputs PD-target residuals around the reference pose and
is trained with analytic gradients through 8-decision windows of the Warp simulator
(``diffwalk.learn.train``), with demonstration replay and reference state initialisation.
``diffwalk imitate`` does the same with every output of a run directory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from diffwalk.learn.config import LossConfig


class Example:
    def __init__(self, clip: str, steps: int, worlds: int, seed: int = 0):
        from diffwalk.character import load_character
        from diffwalk.envs.imitation import ImitationEnv
        from diffwalk.learn.config import EnvConfig, PolicyConfig
        from diffwalk.learn.reference import load_reference
        from diffwalk.learn.playback import make_playback
        from diffwalk.learn.policy import MLPPolicy

        torch.manual_seed(seed)
        torch.set_num_threads(1)
        self.art = load_character("walker")
        ref, _ = load_reference(clip, self.art)
        self.playback = make_playback(ref, self.art)
        self.env_cfg = EnvConfig()
        self.env = ImitationEnv(self.art, self.playback, self.env_cfg, LossConfig(), worlds=worlds, seed=seed)
        self.env_cfg = self.env.cfg  # the rates resolved for the character
        self.policy = MLPPolicy(self.env.observation_size, self.env.action_size, PolicyConfig())
        self.steps = steps
        self.metrics: dict = {}

    def step(self):
        from diffwalk.learn.train import train

        def progress(step, m):
            if m["time/iteration"] % 10 == 0:
                print(f"{step:8d} env steps  pose error {m['train/pose_error_m']:.3f} m  "
                      f"{m['time/env_steps_per_second']:.0f} steps/s", flush=True)

        train(self.env, policy=self.policy, horizon=8, max_env_steps=self.steps, progress_fn=progress)

    def render(self, path: Path):
        from diffwalk.evaluation.evaluate import test_rollouts
        from diffwalk.learn.config import EvalConfig
        from diffwalk.learn.plots import preview

        test, traj = test_rollouts(self.policy, self.art, self.playback, self.env_cfg, LossConfig(),
                                   EvalConfig(seconds=4.0, starts=4))
        self.metrics = {"pose_error_m": test["pose_error_m"]["mean"], "root_error_mean_m":
                        test["root_error_mean_m"]["mean"], "starts_without_fall": test["worlds_without_fall"]}
        preview(self.art, traj["q"], traj["q_ref"], path)
        print({k: round(v, 4) if isinstance(v, float) else v for k, v in self.metrics.items()})

    def test_final(self):
        assert torch.isfinite(torch.tensor(self.metrics["pose_error_m"]))
        assert 0.0 <= self.metrics["pose_error_m"] < 1.0
        assert all(torch.isfinite(p).all() for p in self.policy.parameters())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--test", action="store_true", help="a few iterations and checks")
    ap.add_argument("--clip", default=str(Path(__file__).resolve().parents[1] / "mocap" / "walk.bvh"))
    ap.add_argument("--out", default="example_imitate.png")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    ex = Example(args.clip, steps=64 if args.test else 150_000, worlds=8 if args.test else 64)
    ex.step()
    ex.render(Path(args.out))
    ex.test_final()
    return 0


if __name__ == "__main__":
    sys.exit(main())
