"""Regressions of what fuzzing the readers found (tests/test_fuzz.py): each file here once gave a
traceback, a hang or a silently broken result instead of a one-line error."""

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from diffwalk.character import CharacterError, load_character
from diffwalk.motion import MotionError, read
from diffwalk.motion.reference import Reference

ROOT = Path(__file__).resolve().parent.parent
WALK = ROOT / "mocap" / "walk.bvh"


def _one_line_error(exc_type, fn, *args, match=None):
    with pytest.raises(exc_type, match=match) as e:
        fn(*args)
    assert len(str(e.value).splitlines()) == 1
    return str(e.value)


# ----------------------------------------------------------------------------------------- BVH

def test_bvh_joints_nested_thousands_deep(tmp_path):  # was a RecursionError
    depth = 1500
    joints = "".join(f"JOINT j{k}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for k in range(depth))
    text = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation\n" + joints + "}\n" * (depth + 1) + "MOTION\nFrames: 1\nFrame Time: 0.1\n0\n")
    (tmp_path / "deep.bvh").write_text(text)
    _one_line_error(MotionError, read, tmp_path / "deep.bvh", match="nested more than")


@pytest.mark.parametrize("where", ["Frames: 39", "CHANNELS 3"])
def test_bvh_counts_in_other_digits(tmp_path, where):  # "²".isdigit() is True, int("²") a ValueError
    text = WALK.read_text().replace(where, where.split()[0] + " ²", 1)
    (tmp_path / "sup.bvh").write_text(text)
    _one_line_error(MotionError, read, tmp_path / "sup.bvh", match="expected the (frame|channel) count")


def test_bvh_count_of_thousands_of_digits(tmp_path):  # int() refuses over 4300 digits: a ValueError
    (tmp_path / "long.bvh").write_text(WALK.read_text().replace("Frames: 39", "Frames: " + "9" * 5000, 1))
    _one_line_error(MotionError, read, tmp_path / "long.bvh", match="expected the frame count")


def test_deepmimic_motion_integer_too_large_for_a_float(tmp_path):  # math.isfinite(10**400): OverflowError
    d = json.loads((ROOT / "mocap" / "deepmimic" / "humanoid3d_walk.txt").read_text())
    d["Frames"] = d["Frames"][:3]
    d["Frames"][0][0] = "BIG"
    (tmp_path / "humanoid3d_big.txt").write_text(json.dumps(d).replace('"BIG"', "1" + "0" * 400))
    _one_line_error(MotionError, read, tmp_path / "humanoid3d_big.txt", match="finite number")


def test_deepmimic_motion_integer_of_thousands_of_digits(tmp_path):  # json's int(): a ValueError
    (tmp_path / "humanoid3d_long.txt").write_text('{"Loop": "wrap", "Frames": [[' + "1" * 5000 + "]]}")
    _one_line_error(MotionError, read, tmp_path / "humanoid3d_long.txt", match="not valid JSON")


def test_bvh_far_too_many_channels(tmp_path):
    (tmp_path / "ch.bvh").write_text(WALK.read_text().replace("CHANNELS 3", "CHANNELS 999999999", 1))
    _one_line_error(MotionError, read, tmp_path / "ch.bvh", match="at most 6")


def test_clip_coordinates_that_overflow(tmp_path):  # were accepted: world positions inf, heights inf
    lines = WALK.read_text().splitlines()
    lines[7] = "    OFFSET 0.000000 1e300 0.000000"  # the chest
    (tmp_path / "far.bvh").write_text("\n".join(lines) + "\n")
    _one_line_error(MotionError, read, tmp_path / "far.bvh", match="beyond")


# ---------------------------------------------------------------------------- DeepMimic motion

def test_deepmimic_motion_nested_deeply(tmp_path):  # was a RecursionError
    (tmp_path / "humanoid3d_deep.txt").write_text('{"Frames": ' + "[" * 100_000 + "]" * 100_000 + "}")
    _one_line_error(MotionError, read, tmp_path / "humanoid3d_deep.txt", match="nested too deeply")


# ------------------------------------------------------------------------------- characters

