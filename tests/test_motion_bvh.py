"""BVH reading and writing against the real clips in ../shared/mocap and an independent reader.

The reference is bvhio (PyPI), used only here.  bvhio evaluates its hierarchy in float32
(pyglm vec3/quat), and on these clips its rounding alone reaches about 1.1e-6 m.  So the
1e-6 m comparison takes bvhio's parse (its channel semantics and Euler conversion, per joint
and frame) and composes the world positions in float64; bvhio's own world positions are
compared too, to the float32 accuracy that bvhio has.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from diffwalk.motion import MotionError, UNITS, read_bvh, read_deepmimic, write_bvh
from diffwalk.motion.axes import file_to_world
from diffwalk.motion.rotations import quat_angle

SHARED = Path(__file__).resolve().parents[2] / "shared" / "mocap"
MOCAP = Path(__file__).resolve().parents[1] / "mocap"
BVH_FILES = sorted(SHARED.glob("*/*.bvh"))
DEEPMIMIC_FILES = sorted(SHARED.glob("deepmimic/humanoid3d_*.txt"))
needs_shared = pytest.mark.skipif(not BVH_FILES, reason=f"{SHARED} is absent")
TOL_M = 1e-6
BVHIO_FLOAT32_TOL_M = 3e-6


def ids(paths):
    return [f"{p.parent.name}/{p.name}" for p in paths]


def bvhio_world_positions(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Joint names, bvhio's parse composed in float64, bvhio's own world positions; file units
    and axes, shape (nf, nj, 3)."""
    bvhio = pytest.importorskip("bvhio")
    bvh = bvhio.readAsBvh(str(path))
    layout = [joint for joint, _, _ in bvh.Root.layout()]
    world_rot, world_pos = {}, {}
    for joint in layout:
        pos = np.array([tuple(k.Position) for k in joint.Keyframes], dtype=float)
        rot = Rotation.from_quat([(k.Rotation.x, k.Rotation.y, k.Rotation.z, k.Rotation.w)
                                  for k in joint.Keyframes])
        parent = next((p for p in layout if joint in p.Children), None)
        if parent is None:
            world_rot[joint.Name], world_pos[joint.Name] = rot, pos
        else:
            world_pos[joint.Name] = world_pos[parent.Name] + world_rot[parent.Name].apply(pos)
            world_rot[joint.Name] = world_rot[parent.Name] * rot
    names = [j.Name for j in layout]
    composed = np.stack([world_pos[n] for n in names], axis=1)

    root = bvhio.convertBvhToHierarchy(bvh.Root).loadRestPose(recursive=True)
    joints = [j for j, _, _ in root.layout()]
    own = []
    for frame in range(bvh.FrameCount):
        root.loadPose(frame, recursive=True)
        own.append([tuple(j.PositionWorld) for j in joints])
    assert [j.Name for j in joints] == names
    return names, composed, np.array(own, dtype=float)


@needs_shared
@pytest.mark.parametrize("path", BVH_FILES, ids=ids(BVH_FILES))
def test_world_positions_equal_bvhio(path):
    clip = read_bvh(path)
    names, composed, own = bvhio_world_positions(path)
    ours = clip.world_positions()[:, [clip.joint_index(n) for n in names]]
    to_world = file_to_world(clip.up_axis).T * clip.units_scale
    assert np.abs(ours - composed @ to_world).max() < TOL_M
    assert np.abs(ours - own @ to_world).max() < BVHIO_FLOAT32_TOL_M


def manifest_rows() -> dict[str, list[str]]:
    """MANIFEST.md's table: path -> its cells."""
    text = (SHARED / "MANIFEST.md").read_text(encoding="utf-8")
    rows = [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in text.splitlines() if re.match(r"\|\s*\d+\s*\|", line)]
    return {row[1]: row for row in rows}


MANIFEST_UNITS = {"cm": "cm", "m": "m", "m (y-up)": "m", "CMU-units (x0.0564=m)": "cmu"}


