"""`diffwalk evaluate RUN [--quick] [--no-mujoco] [--no-robustness] [--terrain SPEC] [--out DIR] [--format text|json]`

Tests the controller of a ``diffwalk imitate`` run directory (its ``policy.pt``, or the PPO
baseline's ``ppo_policy.pt`` with ``--method ppo``) the way a user would check it:

- the test rollouts: 16 phase starts x 20 s: posture, the global path, effort per joint;
- DeepMimic's push protocol: a force on the pelvis for 0.2 s at random phases, raised in 10 N
  steps until a fall within 5 s, forward, backward, left and right;
- noise on the actions and the observations, the ground's stiffness, damping and friction and
  the body masses scaled (16 starts x 20 s each);
- MuJoCo: the policy drives the exported MJCF with the same PD drives and torque limits.

Writes ``evaluation.json``, ``evaluation.md`` (tables) and ``evaluation.png`` into the run
directory (or ``--out``), replacing an earlier evaluation's; prints the tables (or the JSON).
``--set robustness.KEY=VALUE`` changes a test (see ``diffwalk.evaluation.config``).

``--terrain SPEC`` tests the controller on another ground than it trained on, without
retraining: an EXR heightmap (``heights.exr``; pixel size and origin from its attributes, or
``--terrain '{exr: heights.exr, pixel_size_m: 0.05}'``), a generated terrain as a YAML mapping of
``env.terrain``'s keys (``--terrain '{hills_deg: 5, variants: 4}'``), or ``flat``. The files then
go to ``RUN/terrain-<name>`` (or ``--out``), not over the run's own evaluation. The policy keeps
the observation it trained with: one trained on flat ground walks the terrain blind.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..errors import UsageError
from ..rundir import error_line, load_weights


def add_arguments(parser) -> None:
    parser.description = __doc__.split("\n\n", 1)[1]
    parser.add_argument("run", metavar="RUN", help="a diffwalk imitate run directory")
    parser.add_argument("--method", choices=("gradient", "ppo"), default=None,
                        help="which policy of the run (default: the gradient method's where there is one)")
    parser.add_argument("--quick", action="store_true", help="a short evaluation: 4 starts x 5 s, coarse pushes")
    parser.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo transfer test")
    parser.add_argument("--no-robustness", action="store_true",
                        help="only the test rollouts: no pushes, noise, model changes or MuJoCo")
    parser.add_argument("--out", default=None, help="write the evaluation files here (default: RUN)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a robustness setting, e.g. --set robustness.push_max_n=800")
    parser.add_argument("--terrain", default=None, metavar="SPEC",
                        help="test on this ground instead: an EXR heightmap, a YAML mapping of env.terrain keys, "
                             "or flat (files go to RUN/terrain-<name> unless --out)")
    parser.add_argument("--format", choices=("text", "json"), default="text", help="output format")
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")


def parse_terrain(spec: str):
    """``--terrain SPEC`` -> (a ``TerrainConfig``, a short name for its files); a bad SPEC or a
    bad EXR file raises ``UsageError`` (one line)"""
    import yaml

    from ..learn.config import ConfigError
    from ..sim.terrain_config import TerrainConfig

    if spec.strip().lower() == "flat":
        return TerrainConfig(), "flat"
    if not spec.lstrip().startswith("{"):
        path = Path(spec)
        if not path.is_file():
            raise UsageError(f"--terrain {spec}: no such file (expected an EXR heightmap, a YAML mapping or flat)")
        data, name = {"exr": spec}, path.stem
    else:
        try:
            data = yaml.safe_load(spec)
        except yaml.YAMLError as e:
            raise UsageError(f"--terrain {spec!r}: not a YAML mapping: {error_line(e)}") from None
        if not isinstance(data, dict):
            raise UsageError(f"--terrain {spec!r}: expected a mapping of env.terrain keys")
        name = Path(data["exr"]).stem if isinstance(data.get("exr"), str) else "generated"
    try:
        tc = TerrainConfig.from_dict(data, where="--terrain").resolve(Path.cwd())
        tc.build()  # a bad EXR file stops here, before anything is written
    except ConfigError as e:
        raise UsageError(f"--terrain: {e}") from None
    return tc, name


def load_run(run: Path, method: str | None = None, terrain=None):
    """(config, character, playback, policy, method) of a run directory; ``terrain``: a
    ``TerrainConfig`` that replaces the run's ground (the observation stays the one it trained
    with)"""
    from ..character import load_character
    from ..learn.config import ConfigError, ImitateConfig
    from ..learn.imitate import playback_for
    from ..learn.policy import MLPPolicy
    from ..motion.errors import MotionError
    from ..motion.reference import Reference

    if not run.is_dir():
        raise UsageError(f"{run}: no such run directory")
    cj = run / "config.json"
    if not cj.is_file():
        raise UsageError(f"{run}: no config.json: not a diffwalk imitate run directory")
    try:
        cfg = ImitateConfig.from_run(json.loads(cj.read_text()), where=str(cj))
    except (ConfigError, json.JSONDecodeError) as e:
        raise UsageError(f"{cj}: {e}") from None
    art = load_character(cfg.character).with_strength(cfg.strength)
    import dataclasses

    env = cfg.env.for_character(art)
    if terrain is not None:
        env = dataclasses.replace(env, terrain=terrain,
                                  terrain_scan=env.terrain_scan and env.terrain.enabled)
    cfg = dataclasses.replace(cfg, env=env)
    try:
        ref = Reference.load(run / "reference.npz")
    except MotionError as e:
        raise UsageError(str(e)) from None
    pb, cfg = playback_for(ref, art, cfg, say=False)  # a whole clip's evaluation lasts the clip
    from ..envs.imitation import ImitationEnv

    probe = ImitationEnv(art, pb, cfg.env, cfg.loss, worlds=1, sim_threads=1)
    obs_size, act_size = probe.observation_size, probe.action_size
    probe.close()
    if method is None:
        method = "gradient" if (run / "policy.pt").is_file() else "ppo"
    path = run / ("policy.pt" if method == "gradient" else "ppo_policy.pt")
    if not path.is_file():
        raise UsageError(f"{run}: no {path.name}: the run has no finished {method} policy")
    sd = load_weights(path, "cannot read the policy")
    if method == "gradient":
        policy = MLPPolicy(obs_size, act_size, cfg.policy)
        try:
            policy.load_state_dict(sd)
        except RuntimeError as e:
            raise UsageError(f"{path}: not a policy of this run's character and configuration: "
                             f"{error_line(e)}") from None
        policy.eval()
    else:
        from ..learn.ppo import ppo_policy_from_state_dict

        policy = ppo_policy_from_state_dict(sd, cfg.policy, obs_size, act_size)
    return cfg, art, pb, policy, method


def run(args) -> int:
    import warp as wp

    from ..learn.config import ConfigError
    from .config import quick_robustness
    from .evaluate import robustness, test_rollouts
    from .report import markdown, write_evaluation

    wp.config.log_level = wp.LOG_WARNING
    t0 = time.perf_counter()
    run_dir = Path(args.run)
    terrain, terrain_name = parse_terrain(args.terrain) if args.terrain else (None, None)
    cfg, art, pb, policy, method = load_run(run_dir, args.method, terrain)
    rcfg = cfg.robustness
    over = {}
    for kv in args.set:
        if "=" not in kv or not kv.startswith("robustness."):
            raise UsageError(f"--set {kv!r}: expected robustness.KEY=VALUE")
        import yaml

        k, v = kv.split("=", 1)
        over[k.strip()[len("robustness."):]] = yaml.safe_load(v)
    try:
        if args.quick:
            rcfg = quick_robustness(rcfg)
        if args.no_mujoco:
            over["mujoco"] = False
        if over:
            d = rcfg.to_dict()
            unknown = sorted(set(over) - set(d))
            if unknown:
                raise UsageError(f"--set robustness.{unknown[0]}: unknown key; known: {', '.join(d)}")
            d.update(over)
            rcfg = type(rcfg).from_dict(d, where="robustness")
    except ConfigError as e:
        raise UsageError(str(e)) from None
    out = Path(args.out) if args.out else (run_dir / f"terrain-{terrain_name}" if terrain is not None else run_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = None if args.no_progress else (lambda s: print(f"evaluate: {s}", file=sys.stderr))
    ev_cfg = cfg.eval
    if args.quick:
        ev_cfg = ev_cfg.replace(seconds=rcfg.seconds, starts=rcfg.starts)
    if say:
        say(f"test rollouts: {ev_cfg.starts} starts x {ev_cfg.seconds:g} s")
    test, _ = test_rollouts(policy, art, pb, cfg.env, cfg.loss, ev_cfg)
    rob = None if args.no_robustness else robustness(policy, art, pb, cfg.env, cfg.loss, ev_cfg, rcfg, progress=say)
    ev = {"run": str(run_dir), "method": method, "character": art.name, "strength": art.strength, "clip": cfg.clip,
          "terrain": cfg.env.terrain.to_dict() if cfg.env.terrain.enabled else None,
          "test": test, "robustness": rob, "config": rcfg, "seconds": time.perf_counter() - t0}
    write_evaluation(out, ev, art)
    if args.format == "json":
        print((out / "evaluation.json").read_text())
    else:
        print(markdown(ev))
        print(f"wrote {out / 'evaluation.json'}, evaluation.md, evaluation.png ({ev['seconds']:.0f} s)")
    return 0
