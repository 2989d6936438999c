"""Run by Blender's Python module (``bpy``, outside the test's venv): import a BVH and a GLB
with Blender's own importers and print what Blender reads, as JSON on the last line.

    python -S blender_check.py MOTION.bvh MOTION.glb FPS FRAME [FRAME ...]

BVH: the armature's bones (name, parent), the action's frame range, the scene's frame rate
after the import (``update_scene_fps``), and per sampled frame (0-based) every bone's head in
world coordinates (Blender: Z up; the importer's default axes, -Z forward, Y up; scale 0.01:
the file is in centimetres). GLB: per object (node) its parent and per sampled frame its world
translation and rotation matrix, with the scene at FPS so that every key lands on a frame; the
frame of the first key is reported too.
"""

import json
import sys

import bpy


def main():
    bvh, glb, fps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    frames = [int(f) for f in sys.argv[4:]]
    out = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.import_anim.bvh(filepath=bvh, global_scale=0.01, frame_start=1, use_fps_scale=False,
                            update_scene_fps=True, update_scene_duration=True, rotate_mode="NATIVE")
    arm = [o for o in scene.objects if o.type == "ARMATURE"][0]
    action = arm.animation_data.action
    start, end = (int(round(v)) for v in action.frame_range)
    b = {"bones": [[bone.name, bone.parent.name if bone.parent else None] for bone in arm.data.bones],
         "frame_start": start, "frame_end": end, "fps": scene.render.fps / scene.render.fps_base, "heads": {}}
    for f in frames:
        scene.frame_set(start + f)
        b["heads"][f] = {pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
    out["bvh"] = b

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps, 1.0
    bpy.ops.import_scene.gltf(filepath=glb)
    objs = list(scene.objects)
    first = None
    key_counts = {}
    for o in objs:
        ad = o.animation_data
        if ad and ad.action:
            fcs = getattr(ad.action, "fcurves", None)
            if fcs is None:  # Blender 4.4+: layered actions
                fcs = [fc for layer in ad.action.layers for strip in layer.strips
                       for bag in strip.channelbags for fc in bag.fcurves]
            for fc in fcs:
                k = fc.keyframe_points
                key_counts[o.name] = max(key_counts.get(o.name, 0), len(k))
                if len(k):
                    first = k[0].co[0] if first is None else min(first, k[0].co[0])
    first = int(round(first))
    g = {"objects": [[o.name, o.parent.name if o.parent else None, o.type] for o in objs], "first_key_frame": first,
         "key_counts": key_counts, "pose": {}}
    for f in frames:
        scene.frame_set(first + f)
        g["pose"][f] = {o.name: [list(o.matrix_world.translation), [list(r) for r in o.matrix_world.to_3x3()]]
                        for o in objs}
    out["glb"] = g
    print(json.dumps(out))


main()