@needs_shared
def test_every_manifest_clip_reads_as_the_manifest_describes():
    from diffwalk.motion import motion_summary, read

    rows = manifest_rows()
    assert len(rows) == len(BVH_FILES) + len(DEEPMIMIC_FILES)
    for path, row in rows.items():
        clip = read(SHARED / path)
        frames, frame_time, seconds = int(row[6]), float(row[7].split()[0]), float(row[8])
        assert clip.frame_count == frames, path
        assert clip.fps == pytest.approx(1.0 / frame_time, rel=1e-6), path
        assert clip.units_scale == UNITS[MANIFEST_UNITS[row[10]]], path
        if path.endswith(".bvh"):
            root, joints, end_sites = (c.strip() for c in row[4].split("/"))
            assert clip.joint_names[0] == root, path
            assert int(clip.end_sites.sum()) == int(end_sites), path
            assert clip.joint_count - int(end_sites) == int(joints), path
        # MANIFEST's speed is the pelvis path length over frames / fps
        path_length = motion_summary(clip)["path_length_m"]
        assert path_length == pytest.approx(float(row[11]) * seconds, rel=0.02), path


def assert_same_motion(a, b):
    """Two clips with the same joints (matched by name) move identically to 1e-6."""
    assert sorted(a.joint_names) == sorted(b.joint_names)
    order = [b.joint_index(n) for n in a.joint_names]
    parents_a = [a.joint_names[p] if p >= 0 else None for p in a.parents]
    parents_b = [b.joint_names[p] if p >= 0 else None for p in b.parents[order]]
    assert parents_a == parents_b
    assert np.array_equal(a.end_sites, b.end_sites[order])
    assert a.frame_count == b.frame_count
    assert a.fps == pytest.approx(b.fps, rel=1e-6)
    assert np.abs(a.offsets - b.offsets[order]).max() < TOL_M
    assert np.abs(a.world_positions() - b.world_positions()[:, order]).max() < TOL_M
    moving = ~a.end_sites
    angle = quat_angle(a.world_rotations()[:, moving], b.world_rotations()[:, order][:, moving])
    assert angle.max() < TOL_M


@needs_shared
@pytest.mark.parametrize("path", BVH_FILES + DEEPMIMIC_FILES, ids=ids(BVH_FILES + DEEPMIMIC_FILES))
def test_write_read_round_trip(path, tmp_path):
    clip = read_bvh(path) if path.suffix == ".bvh" else read_deepmimic(path)
    out = tmp_path / "out.bvh"
    write_bvh(clip, out)
    back = read_bvh(out)
    assert back.units_scale == UNITS["cm"] and back.up_axis == "y"
    if path.suffix == ".bvh":
        assert back.joint_names == clip.joint_names
    assert_same_motion(clip, back)
    assert [p.name for p in tmp_path.iterdir()] == ["out.bvh"]  # no temporary file left


@needs_shared
@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
@pytest.mark.parametrize("units,up", [("cm", "y"), ("m", "z"), ("mm", "y"), ("cmu", "z")])
def test_write_options_round_trip(order, units, up, tmp_path):
    clip = read_bvh(SHARED / "cmu_maxfriendly_bvh11" / "131_01.bvh").subclip(0, 200)
    out = tmp_path / "out.bvh"
    write_bvh(clip, out, units=units, rotation_order=order, up=up)
    back = read_bvh(out)  # units and up axis guessed back
    assert back.units_scale == UNITS[units] and back.up_axis == up
    assert_same_motion(clip, back)
    text = out.read_text()
    assert f"CHANNELS 3 {order[0]}rotation {order[1]}rotation {order[2]}rotation" in text


