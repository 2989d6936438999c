"""`diffwalk demo` writes its run directory and refuses to overwrite another run."""

import json

from diffwalk.cli import main
from diffwalk.motion.bvh import read_bvh


def test_demo_writes_bvh_png_metrics(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--stand", "1", "--fall", "1.5"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["root_height_standing_m"] > 0.9 and m["root_height_end_m"] < 0.4
    assert m["standing_drift_m"] < 0.02
    clip = read_bvh(out / "motion.bvh")
    assert clip.frame_count == 1 + round(1 * 75) + round(1.5 * 75)
    assert (out / "frames.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a second run into the same directory is refused (exit 2), and nothing is lost
    before = (out / "metrics.json").read_text()
    capsys.readouterr()
    assert main(["demo", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "metrics.json").read_text() == before
