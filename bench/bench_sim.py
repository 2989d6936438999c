"""Simulator speed beside MuJoCo: the same code as ``diffwalk bench sim``.

    python bench/bench_sim.py [--format json] [--device cuda:0] [--worlds 1 64 1024] [--steps 10]

Options are those of ``diffwalk bench sim --help``; see bench/README.md for what is measured.
"""

import sys

from diffwalk.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "sim", *sys.argv[1:]]))
