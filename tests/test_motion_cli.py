"""``diffwalk inspect``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from diffwalk.cli import main
from diffwalk.motion import read

MOCAP = Path(__file__).resolve().parents[1] / "mocap"


def test_inspect_json(capsys):
    path = MOCAP / "cmu_fairmotion" / "01_01.bvh"
    assert main(["inspect", str(path), "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    clip = read(path)
    assert report["frames"] == clip.frame_count == 2752
    assert report["fps"] == pytest.approx(120.0, rel=1e-4)
    assert report["duration_s"] == pytest.approx(clip.duration)
    assert report["joint_count"] + report["end_site_count"] == len(report["joints"])
    assert report["units"]["name"] == "cmu" and report["units"]["how"].startswith("guessed")
    assert report["up_axis"] == {"axis": "y", "how": "detected"}
    assert report["convention"] == "cmu" and report["canonical_joints"]["thigh_l"] == "LeftUpLeg"
    motion = report["motion"]
    assert motion["pelvis_joint"] == "Hips"
    assert motion["average_speed_mps"] == pytest.approx(
        motion["path_length_m"] / report["duration_s"])
    assert 0.7 < motion["pelvis_height_min_m"] < motion["pelvis_height_max_m"] < 1.5
    assert -0.1 < motion["lowest_point_m"] < 0.1  # feet on the floor


def test_inspect_text_of_the_default_walk(capsys):
    assert main(["inspect", str(MOCAP / "walk.bvh")]) == 0
    out = capsys.readouterr().out
    assert "frames:      39" in out and "convention:  deepmimic" in out
    assert "right_ankle_end (end site)" in out


def test_inspect_options(capsys):
    path = MOCAP / "cmu_maxfriendly_bvh11" / "scaled_131_02.bvh"
    assert main(["inspect", str(path), "--units", "cm", "--up", "y", "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["units"] == {"name": "cm", "metres_per_unit": 0.01, "how": "given"}
    assert report["up_axis"] == {"axis": "y", "how": "given"}


@pytest.mark.parametrize("args,words", [
    (["broken"], ":4: expected CHANNELS"),
    (["missing.bvh"], "no such file"),
    (["clip.fbx"], "unknown motion file type"),
    (["deepmimic", "--units", "cm"], "fixed for DeepMimic"),
    (["good", "--units", "furlong"], "units must be"),
])
def test_inspect_bad_input_is_one_line_and_status_2(args, words, tmp_path, capsys):
    files = {"broken": tmp_path / "broken.bvh", "good": MOCAP / "walk.bvh",
             "deepmimic": MOCAP / "deepmimic" / "humanoid3d_walk.txt"}
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT hips\n{ OFFSET 0 0 0\n}\n")
    (tmp_path / "clip.fbx").write_text("")
    argv = [str(files.get(args[0], tmp_path / args[0]))] + args[1:]
    assert main(["inspect"] + argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert words in lines[0] and Path(argv[0]).name in lines[0]
