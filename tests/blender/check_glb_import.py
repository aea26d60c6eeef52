# Imports mocapdb's .glb exports with Blender's own glTF importer and
# checks each against what mocapdb computed: the armature's bone names, the
# action's key count and duration, and every joint's world position (pose
# bone heads) at every key, within a tolerance.
#
#   blender -b --factory-startup --python-exit-code 1 \
#       --python tests/blender/check_glb_import.py -- MANIFEST.json
#
# MANIFEST.json: {"tolerance_m": 0.001, "cases": [{"name", "glb", "fps",
# "joints": [names], "times_s": [per key], "positions": [[[x, y, z] per
# joint] per key] (glTF metres, Y up)}]}. Exits 1 naming every failure.
import json
import sys

# Blender 3.4.1's glTF importer uses numpy.bool, gone in NumPy 1.24 (Debian
# 12 ships 1.24): the alias it meant.
import numpy

if "bool" not in vars(numpy):  # hasattr would warn
    numpy.bool = bool

import bpy  # noqa: E402


def gltf_from_blender(v):
    # The importer turns glTF's Y-up into Blender's Z-up: (x, y, z) ->
    # (x, -z, y); this is its inverse.
    return (v[0], v[2], -v[1])


def check_case(case, tolerance):
    errors = []
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    fps = case["fps"]
    # Keys land on frame = time * scene fps (the importer's rule), so at the
    # export's own rate every key is a whole frame.
    scene.render.fps = int(round(fps))
    scene.render.fps_base = round(fps) / fps
    result = bpy.ops.import_scene.gltf(filepath=case["glb"])
    if "FINISHED" not in result:
        return ["import did not finish: %s" % (result,)]
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        return ["%d armatures, not 1" % len(arms)]
    arm = arms[0]
    names = [b.name for b in arm.data.bones]
    if sorted(names) != sorted(case["joints"]):
        errors.append("bones %s differ from joints %s" % (names, case["joints"]))
        return errors
    action = arm.animation_data.action if arm.animation_data else None
    if action is None:
        return ["the armature has no action"]
    keys = set()
    for fc in action.fcurves:
        for kp in fc.keyframe_points:
            keys.add(round(kp.co[0], 3))
    times = case["times_s"]
    if len(keys) != len(times):
        errors.append("%d keyed frames, expected %d" % (len(keys), len(times)))
    start, end = action.frame_range
    duration = (end - start) / (scene.render.fps / scene.render.fps_base)
    if abs(duration - (times[-1] - times[0])) > 1e-4:
        errors.append("duration %.6f s, expected %.6f s"
                      % (duration, times[-1] - times[0]))
    worst, where = 0.0, ""
    for k, t in enumerate(times):
        frame = t * scene.render.fps / scene.render.fps_base
        whole = int(frame // 1)
        scene.frame_set(whole, subframe=frame - whole)
        for j, name in enumerate(case["joints"]):
            p = gltf_from_blender(arm.matrix_world @ arm.pose.bones[name].head)
            want = case["positions"][k][j]
            d = sum((p[i] - want[i]) ** 2 for i in range(3)) ** 0.5
            if d > worst:
                worst, where = d, "key %d (%.4f s) joint %s" % (k, t, name)
    print("[blender] %s: %d bones, %d keys, %.3f s, worst %.3g m at %s"
          % (case["name"], len(names), len(keys), duration, worst, where))
    if worst > tolerance:
        errors.append("joint positions off by %.4g m (> %g) at %s"
                      % (worst, tolerance, where))
    return errors


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if len(argv) != 1:
        print("usage: blender -b --python check_glb_import.py -- MANIFEST.json")
        sys.exit(2)
    with open(argv[0]) as f:
        manifest = json.load(f)
    failed = []
    for case in manifest["cases"]:
        for e in check_case(case, manifest["tolerance_m"]):
            failed.append("%s: %s" % (case["name"], e))
    for line in failed:
        print("[blender] FAIL " + line)
    if failed:
        sys.exit(1)
    print("[blender] all %d cases agree" % len(manifest["cases"]))


main()
