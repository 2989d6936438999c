"""diffwalk: differentiable-physics motion imitation and trajectory optimization.

Usage:
  diffwalk demo [--character walker] [--out DIR]       simulate a character, write BVH + PNG
  diffwalk inspect CLIP                                 joints, frames, fps, units of a clip
  diffwalk retarget CLIP --character walker -o REF.npz  clip -> reference of a character
  diffwalk gradcheck [--format json]                    simulator gradients vs finite differences
  diffwalk bench sim [--format json] [--device cpu]     simulator speed beside MuJoCo
  diffwalk character NAME_OR_FILE [--mjcf OUT.xml]      summary of a character, MJCF export
  diffwalk imitate CLIP [--character walker] [--out DIR] train a controller that performs the clip
  diffwalk imitate CLIPS_DIRS_GLOBS... --out DIR        one controller per clip, parallel (--workers N, --ray ADDR)
  diffwalk evaluate RUN [--quick]                       pushes, noise, a changed world, MuJoCo
  diffwalk train PROBLEM.yaml [--out DIR] [--quick]     learn a steering (or imitation) problem file
  diffwalk play RUN --commands SCHEDULE.yaml            steer a trained controller through a schedule
  diffwalk trajopt PROBLEM.yaml [--out DIR]             trajectory optimisation: collocation (CasADi) or shooting through Warp (nlopt)
  diffwalk render RUN [--exr] [--png] [--out DIR]       per-frame EXR (colour, depth, part id) and PNG of a run's motion

Run `diffwalk COMMAND --help` for a command's options. Bad input exits with status 2 and a
one-line message naming the file and what was expected.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command -> (module, one-line help). Each module defines add_arguments(parser) and run(args).
COMMANDS = {
    "demo": ("diffwalk.sim.demo", "simulate a character and write a BVH and a PNG"),
    "inspect": ("diffwalk.motion.cli_inspect", "describe a motion clip"),
    "retarget": ("diffwalk.motion.cli_retarget", "retarget a clip to a character"),
    "gradcheck": ("diffwalk.sim.gradcheck", "check simulator gradients against finite differences"),
    "bench": ("diffwalk.bench", "benchmarks (bench sim)"),
    "character": ("diffwalk.character.cli", "summarise a character, export MJCF"),
    "imitate": ("diffwalk.learn.imitate", "train a controller that performs a motion clip in physics"),
    "evaluate": ("diffwalk.evaluation.cli", "test a trained controller: pushes, noise, changed worlds, MuJoCo"),
    "train": ("diffwalk.tasks.cli_train", "learn the controller of a problem file: steering (live commands) or imitation"),
    "play": ("diffwalk.tasks.cli_play", "run a trained steering controller through a command schedule"),
    "render": ("diffwalk.render.cli", "per-frame images of a run's motion: EXR (colour, Z depth, part id) and PNG"),
    "trajopt": ("diffwalk.trajopt.cli", "trajectory optimisation: direct collocation (CasADi, IPOPT) or (multiple) shooting through the Warp simulator (nlopt, Adam)"),
}


from .errors import UsageError

def _user_error_types():
    types = [UsageError, FileNotFoundError]
    for mod, name in (("diffwalk.character.articulation", "CharacterError"),
                      ("diffwalk.motion.errors", "MotionError")):
        try:
            types.append(getattr(importlib.import_module(mod), name))
        except (ImportError, AttributeError):
            pass
    return tuple(types)


def _brief_warnings() -> None:
    """diffwalk's own warnings (a guessed unit that makes a skeleton implausibly tall) as one
    line ``diffwalk: warning: ...`` on stderr; others as Python prints them"""
    import warnings

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if category.__module__.startswith("diffwalk"):
            print(f"diffwalk: warning: {message}", file=sys.stderr if file is None else file)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def _init_warp_quietly() -> None:
    """Warp's own start: without a CUDA driver its native library prints a warning on stderr at
    every run (a CPU machine is the normal case here), so that start's stderr is dropped"""
    import os

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # keep stdout clean for --format json (no banner, no module-load lines)
    wp.config.quiet = True
    try:
        saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    except OSError:
        wp.init()
        return
    try:
        sys.stderr.flush()
        os.dup2(null, 2)
        wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def main(argv: list[str] | None = None) -> int:
    _init_warp_quietly()
    _brief_warnings()
    parser = argparse.ArgumentParser(prog="diffwalk", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    argv = sys.argv[1:] if argv is None else list(argv)
    # only the chosen command's module is imported (its dependencies are needed, not every
    # command's: `diffwalk gradcheck` runs where the retargeter's nlopt is missing)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    modules = {}
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        if name != chosen:
            continue
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name and e.name.startswith("diffwalk"):
                print(f"diffwalk: command {name!r} is not available in this build", file=sys.stderr)
            else:
                print(f"diffwalk {name}: needs the Python package {e.name!r}, which is not installed "
                      f"(pip install -e . installs every dependency)", file=sys.stderr)
            return 2
        mod.add_arguments(p)
        modules[name] = mod
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        rc = modules[args.command].run(args)
    except _user_error_types() as e:
        print(f"diffwalk {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("diffwalk: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
