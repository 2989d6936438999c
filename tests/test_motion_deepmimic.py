"""DeepMimic motion files, the humanoid3d skeleton, and mocap/walk.bvh made from them."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from diffwalk.motion import MotionError, canonical_joints, read, read_bvh, read_deepmimic
from diffwalk.motion.deepmimic import HUMANOID3D_END_SITES, HUMANOID3D_JOINTS, ROW_LENGTH
from diffwalk.motion.summary import facing

REPO = Path(__file__).resolve().parents[1]
MOCAP = REPO / "mocap"
WALK = MOCAP / "deepmimic" / "humanoid3d_walk.txt"
CHARACTER = MOCAP / "deepmimic" / "humanoid3d.txt"


def test_embedded_skeleton_is_the_character_file():
    character = json.loads(CHARACTER.read_text())
    joints = character["Skeleton"]["Joints"]
    assert [(j["Name"], j["Parent"], j["Type"], (j["AttachX"], j["AttachY"], j["AttachZ"]))
            for j in joints] == [(n, p, t, a) for n, p, t, a in HUMANOID3D_JOINTS]
    assert all(j[f"AttachTheta{c}"] == 0 for j in joints for c in "XYZ")
    bodies = {b["Name"]: b for b in character["BodyDefs"]}
    expected = {}
    for name, body in bodies.items():
        centre = np.array([body["AttachX"], body["AttachY"], body["AttachZ"]])
        if name == "neck":  # head sphere: its top
            expected[name] = centre + [0, body["Param0"] / 2, 0]
        elif body["Shape"] == "box":  # foot: toe tip on the sole
            expected[name] = centre + [body["Param0"] / 2, -body["Param1"] / 2, 0]
        elif name.endswith("wrist"):  # hand sphere: its far side
            expected[name] = centre - [0, body["Param0"] / 2, 0]
    assert {p: tuple(o) for p, o in HUMANOID3D_END_SITES} == \
        {p: pytest.approx(tuple(o)) for p, o in expected.items()}


def test_row_length_matches_the_files():
    for path in MOCAP.glob("deepmimic/humanoid3d_*.txt"):
        assert {len(row) for row in json.loads(path.read_text())["Frames"]} == {ROW_LENGTH}


def test_walk_moves_forward_at_about_0_98_mps():
    clip = read_deepmimic(WALK)
    root = clip.world_positions()[:, 0]
    velocity = (root[-1] - root[0]) / clip.duration
    assert velocity[0] == pytest.approx(0.98, abs=0.02)  # MANIFEST: 0.981 m/s along +X
    assert abs(velocity[1]) < 0.05 and abs(velocity[2]) < 0.05
    assert np.ptp(root[:, 2]) < 0.05 and 0.8 < root[:, 2].mean() < 0.9


def test_walk_faces_forward_with_the_left_side_on_the_left():
    clip = read_deepmimic(WALK)
    world = clip.world_positions()
    heading = facing(clip, world, canonical_joints(clip.joint_names))
    assert np.degrees(np.abs(heading)).max() < 15.0
    left = world[:, clip.joint_index("left_hip"), 1] - world[:, clip.joint_index("right_hip"), 1]
    assert np.all(left > 0.1)  # world +Y is the character's left


def test_knees_and_elbows_bend_the_right_way():
    """DeepMimic's 1-DoF joints turn about their z axis: knees forward, elbows backward."""
    clip = read_deepmimic(WALK)
    world = clip.world_positions()
    for side in ("left", "right"):
        hip, knee, ankle, shoulder, elbow, wrist = (
            world[:, clip.joint_index(f"{side}_{j}"), 0]
            for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"))
        assert np.all(knee > (hip + ankle) / 2), side
        assert np.all(elbow < (shoulder + wrist) / 2), side


def test_walk_feet_touch_the_ground_alternately():
    clip = read_deepmimic(WALK)
    world = clip.world_positions()
    stance = {}
    for side in ("left", "right"):
        toe = world[:, clip.joint_index(f"{side}_ankle_end")]
        speed = np.linalg.norm(np.gradient(toe[:, :2], 1.0 / clip.fps, axis=0), axis=1)
        on_ground = (toe[:, 2] < 0.03) & (speed < 0.3)
        assert on_ground.mean() > 0.3, side  # a stance phase ...
        assert (toe[:, 2] > 0.08).any(), side  # ... and a swing phase
        assert toe[:, 2].min() > -0.01, side  # never through the floor
        stance[side] = on_ground
    assert (stance["left"] & ~stance["right"]).any() and (stance["right"] & ~stance["left"]).any()


def test_walk_bvh_is_the_deepmimic_walk():
    """mocap/walk.bvh is what mocap/make_walk_bvh.py writes from the DeepMimic walk."""
    walk = read_bvh(MOCAP / "walk.bvh")
    source = read_deepmimic(WALK)
    assert walk.units_scale == 0.01 and walk.up_axis == "y"
    assert sorted(walk.joint_names) == sorted(source.joint_names)
    order = [walk.joint_index(n) for n in source.joint_names]
    assert np.abs(walk.world_positions()[:, order] - source.world_positions()).max() < 1e-6
    assert walk.fps == pytest.approx(source.fps, rel=1e-6)


def test_character_file_is_not_a_motion():
    with pytest.raises(MotionError, match="character file"):
        read(CHARACTER)


def _rows(text: str) -> list[int]:
    return [i for i, line in enumerate(text.splitlines()) if line.lstrip().startswith("[")
            and not line.strip() == "["]


def make_broken(kind: str, text: str) -> tuple[str, int | None, str]:
    """A broken variant of a DeepMimic motion text: (text, expected line or None, words)."""
    lines = text.splitlines()
    i = _rows(text)[len(_rows(text)) // 2]
    values = lines[i].strip().rstrip(",").strip("[]").split(",")

    def with_row(new_values):
        row = "[" + ",".join(new_values) + "]" + ("," if lines[i].rstrip().endswith(",") else "")
        return "\n".join(lines[:i] + [row] + lines[i + 1:])

    if kind == "truncated":
        return text[:int(len(text) * 0.6)], None, "not valid JSON"
    if kind == "missing_value":
        return with_row(values[:-1]), i + 1, f"expected {ROW_LENGTH} values"
    if kind == "non_numeric":
        return with_row(values[:5] + ['"abc"'] + values[6:]), i + 1, "expected a number"
    if kind == "nan":
        return with_row(values[:5] + ["NaN"] + values[6:]), i + 1, "finite"
    if kind == "zero_frames":
        return re.sub(r'"Frames":\s*\[.*\]', '"Frames": []', text, flags=re.S), None, "empty"
    if kind == "uneven_dt":
        return with_row(["0.05"] + values[1:]), i + 1, "durations"
    if kind == "zero_quaternion":
        return with_row(values[:4] + ["0", "0", "0", "0"] + values[8:]), i + 1, "is zero"
    if kind == "not_an_object":
        return "[1, 2, 3]", 1, "expected a DeepMimic motion"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["truncated", "missing_value", "non_numeric", "nan",
                                  "zero_frames", "uneven_dt", "zero_quaternion",
                                  "not_an_object"])
@pytest.mark.parametrize("name", ["humanoid3d_walk.txt", "humanoid3d_run.txt"])
def test_broken_variant_fails_with_file_and_line(name, kind, tmp_path):
    text, line, words = make_broken(kind, (MOCAP / "deepmimic" / name).read_text())
    broken = tmp_path / name
    broken.write_text(text)
    with pytest.raises(MotionError) as info:
        read_deepmimic(broken)
    message = str(info.value)
    match = re.match(rf"{re.escape(str(broken))}:(\d+): ", message)
    assert match and "\n" not in message, message
    if line is not None:
        assert int(match.group(1)) == line, message
    assert words in message, message
