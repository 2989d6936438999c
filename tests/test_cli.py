"""The command line: only the chosen command's module is imported, and a command whose
third-party dependency is missing says which one and exits 2."""

import subprocess
import sys

CODE = """
import sys
sys.modules["nlopt"] = None  # as if nlopt were not installed
from diffwalk.cli import main
rc = main(sys.argv[1:])
print("loaded:", "diffwalk.motion.cli_retarget" in sys.modules)
sys.exit(rc)
"""


def run(*args):
    return subprocess.run([sys.executable, "-c", CODE, *args], capture_output=True, text=True, timeout=120)


def test_a_command_runs_without_another_commands_dependency():
    r = run("gradcheck", "--horizons", "1", "--directions", "1", "--stress-rollouts", "0", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert '"passed": true' in r.stdout and "loaded: False" in r.stdout


def test_a_missing_dependency_is_named_with_exit_2():
    r = run("retarget", "clip.bvh", "--character", "walker", "-o", "out.npz")
    assert r.returncode == 2
    assert "nlopt" in r.stderr and "Traceback" not in r.stderr


def test_every_option_of_every_command_has_help_text():
    import argparse
    import importlib

    from diffwalk import cli

    missing = []
    for name, (modname, _help) in cli.COMMANDS.items():
        parser = argparse.ArgumentParser()
        importlib.import_module(modname).add_arguments(parser)
        stack = [(name, parser)]
        while stack:
            where, p = stack.pop()
            for a in p._actions:
                if isinstance(a, argparse._SubParsersAction):
                    stack += [(f"{where} {n}", sp) for n, sp in a.choices.items()]
                elif not a.help and a.dest != "help":
                    missing.append(f"{where} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, missing
