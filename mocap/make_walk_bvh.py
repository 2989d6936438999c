"""Regenerate mocap/walk.bvh, the default clip of ``diffwalk imitate``, from DeepMimic's walk.

    python mocap/make_walk_bvh.py

Reads ``mocap/deepmimic/humanoid3d_walk.txt`` (DeepMimic's walk cycle, MIT licence) and writes
it with diffwalk's BVH writer: centimetres, Y up, facing and walking along +Z, ZXY rotation
channels; the humanoid3d skeleton with End Sites at the head top, toe tips and hands
(see diffwalk.motion.deepmimic).
"""

from pathlib import Path

from diffwalk.motion import read_deepmimic, write_bvh

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "deepmimic" / "humanoid3d_walk.txt"
TARGET = HERE / "walk.bvh"


def main() -> None:
    clip = read_deepmimic(SOURCE)
    write_bvh(clip, TARGET, units="cm", rotation_order="ZXY", up="y")
    print(f"wrote {TARGET}: {clip.frame_count} frames at {clip.fps:.4g} fps, "
          f"{clip.joint_count} joints and end sites")


if __name__ == "__main__":
    main()