@needs_shared
def test_units_and_up_options():
    path = SHARED / "mocapbank_20tab" / "test_mocapbank.bvh"
    auto = read_bvh(path)
    assert auto.units_scale == UNITS["cm"] and auto.up_axis == "y"
    metres = read_bvh(path, units="m")
    assert np.allclose(metres.world_positions(), 100.0 * auto.world_positions())
    assert np.allclose(read_bvh(path, units=0.01).world_positions(), auto.world_positions())
    assert np.allclose(read_bvh(path, units="0.01").world_positions(), auto.world_positions())
    z_up = read_bvh(path, up="z", units="cm")  # taken as Z-up: file axes are world axes
    m = file_to_world("y")
    assert np.allclose(z_up.world_positions() @ m.T, auto.world_positions())
    for bad in ("furlong", -1.0, 0.0, "nan"):
        with pytest.raises(MotionError, match="units must be"):
            read_bvh(path, units=bad)
    with pytest.raises(MotionError, match="up must be"):
        read_bvh(path, up="x")


def test_unit_guess_rule():
    from diffwalk.motion.bvh import guess_units

    assert guess_units(1.7) == "m"
    assert guess_units(30.0) == "cmu"
    assert guess_units(170.0) == "cm"
    assert guess_units(1700.0) == "mm"
    assert guess_units(0.0) == "cm"
    assert guess_units(67.0) == "inch"  # a 1.7 m person in inches (CMU units would make 3.8 m)
    # the boundaries the docstring states: 6.7, 42.3, 100.4 and 506 file units
    assert [guess_units(h) for h in (6.6, 6.8, 42.0, 42.6, 100.0, 100.8, 500.0, 512.0)] == \
        ["m", "cmu", "cmu", "inch", "inch", "cm", "cm", "mm"]


@pytest.mark.parametrize("units", ["m", "cm", "mm", "inch", "cmu"])
def test_every_common_unit_is_guessed_from_the_body_height(units, tmp_path):
    import warnings

    clip = read_bvh(MOCAP / "walk.bvh")
    write_bvh(clip, tmp_path / "w.bvh", units=units)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a plausible height: no warning
        back = read_bvh(tmp_path / "w.bvh")
    assert back.units_scale == pytest.approx(UNITS[units])
    np.testing.assert_allclose(back.world_positions(), clip.world_positions(), atol=1e-5)


def test_an_implausible_height_warns_and_the_cli_says_so_in_one_line(tmp_path, capsys):
    from diffwalk.cli import main
    from diffwalk.motion import MotionWarning

    clip = read_bvh(MOCAP / "walk.bvh")
    write_bvh(clip, tmp_path / "giant.bvh", units=0.1)  # 16 file units: guessed as CMU units, 0.9 m
    with pytest.warns(MotionWarning, match=r"0\.9\d m tall .*--units"):
        read_bvh(tmp_path / "giant.bvh")
    assert main(["inspect", str(tmp_path / "giant.bvh")]) == 0
    out, err = capsys.readouterr()
    assert "warning:" in out and err.count("diffwalk: warning:") == 1 and len(err.strip().splitlines()) == 1
    assert main(["inspect", str(tmp_path / "giant.bvh"), "--units", "0.1"]) == 0  # given: no warning
    out, err = capsys.readouterr()
    assert "warning" not in out + err


