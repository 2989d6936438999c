"""`diffwalk bench sim` runs and prints the documented JSON (no timing assertions)."""

import json
import math

from diffwalk.cli import main

REQUIRED = ("device", "worlds", "warp_substeps_per_s", "warp_grad_substeps_per_s", "mujoco_substeps_per_s",
            "ratio_vs_mujoco", "grad_over_forward")
RATES = ("warp_substeps_per_s", "warp_grad_substeps_per_s", "mujoco_substeps_per_s", "warp_step_substeps_per_s",
         "ratio_vs_mujoco", "ratio_step_vs_mujoco", "grad_over_forward", "grad_over_simulate")


def test_bench_sim_json_schema(capsys):
    rc = main(["bench", "sim", "--format", "json", "--worlds", "1", "2", "--steps", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    results = json.loads(out)
    assert isinstance(results, list) and [r["worlds"] for r in results] == [1, 2]
    for r in results:
        for k in REQUIRED:
            assert k in r, k
        assert r["device"] == "cpu"
        for k in RATES:
            assert isinstance(r[k], float) and math.isfinite(r[k]) and r[k] > 0, (k, r[k])
        assert r["threads"] == 1 and r["substeps"] == 8 and r["steps"] == 3
        assert math.isclose(r["timestep"], 1.0 / 600.0)
        assert r["mujoco_worlds_timed"] == r["worlds"] and r["mujoco_scaled"] is False
        assert "pyramidal" in r["contacts"] and "penalty" in r["contacts"]
        # the rates are the substeps over the median times they report
        n = r["worlds"] * r["steps"] * r["substeps"]
        assert math.isclose(r["warp_substeps_per_s"], n / r["seconds_median"]["simulate"], rel_tol=1e-9)
        assert math.isclose(r["grad_over_forward"],
                            r["seconds_median"]["forward_backward"] / r["seconds_median"]["step_forward"],
                            rel_tol=1e-9)
        # still standing after the few steps, in both engines
        for z in r["root_height_final_mean"].values():
            assert 0.9 < z < 1.05, r["root_height_final_mean"]


def test_bench_sim_text_and_bad_input(capsys):
    rc = main(["bench", "sim", "--worlds", "1", "--steps", "1", "--min-time", "0"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "forward (simulate) / MuJoCo" in out and "forward+backward / forward" in out
    assert main(["bench", "sim", "--worlds", "0"]) == 2
    assert "--worlds" in capsys.readouterr().err


def test_bench_reference_bad_input_exit_2(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "bench" / "bench_reference.py"
    r = subprocess.run([sys.executable, str(script), "--reference", str(tmp_path / "none.npz"), "--clip",
                        str(tmp_path / "none.bvh"), "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "none.npz: no such file" in r.stderr
    assert not (tmp_path / "out").exists()


def test_bench_batch_bad_input_exit_2(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "bench" / "bench_batch.py"
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "none.bvh"), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "none.bvh" in r.stderr
    assert not (tmp_path / "out").exists()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "kept.txt").write_text("mine")
    r = subprocess.run([sys.executable, str(script), "mocap/walk.bvh", "--out", str(tmp_path / "full")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not empty" in r.stderr
    assert (tmp_path / "full" / "kept.txt").read_text() == "mine"