def _character(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def test_deepmimic_character_nested_deeply(tmp_path):  # was a RecursionError
    p = _character(tmp_path, '{"Skeleton": ' + "[" * 100_000 + "]" * 100_000 + ', "BodyDefs": []}', "deep.txt")
    _one_line_error(CharacterError, load_character, p)


def test_character_yaml_nested_deeply(tmp_path):  # was a RecursionError after seconds
    p = _character(tmp_path, "name: x\nparts: " + "[" * 20_000 + "]" * 20_000 + "\n")
    _one_line_error(CharacterError, load_character, p, match="nested more than")


def test_character_yaml_control_character_is_one_line(tmp_path):  # PyYAML's message has two lines
    msg = _one_line_error(CharacterError, load_character, _character(tmp_path, "name: a\x0bb\nparts: []\n"))
    assert "unacceptable character" in msg


def test_character_yaml_key_that_is_a_list(tmp_path):  # was a TypeError (unhashable)
    _one_line_error(CharacterError, load_character, _character(tmp_path, "? [a, b]\n: 1\nparts: []\n"),
                    match="key that is a list")


def test_character_yaml_date_yaml_cannot_build(tmp_path):  # was a ValueError from datetime
    _one_line_error(CharacterError, load_character, _character(tmp_path, "name: 2024-13-45\nparts: []\n"),
                    match="month")


def test_character_yaml_integer_of_thousands_of_digits(tmp_path):  # PyYAML's int(): a ValueError
    _one_line_error(CharacterError, load_character, _character(tmp_path, "name: x\nparts: " + "7" * 5000 + "\n"),
                    match="cannot build")


@pytest.mark.parametrize("kind", ["yaml", "deepmimic"])
def test_character_integer_too_large_for_a_float(tmp_path, kind):  # float(10**400): an OverflowError
    big = "1" + "0" * 400
    if kind == "yaml":
        p = _character(tmp_path, _walker_text(**{"armature: 0.01": f"armature: {big}"}))
    else:
        d = json.loads((ROOT / "diffwalk" / "character" / "builtin" / "humanoid3d.txt").read_text())
        d["BodyDefs"][0]["Mass"] = "BIG"
        p = _character(tmp_path, json.dumps(d).replace('"BIG"', big), "humanoid3d.txt")
        (tmp_path / "humanoid3d_ctrl.txt").write_text(
            (ROOT / "diffwalk" / "character" / "builtin" / "humanoid3d_ctrl.txt").read_text())
    _one_line_error(CharacterError, load_character, p, match="finite number")


def test_mjcf_size_that_overflows(tmp_path):  # radius**3 of 1e308: an OverflowError
    text = ('<mujoco><worldbody><body name="root"><freejoint/><geom size="0.1"/><body name="b">'
            '<joint type="hinge"/><geom size="1e308"/></body></body></worldbody></mujoco>')
    _one_line_error(CharacterError, load_character, _character(tmp_path, text, "big.xml"), match="beyond")


def test_character_yaml_unknown_keys_of_mixed_types(tmp_path):  # sorted() of 1 and 'foo': a TypeError
    _one_line_error(CharacterError, load_character, _character(tmp_path, "1: a\nfoo: b\nparts: []\n"),
                    match="unknown keys")


def test_character_yaml_alias_bomb_in_a_message(tmp_path):  # repr() of 9**8 numbers: a hang
    text = "name: bomb\nparts:\n  - name: p\n    mass: " + _flow_bomb() + "\n"
    msg = _one_line_error(CharacterError, load_character, _character(tmp_path, text), match="expected a number")
    assert len(msg) < 1000


def _flow_bomb(levels=8, width=9):
    """a YAML value of width**levels elements made of anchors and aliases (a few hundred bytes)"""
    text = "&l0 [" + ", ".join(["1"] * width) + "]"
    for k in range(1, levels + 1):
        text = f"&l{k} [{text}" + ", *l{}".format(k - 1) * (width - 1) + "]"
    return text


def _walker_text(**changes) -> str:
    text = (ROOT / "diffwalk" / "character" / "builtin" / "walker.yaml").read_text()
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def test_character_capsule_with_a_zero_axis(tmp_path):  # gave NaN shapes and inertias, silently
    import yaml

    d = yaml.safe_load(_walker_text())
    d["parts"][0]["shape"] = {"type": "capsule", "radius": 0.1, "half_length": 0.1, "axis": [0, 0, 0]}
    p = _character(tmp_path, yaml.safe_dump(d))
    _one_line_error(CharacterError, load_character, p, match="zero axis")


@pytest.mark.parametrize("mass,radius,match", [(1e300, 1e200, "beyond"),  # radius**3: an OverflowError
                                               (1e308, 100.0, "not finite")])  # a NaN inertia, accepted
def test_character_values_that_overflow_together(tmp_path, mass, radius, match):
    import yaml

    d = yaml.safe_load(_walker_text())
    d["parts"][0]["mass"] = mass
    d["parts"][0]["shape"] = {"type": "sphere", "radius": radius}
    p = _character(tmp_path, yaml.safe_dump(d))
    with np.errstate(all="ignore"):
        _one_line_error(CharacterError, load_character, p, match=match)


def test_character_zero_quaternion(tmp_path):  # a NaN body frame, accepted with a RuntimeWarning
    import yaml

    d = yaml.safe_load(_walker_text())
    d["parts"][1]["quat"] = [0, 0, 0, 0]
    _one_line_error(CharacterError, load_character, _character(tmp_path, yaml.safe_dump(d)), match="zero quaternion")


@pytest.mark.timeout(120)  # a hang guard, not a timing: the cubic cycle check needed 18 s at 1200 parts, ~5 min here
def test_character_long_chain_of_parts_loads_quickly(tmp_path):
    import yaml

    n = 3000
    parts = [{"name": "p0", "parent": None, "mass": 1.0, "shape": {"type": "sphere", "radius": 0.05}}]
    parts += [{"name": f"p{k}", "parent": f"p{k - 1}", "mass": 1.0, "pos": [0, 0, 0.1],
               "shape": {"type": "sphere", "radius": 0.05}} for k in range(1, n)]
    p = _character(tmp_path, yaml.safe_dump({"name": "chain", "parts": parts}))
    art = load_character(p)
    assert art.body_count == n and art.body_parent[-1] == n - 2


def test_character_cycle_still_named(tmp_path):
    import yaml

    parts = [{"name": "root", "parent": None, "mass": 1.0}, {"name": "a", "parent": "b", "mass": 1.0},
             {"name": "b", "parent": "a", "mass": 1.0}]
    _one_line_error(CharacterError, load_character, _character(tmp_path, yaml.safe_dump({"parts": parts})),
                    match=r"cycle (a -> b -> a|b -> a -> b)")


@pytest.mark.parametrize("what", ["body", "default"])
def test_mjcf_nested_thousands_deep(tmp_path, what):  # was a RecursionError
    depth = 1500
    if what == "body":
        inner = "".join(f'<body name="b{k}"><joint type="hinge"/><geom size="0.1"/>' for k in range(depth))
        text = ('<mujoco><worldbody><body name="root"><freejoint/><geom size="0.1"/>' + inner
                + "</body>" * depth + "</body></worldbody></mujoco>")
    else:
        inner = "".join(f'<default class="c{k}">' for k in range(depth)) + "</default>" * depth
        text = f'<mujoco><default>{inner}</default><worldbody/></mujoco>'
    p = _character(tmp_path, text, "deep.xml")
    _one_line_error(CharacterError, load_character, p, match="nested more than")


# ------------------------------------------------------------------------------- references

@pytest.fixture(scope="module")
def reference_arrays():
    from diffwalk.motion.native import native_reference

    clip = read(ROOT / "mocap" / "deepmimic" / "humanoid3d_walk.txt").subclip(0, 6)
    ref = native_reference(clip, load_character("humanoid3d"))
    buf = io.BytesIO()
    np.savez(buf, format_version=np.array(1), character=np.array(ref.character), q=ref.q, qd=ref.qd,
             body_pos=ref.body_pos, contacts=ref.contacts, contact_bodies=np.array(ref.contact_bodies),
             fps=np.array(ref.fps), phase=ref.phase, loop=np.array(ref.loop), source=np.array("x"),
             info=np.array(json.dumps({})))
    buf.seek(0)
    with np.load(buf) as z:
        return {k: z[k] for k in z.files}


def _npz(tmp_path, arrays=None, raw=None):
    p = tmp_path / "ref.npz"
    if raw is not None:
        p.write_bytes(raw)
    else:
        np.savez(p, **arrays)
    return p


def test_reference_good_one_loads(tmp_path, reference_arrays):
    ref = Reference.load(_npz(tmp_path, reference_arrays))
    assert ref.frame_count == 6 and ref.character == "humanoid3d"


@pytest.mark.parametrize("damage", ["not a zip", "truncated", "crc"])
def test_reference_damaged_file(tmp_path, reference_arrays, damage):  # BadZipFile, EOFError tracebacks
    buf = io.BytesIO()
    np.savez(buf, **reference_arrays)
    data = buf.getvalue()
    if damage == "not a zip":
        data = b"hello, not a zip file" * 10
    elif damage == "truncated":
        data = data[:len(data) // 2]
    else:  # a flipped byte in the data of the first member: its CRC does not match
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            info = z.infolist()[0]
        i = info.header_offset + 30 + len(info.filename) + 20
        data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]
    _one_line_error(MotionError, Reference.load, _npz(tmp_path, raw=data), match="cannot read reference")


@pytest.mark.parametrize("key,value,match", [
    ("q", np.array(3.0), "dimensions"),            # was TypeError: len() of unsized object
    ("q", np.zeros(35), "dimensions"),              # was IndexError
    ("fps", np.ones(3), "single number"),           # was TypeError
    ("fps", np.array(-1.0), "fps must be a positive"),  # was accepted
    ("fps", np.array(np.nan), "fps must be a positive"),
    ("contact_bodies", np.array("foot"), "body names"),  # was TypeError: iteration over a 0-d array
    ("character", np.array(["a", "b"]), "single text"),
    ("info", np.array("[" * 100_000), "not valid JSON"),  # was a RecursionError
    ("info", np.array("[1, 2]"), "info must be a mapping"),
    ("body_pos", np.zeros((6, 2)), "dimensions"),
    ("contacts", np.zeros((6, 2, 2), dtype=bool), "dimensions"),
])
def test_reference_arrays_of_the_wrong_kind(tmp_path, reference_arrays, key, value, match):
    arrays = dict(reference_arrays)
    arrays[key] = value
    _one_line_error(MotionError, Reference.load, _npz(tmp_path, arrays), match=match)


def test_reference_pickled_arrays_refused(tmp_path, reference_arrays):
    arrays = dict(reference_arrays)
    arrays["info"] = np.array([{"a": 1}], dtype=object)
    p = tmp_path / "ref.npz"
    np.savez(p, allow_pickle=True, **arrays)
    _one_line_error(MotionError, Reference.load, p, match="pickle")


def test_reference_header_larger_than_the_file(tmp_path, reference_arrays):  # allocated the declared size
    import resource

    buf = io.BytesIO()
    np.savez(buf, **reference_arrays)
    shape = str(reference_arrays["q"].shape).encode()
    data = buf.getvalue().replace(shape, b"(9999999999, 35)", 1)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # the zip member's CRC no longer matches, but its header is read (and was believed) first
    msg = _one_line_error(MotionError, Reference.load, _npz(tmp_path, raw=data))
    assert "more than the file holds" in msg or "cannot read reference" in msg
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # kB


# ------------------------------------------------------------------------ configuration, CLI

@pytest.mark.parametrize("text", [b"gradient: {lr: 1.0e-3}\nclip: walk\xe9.bvh\n", b"gradient: " + b"[" * 5000])
def test_imitate_config_file_not_utf8_or_nested_deeply(tmp_path, text):  # UnicodeDecodeError, RecursionError
    from diffwalk.learn.config import ConfigError, ImitateConfig

    p = tmp_path / "config.yaml"
    p.write_bytes(text)
    _one_line_error(ConfigError, ImitateConfig.load, p)