@needs_shared
def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    import diffwalk.motion.bvh as bvh

    clip = read_bvh(SHARED / "cmu_maxfriendly_bvh11" / "131_01.bvh").subclip(0, 5)
    out = tmp_path / "clip.bvh"
    out.write_text("old")

    def fail(*_):
        raise OSError("disk full")

    monkeypatch.setattr(bvh.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_bvh(clip, out)
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["clip.bvh"]


# ------------------------------------------------------------------------- broken files

def _frame_lines(lines: list[str]) -> list[int]:
    """Indices of the frame lines (after 'Frame Time')."""
    start = next(i for i, line in enumerate(lines) if line.strip().startswith("Frame Time")) + 1
    return [i for i in range(start, len(lines)) if lines[i].strip()]


def _replace_value(lines: list[str], value: str) -> tuple[list[str], int]:
    i = _frame_lines(lines)[len(_frame_lines(lines)) // 2]
    values = lines[i].split()
    values[len(values) // 2] = value
    return lines[:i] + [" ".join(values)] + lines[i + 1:], i + 1


def make_broken(kind: str, text: str) -> tuple[str, int | None, str]:
    """A broken variant of a BVH text: (text, expected line or None, expected words)."""
    lines = text.splitlines()
    frames = _frame_lines(lines)
    if kind == "truncated":
        return text[:int(len(text) * 0.6)], None, "truncated"
    if kind == "truncated_hierarchy":
        motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
        return "\n".join(lines[:motion // 2]), None, "unexpected end of file"
    if kind == "missing_value":
        i = frames[len(frames) // 2]
        return "\n".join(lines[:i] + [lines[i].rsplit(None, 1)[0]] + lines[i + 1:]), i + 1, \
            "values"
    if kind == "non_numeric":
        broken, line = _replace_value(lines, "abc")
        return "\n".join(broken), line, "expected a number"
    if kind == "nan":
        broken, line = _replace_value(lines, "NaN")
        return "\n".join(broken), line, "finite"
    if kind == "zero_frames":
        i = next(i for i, line in enumerate(lines) if line.strip().startswith("Frames:"))
        return "\n".join(lines[:i] + ["Frames: 0"] + lines[i + 1:frames[0]]), i + 1, "zero frames"
    if kind == "extra_frame":
        i = next(i for i, line in enumerate(lines) if line.strip().startswith("Frames:"))
        return "\n".join(lines[:i] + [f"Frames: {len(frames) - 1}"] + lines[i + 1:]), \
            frames[-1] + 1, "more frame lines"
    if kind == "unknown_channel":
        i = next(i for i, line in enumerate(lines) if "Xrotation" in line)
        return "\n".join(lines[:i] + [lines[i].replace("Xrotation", "Xrotaton", 1)]
                         + lines[i + 1:]), i + 1, "unknown channel name 'Xrotaton'"
    if kind == "duplicate_joint":
        joints = [i for i, line in enumerate(lines) if line.split()[:1] == ["JOINT"]]
        first = lines[joints[0]].split()[1]
        i = joints[1]
        return "\n".join(lines[:i] + [re.sub(r"JOINT\s+\S+", f"JOINT {first}", lines[i])]
                         + lines[i + 1:]), i + 1, "duplicate joint name"
    if kind == "missing_motion":
        motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
        return "\n".join(lines[:motion]), motion, "expected MOTION"
    raise AssertionError(kind)


BROKEN_KINDS = ["truncated", "truncated_hierarchy", "missing_value", "non_numeric", "nan",
                "zero_frames", "extra_frame", "unknown_channel", "duplicate_joint",
                "missing_motion"]


@needs_shared
@pytest.mark.parametrize("kind", BROKEN_KINDS)
@pytest.mark.parametrize("path", BVH_FILES, ids=ids(BVH_FILES))
def test_broken_variant_fails_with_file_and_line(path, kind, tmp_path):
    text, line, words = make_broken(kind, path.read_text(encoding="utf-8"))
    broken = tmp_path / path.name
    broken.write_text(text)
    with pytest.raises(MotionError) as info:
        read_bvh(broken)
    message = str(info.value)
    assert "\n" not in message
    match = re.match(rf"{re.escape(str(broken))}:(\d+): ", message)
    assert match, message
    assert 1 <= int(match.group(1)) <= len(text.splitlines()), message
    if line is not None:
        assert int(match.group(1)) == line, message
    assert words in message, message


def test_syntax_details(tmp_path):
    """Braces on the same line, lower-case channel names, a JOINT without children, CRLF."""
    path = tmp_path / "tiny.bvh"
    path.write_bytes(b"HIERARCHY\r\nROOT hips { OFFSET 0 0 0 CHANNELS 6 xposition yposition "
                     b"zposition zrotation xrotation yrotation\r\n JOINT spine { OFFSET 0 10 0 "
                     b"CHANNELS 3 Zrotation Xrotation Yrotation } }\r\nMOTION\r\nFrames: 2\r\n"
                     b"Frame Time: 0.5\r\n0 90 0 0 0 0 90 0 0\r\n\r\n0 90 0 0 0 0 0 0 0\r\n")
    clip = read_bvh(path, units="cm")
    assert clip.joint_names == ("hips", "spine") and not clip.end_sites.any()
    assert clip.fps == 2.0 and clip.frame_count == 2
    world = clip.world_positions()
    assert np.allclose(world[:, 0], [[0, 0, 0.9]] * 2)
    assert np.allclose(world[:, 1], [[0, 0, 1.0]] * 2)  # Z-rotation of the file turns about +X
    assert np.allclose(clip.local_rot[0, 1], Rotation.from_rotvec([np.pi / 2, 0, 0]).as_quat())
    # a leaf joint without End Site is written without one and reads back the same
    out = tmp_path / "out.bvh"
    write_bvh(clip, out)
    assert "End Site" not in out.read_text()
    assert_same_motion(clip, read_bvh(out))


def test_position_channels_replace_offset_components(tmp_path):
    path = tmp_path / "positions.bvh"
    path.write_text("HIERARCHY\nROOT a\n{\n OFFSET 5 6 7\n CHANNELS 1 Yposition\n JOINT b\n {\n"
                    "  OFFSET 1 2 3\n  CHANNELS 2 Xposition Zrotation\n  End Site\n  {\n"
                    "   OFFSET 0 4 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n"
                    "100 20 0\n")
    clip = read_bvh(path, units="cm", up="y")
    m = file_to_world("y")
    world_file = clip.world_positions()[0] @ m / 0.01
    assert np.allclose(world_file, [[5, 100, 7], [25, 102, 10], [25, 106, 10]])
    assert clip.joint_names == ("a", "b", "b_end") and list(clip.end_sites) == [0, 0, 1]


@needs_shared
@pytest.mark.parametrize("kind", BROKEN_KINDS)
def test_inspect_reports_broken_variants_in_one_line(kind, tmp_path, capsys):
    from diffwalk.cli import main

    source = SHARED / "cmu_maxfriendly_bvh11" / "131_03.bvh"
    text, _, words = make_broken(kind, source.read_text())
    broken = tmp_path / source.name
    broken.write_text(text)
    assert main(["inspect", str(broken), "--format", "json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.splitlines()) == 1
    assert "Traceback" not in captured.err
    assert f"{broken}:" in captured.err and words in captured.err


@needs_shared
def test_walkers_and_runners_face_where_they_go():
    """Axes, handedness and left/right survive reading: the facing from the hips agrees with the
    direction of travel in every plain walk and run of MANIFEST.md."""
    from diffwalk.motion import canonical_joints, read
    from diffwalk.motion.summary import facing

    plain = {path: row for path, row in manifest_rows().items()
             if re.search(r"\b(walk|run)\b", row[9]) and "stylised" not in row[9]}
    assert len(plain) >= 10
    for path, row in plain.items():
        clip = read(SHARED / path)
        world = clip.world_positions()
        joints = canonical_joints(clip.joint_names)
        pelvis = world[:, clip.joint_index(joints["hips"]), :2]
        window = int(0.5 * clip.fps)  # travel direction over half a second
        travel = pelvis[window:] - pelvis[:-window]
        direction = np.arctan2(travel[:, 1], travel[:, 0])
        heading = facing(clip, world, joints)[:-window]
        assert np.mean(np.cos(direction - heading)) > 0.9, path
        if "turn left" in row[9]:  # a left turn turns counter-clockwise seen from above
            assert np.degrees(np.unwrap(heading)[-1] - heading[0]) > 45.0, path
