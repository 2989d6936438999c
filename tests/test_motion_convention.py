"""Skeleton convention detection and the canonical joint maps in mocap/maps."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from diffwalk.motion import (CANONICAL_JOINTS, CONVENTIONS, canonical_joints, convention_map,
                             detect_convention, read)
from diffwalk.motion.convention import MAPS_DIR

SHARED = Path(__file__).resolve().parents[2] / "shared" / "mocap"
MOCAP = Path(__file__).resolve().parents[1] / "mocap"

# the skeleton convention of each clip, as MANIFEST.md describes it
EXPECTED = {
    "animtk_brynmawr/120_Nikki_FastWalk.bvh": "cmu",  # Hips/LeftUpLeg.../Spine1-4
    "animtk_brynmawr/AverageWalk_LOOP.bvh": "cmu_asf",
    "bandai_namco/dataset-1_run_normal_001.bvh": "bandai_namco",
    "bandai_namco/dataset-1_walk_normal_001.bvh": "bandai_namco",
    "bandai_namco/dataset-1_walk_normal_002.bvh": "bandai_namco",
    "bandai_namco/dataset-2_run_normal_001.bvh": "bandai_namco",
    "bandai_namco/dataset-2_walk-turn-left_normal_001.bvh": "bandai_namco",
    "mocapbank_20tab/test_mocapbank.bvh": "cmu",  # Biovision style
    "cmu_fairmotion/01_01.bvh": "cmu",
    "cmu_maxfriendly_bvh11/131_01.bvh": "cmu",
    "cmu_maxfriendly_bvh11/131_03.bvh": "cmu",
    "cmu_maxfriendly_bvh11/scaled_131_02.bvh": "cmu",
    "deepmimic/humanoid3d_run.txt": "deepmimic",
    "deepmimic/humanoid3d_walk.txt": "deepmimic",
    "xia_deepmotionediting/neutral_01_000.bvh": "cmu",
    "xia_deepmotionediting/neutral_16_000.bvh": "cmu",
    "xia_deepmotionediting/strutting_01_000.bvh": "cmu",
}


def test_maps_cover_every_convention_and_canonical_joint():
    assert sorted(p.stem for p in MAPS_DIR.glob("*.yaml")) == sorted(CONVENTIONS)
    for convention in CONVENTIONS:
        candidates = convention_map(convention)
        assert tuple(candidates) == CANONICAL_JOINTS
        assert candidates["hips"] and candidates["thigh_l"] and candidates["thigh_r"]


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} is absent")
@pytest.mark.parametrize("path", sorted(EXPECTED))
def test_detected_convention_of_every_shared_clip(path):
    if not (SHARED / path).is_file():  # ../shared grows and may be rearranged: check what is there
        pytest.skip(f"{path} is not in {SHARED}")
    clip = read(SHARED / path)
    convention = detect_convention(clip.joint_names)
    assert convention == EXPECTED[path]
    mapped = canonical_joints(clip.joint_names)
    wanted = [k for k, names in convention_map(convention).items() if names]
    assert sorted(mapped) == sorted(wanted)  # every joint the convention has is found
    assert len(set(mapped.values())) == len(mapped)  # no joint serves twice
    assert all(name in clip.joint_names for name in mapped.values())


def test_shipped_clips_conventions():
    assert detect_convention(read(MOCAP / "walk.bvh").joint_names) == "deepmimic"
    assert detect_convention(read(MOCAP / "cmu_fairmotion" / "01_01.bvh").joint_names) == "cmu"


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_each_convention_is_detected_from_its_own_names(convention):
    names = [candidates[0] for candidates in convention_map(convention).values() if candidates]
    assert detect_convention(names) == convention
    assert detect_convention(names[: len(names) // 2]) == "unknown"  # too few joints


def test_unknown_names_and_unknown_convention():
    assert detect_convention(["pelvis", "torso", "noggin"]) == "unknown"
    assert canonical_joints(["pelvis", "torso"]) == {}
    with pytest.raises(ValueError, match="unknown skeleton convention"):
        convention_map("blender")


def test_map_files_are_plain_yaml_with_known_keys():
    for path in MAPS_DIR.glob("*.yaml"):
        data = yaml.safe_load(path.read_text())
        assert set(data) == {"convention", "description", "joints"}
        assert data["convention"] == path.stem


def _mixamo_names(prefix: str) -> list[str]:
    return [prefix + n.split(":", 1)[1] for n in (c[0] for c in convention_map("mixamo").values() if c)]


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig1:", "Beta:", "rig|", ""])
def test_namespaces_do_not_hide_a_convention(prefix):
    names = _mixamo_names(prefix) + [prefix + "LeftShoulder", prefix + "RightShoulder", prefix + "HeadTop_End"]
    convention = detect_convention(names)
    # with a namespace the rig is Mixamo's; without one its names are the cmu map's too
    assert convention == ("cmu" if prefix == "" else "mixamo")
    mapped = canonical_joints(names)
    assert mapped["hips"] == prefix + "Hips"
    assert mapped["upper_arm_l"] == prefix + "LeftArm"  # not the clavicle
    assert mapped["thigh_r"] == prefix + "RightUpLeg"
    assert all(n in names for n in mapped.values())


def test_a_name_without_namespace_that_two_joints_share_is_not_guessed():
    names = _mixamo_names("A:") + ["B:Hips"]
    assert "hips" not in canonical_joints(names, "mixamo")  # A:Hips or B:Hips: neither is guessed
    assert canonical_joints(["mixamorig:Hips", "Beta:Hips"], "mixamo")["hips"] == "mixamorig:Hips"  # exact wins
