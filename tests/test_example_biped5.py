"""examples/example_biped5.py runs headless with --test: the planar five-link biped (Kelly 2017)
solves to IPOPT success, is periodic through the heel-strike map, and prints its solve time
beside the published ~1 s."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_biped5_example_runs_headless():
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "example_biped5.py"), "--test"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    assert "published ~1 s" in lines[0]
    res = json.loads(lines[-1])
    assert res["success"] and res["status"] == "Solve_Succeeded"
    assert res["max_constraint_violation"] <= 1e-6
    assert res["solve_seconds"] > 0 and res["published_seconds"] == 1.0
