"""The bodypart list: built-in characters, validation errors, the `diffwalk character` command."""

import json

import numpy as np
import pytest

from diffwalk.character import CharacterError, forward_kinematics, load_character
from diffwalk.character.articulation import GEOM_CAPSULE, GEOM_SPHERE, quat_to_matrix
from diffwalk.cli import main

TINY = """\
name: tiny
parts:
  - name: hips
    parent: null
    mass: 10
    pos: [0, 0, 1]
    shape: {type: sphere, radius: 0.1}
  - name: leg
    parent: hips
    mass: 5
    pos: [0, 0, -0.1]
    joint: {y: [-90, 60]}
    shape: {type: capsule, radius: 0.05, from: [0, 0, 0], to: [0, 0, -0.4]}
  - name: foot
    parent: leg
    mass: 1
    pos: [0, 0, -0.45]
    shape: {type: box, size: [0.2, 0.1, 0.05]}
"""


def test_walker_sizes():
    art = load_character("walker")
    assert art.body_count == 16
    assert art.total_mass == pytest.approx(109.0)
    assert art.dof_count == 32 and art.coord_count == 33 and art.hinge_count == 26
    assert art.joint_count == 13
    assert art.action_size == 39
    assert art.observation_size == 243
    # every part with a free axis is driven by the thesis' drive, welded hands are not
    assert set(art.body_names[b] for b in art.joint_body) == set(art.body_names) - {"hips", "hand_l", "hand_r"}
    assert np.all(art.dof_stiffness[6:] == 40000.0) and np.all(art.joint_max_force == 20000.0)


def test_ybot_sizes():
    art = load_character("ybot")
    assert art.body_count == 22
    assert art.total_mass == pytest.approx(109.0)
    welded = {"spine2", "shoulder_l", "shoulder_r", "neck", "hand_l", "hand_r", "toe_l", "toe_r"}
    assert {n for b, n in enumerate(art.body_names) if b > 0 and art.body_dof_count[b] == 0} == welded


@pytest.mark.parametrize("name", ["walker", "ybot"])
def test_builtin_rest_pose(name):
    """parents come first; the rest pose stands on the floor, 1.7-1.85 m tall, symmetric"""
    art = load_character(name)
    assert all(art.body_parent[b] < b for b in range(1, art.body_count))
    pos, rot = forward_kinematics(art, art.rest_q())
    lows, highs = [], []
    for g in range(art.geom_count):
        b = art.geom_body[g]
        R = rot[b] @ quat_to_matrix(art.geom_quat[g])
        size = art.geom_size[g]
        if art.geom_type[g] == GEOM_SPHERE:
            half_height = size[0]
        elif art.geom_type[g] == GEOM_CAPSULE:
            half_height = size[0] + size[1] * abs(R[2, 2])
        else:
            half_height = np.abs(R[2]) @ size
        c = pos[b] + rot[b] @ art.geom_pos[g]
        lows.append(c[2] - half_height)
        highs.append(c[2] + half_height)
    assert min(lows) == pytest.approx(0.0, abs=1e-12)
    assert 1.7 <= max(highs) <= 1.85
    com = (art.body_mass[:, None] * (pos + np.einsum("bij,bj->bi", rot, art.body_com))).sum(0) / art.total_mass
    assert abs(com[1]) < 1e-12


def test_order_is_depth_first_whatever_the_file_order(tmp_path):
    text = TINY.replace("  - name: foot\n    parent: leg\n", "  - name: foot\n    parent: hips\n")
    text += "  - name: toe\n    parent: leg\n    mass: 1\n    shape: {type: sphere, radius: 0.02}\n"
    f = tmp_path / "tree.yaml"
    f.write_text(text)
    assert load_character(f).body_names == ("hips", "leg", "toe", "foot")


# each: (edit of TINY, the key path the message must name, a word it must contain)
BROKEN = {
    "unknown parent": (("parent: leg\n", "parent: knee\n"), "parts.foot.parent", "knee"),
    "cycle": (("parent: hips\n", "parent: foot\n"), "parts.leg.parent", "cycle"),
    "non-positive mass": (("mass: 5\n", "mass: -5\n"), "parts.leg.mass", "positive"),
    "low > high": (("{y: [-90, 60]}", "{y: [90, 60]}"), "parts.leg.joint.y", "lower limit"),
    "unknown shape": (("type: box", "type: cone"), "parts.foot.shape.type", "cone"),
    "unknown key": (("mass: 1\n", "mass: 1\n    colour: red\n"), "parts.foot", "'colour'"),
    "duplicate key": (("mass: 1\n", "mass: 1\n    mass: 2\n"), "line 17", "duplicate key 'mass'"),
    "duplicate part": (("name: foot", "name: leg"), "parts.leg", "duplicate part"),
    "two roots": (("parent: leg\n", "parent: null\n"), "parts.foot.parent", "root"),
    "bad YAML": (("joint: {y: [-90, 60]}", "joint: {y: [-90, 60]"), "line 1", "not valid YAML"),
    "unknown axis": (("{y: [-90, 60]}", "{w: [-90, 60]}"), "parts.leg.joint.w", "unknown axis"),
    "bad number": (("radius: 0.1}", "radius: big}"), "parts.hips.shape.radius", "expected a number"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_validation_errors_name_file_and_key(tmp_path, case):
    (old, new), key, word = BROKEN[case]
    assert old in TINY
    f = tmp_path / "broken.yaml"
    f.write_text(TINY.replace(old, new, 1))
    with pytest.raises(CharacterError) as e:
        load_character(f)
    msg = str(e.value)
    assert msg.startswith(str(f) + ":"), msg
    assert key in msg and word in msg, msg
    assert "\n" not in msg


def test_tiny_loads(tmp_path):
    f = tmp_path / "tiny.yaml"
    f.write_text(TINY)
    art = load_character(f)
    assert art.body_names == ("hips", "leg", "foot") and art.dof_names[6:] == ("leg:y",)
    assert art.dof_lower[6] == pytest.approx(np.radians(-90)) and art.total_mass == 16


def test_unknown_character():
    with pytest.raises(CharacterError, match="not a built-in character .*walker, ybot"):
        load_character("nosuch")


def test_cli_summary_json(capsys):
    assert main(["character", "walker", "--format", "json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["part_count"], s["total_mass"], s["dof_count"], s["action_size"], s["observation_size"]) == (
        16, 109.0, 32, 39, 243)
    knee = next(p for p in s["parts"] if p["name"] == "shin_l")
    assert knee["parent"] == "thigh_l" and knee["axes"][0]["lower_deg"] == 0 and knee["axes"][0]["upper_deg"] == 120


def test_cli_summary_text_and_mjcf(tmp_path, capsys):
    out = tmp_path / "ybot.xml"
    assert main(["character", "ybot", "--mjcf", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ybot: 22 parts, 109 kg" in text and "actions: 39" in text
    assert out.read_text().startswith("<mujoco model=\"ybot\">")


@pytest.mark.parametrize("content", ["parts: [\n", TINY.replace("mass: 5\n", "mass: 0\n")])
def test_cli_broken_file_exits_2_with_one_line(tmp_path, capsys, content):
    f = tmp_path / "broken.yaml"
    f.write_text(content)
    assert main(["character", str(f)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and lines[0].startswith("diffwalk character: error:")
    assert captured.out == ""


def test_cli_unwritable_mjcf_exits_2(tmp_path, capsys):
    assert main(["character", "walker", "--mjcf", str(tmp_path / "no" / "dir" / "w.xml")]) == 2
    assert "cannot write" in capsys.readouterr().err
