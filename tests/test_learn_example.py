"""examples/example_imitate.py runs headless with --test."""

import subprocess
import sys
from pathlib import Path


def test_example_imitate_runs(tmp_path):
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "examples" / "example_imitate.py"), "--test",
                        "--out", str(tmp_path / "ex.png")], capture_output=True, text=True, timeout=600, cwd=root)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "ex.png").read_bytes()[:4] == b"\x89PNG"
    assert "pose_error_m" in r.stdout
