"""The add-on end to end in headless Blender, against a running server.

blender -b --factory-startup --python-exit-code 1 \
    --python tests/blender/addon_test.py -- \
    --addon-dir clients/blender --server URL --token T --bvh CMU.bvh \
    [--onto-take ID]

Enables the add-on from the repo, imports the CMU BVH as the armature,
finds similar motion (synchronous path: timers never fire under -b),
applies hit 1 and checks the new action against the server's retargeted
BVH with forward kinematics written here (not the add-on's code).
"""

import argparse
import json
import math
import sys
import urllib.parse
import urllib.request

import addon_utils
import bpy
from mathutils import Matrix, Vector

ADDON = "mocapdb_blender"


def args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser()
    p.add_argument("--addon-dir", required=True)
    p.add_argument("--server", required=True)
    p.add_argument("--token", default="")
    p.add_argument("--bvh", required=True)
    p.add_argument("--session", default="bandai")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--glb", default="",
                   help="a glTF with meshes: Blender 3.4's importer needs "
                        "the add-on's numpy.bool fix")
    return p.parse_args(argv)


def check(cond, what):
    if not cond:
        raise AssertionError(what)
    print("ok:", what)


def expect_error(fn, fragment, what):
    try:
        fn()
    except RuntimeError as e:
        check(fragment in str(e), "%s: %r has %r" % (what, str(e), fragment))
        return
    raise AssertionError("%s: no error" % what)


# ---- independent FK of a BVH (degrees, channels in listed order)

def parse_bvh(text):
    toks = text.split()
    i = 0
    joints = []  # dicts: name, parent, offset, channels
    stack = []
    while toks[i] != "MOTION":
        t = toks[i]
        if t in ("ROOT", "JOINT"):
            joints.append({"name": toks[i + 1],
                           "parent": stack[-1] if stack else -1})
            stack.append(len(joints) - 1)
            i += 3  # name, {
            continue
        if t == "OFFSET" and toks[i - 1] == "{" and toks[i - 2] != "Site":
            joints[stack[-1]]["offset"] = Vector(
                [float(v) for v in toks[i + 1:i + 4]])
            i += 4
            continue
        if t == "CHANNELS":
            n = int(toks[i + 1])
            joints[stack[-1]]["channels"] = toks[i + 2:i + 2 + n]
            i += 2 + n
            continue
        if t == "End":
            i += 7  # End Site { OFFSET x y z
            i += 1  # }
            continue
        if t == "}":
            stack.pop()
        i += 1
    n = int(toks[i + 2])
    ft = float(toks[i + 5])
    vals = [float(v) for v in toks[i + 6:]]
    width = sum(len(j.get("channels", [])) for j in joints)
    assert len(vals) == n * width, (len(vals), n, width)
    return joints, ft, [vals[k * width:(k + 1) * width] for k in range(n)]


def fk(joints, frame):
    """World (BVH space) position of every joint in one frame."""
    world, out, c = [], {}, 0
    for j in joints:
        m_rot = Matrix.Identity(4)
        off = j["offset"].copy()
        for ch in j.get("channels", []):
            v = frame[c]
            c += 1
            if ch.endswith("rotation"):
                m_rot = m_rot @ Matrix.Rotation(math.radians(v), 4, ch[0])
            else:
                off["XYZ".index(ch[0])] = v
        local = Matrix.Translation(off) @ m_rot
        m = local if j["parent"] < 0 else world[j["parent"]] @ local
        world.append(m)
        out[j["name"]] = m.to_translation()
    return out


def http(url, token, body=None):
    req = urllib.request.Request(url, data=body,
                                 method="POST" if body else "GET")
    req.add_header("Authorization", "Bearer " + token)
    if body:
        req.add_header("Content-Type", "application/octet-stream")
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    with opener.open(req, timeout=120) as r:
        return r.read()


def main():
    a = args()
    sys.path.insert(0, a.addon_dir)

    def fail_enable(e):
        raise RuntimeError("enabling %s failed: %s" % (ADDON, e))
    mod = addon_utils.enable(ADDON, default_set=True, handle_error=fail_enable)
    check(mod is not None and ADDON in bpy.context.preferences.addons,
          "add-on enabled from %s" % a.addon_dir)
    check(hasattr(bpy.ops.mocapdb, "find"), "bpy.ops.mocapdb.find exists")
    prefs = bpy.context.preferences.addons[ADDON].preferences
    check(prefs.server_url == "http://127.0.0.1:8080", "default server URL")

    if a.glb:
        r = bpy.ops.import_scene.gltf(filepath=a.glb)
        check("FINISHED" in r and len(bpy.data.meshes) > 0,
              "glTF importer works on %s (numpy %s)"
              % (a.glb, __import__("numpy").__version__))
        for o in list(bpy.data.objects):
            bpy.data.objects.remove(o)

    # The CMU take as the armature (Blender 3.4's importer needs the 'rU'
    # patch the add-on installs).
    r = bpy.ops.import_anim.bvh(filepath=a.bvh, update_scene_fps=True,
                                update_scene_duration=True)
    check("FINISHED" in r, "imported %s" % a.bvh)
    arm = bpy.context.view_layer.objects.active
    check(arm is not None and arm.type == "ARMATURE", "armature is active")
    # A bone name with a space (BVH names are one token): the add-on sends
    # it as Chest_2 and maps it back.
    arm.data.bones["Chest2"].name = "Chest 2"
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    scene.frame_start = 1
    scene.frame_end = int(round(a.seconds * fps))
    old_action = arm.animation_data.action

    state = scene.mocapdb
    state.k = 5
    state.session = a.session

    # Server down, then 401, then the real server.
    prefs.server_url = "http://127.0.0.1:1"
    expect_error(bpy.ops.mocapdb.find, "connection refused", "server down")
    prefs.server_url = a.server
    prefs.token = "wrong-" + a.token
    expect_error(bpy.ops.mocapdb.find, "401", "bad token")
    prefs.token = a.token

    r = bpy.ops.mocapdb.check_server()
    check("FINISHED" in r, "check_server: ready")
    scene.frame_end = scene.frame_start + int(0.4 * fps) - 1
    expect_error(bpy.ops.mocapdb.find, "needs at least 0.5 s", "short range")
    scene.frame_end = int(round(a.seconds * fps))
    arm.animation_data.action = None
    expect_error(bpy.ops.mocapdb.find, "has no action", "no action")
    arm.animation_data.action = old_action

    # The space and mirror settings reach the server.
    state.space = "codes"
    state.mirror = True
    r = bpy.ops.mocapdb.find()
    check("FINISHED" in r and len(state.hits) >= 1 and
          all(x.space == "codes" for x in state.hits),
          "mirrored find in the codes space: %d hits, spaces %s"
          % (len(state.hits), sorted(set(x.space for x in state.hits))))
    state.space = "both"
    state.mirror = False

    r = bpy.ops.mocapdb.find()
    check("FINISHED" in r, "find finished")
    hits = list(state.hits)
    check(1 <= len(hits) <= 5, "%d hits (k=5)" % len(hits))
    check(all(h.session == a.session for h in hits),
          "every hit in session %s" % a.session)
    check(state.hit_index == 0, "top hit selected")
    h = hits[0]
    print("hit 1: %s/%s %.3f-%.3f s frames %d-%d score %.3f"
          % (h.session, h.take, h.start_s, h.end_s, h.start_frame,
             h.end_frame, h.score))

    # A 4xx carries the server's message.
    saved = h.end_s
    h.end_s = 1e6
    expect_error(lambda: bpy.ops.mocapdb.apply(index=0), "server error 4",
                 "range past the take")
    h.end_s = saved

    r = bpy.ops.mocapdb.apply(index=0)
    check("FINISHED" in r, "apply finished")
    action = arm.animation_data.action
    check(action is not None and action != old_action, "a new action")
    check(h.take in action.name, "action named after the hit: " + action.name)
    tracks = arm.animation_data.nla_tracks
    check(len(tracks) == 1 and tracks[0].strips[0].action == old_action,
          "old action pushed to the NLA")

    # The server's answer, fetched here, and FK on it.
    from mocapdb_blender import anim, bvh
    skel, _ = anim.rest_skeleton(arm, fps)
    q = urllib.parse.urlencode({"start": "%.6f" % h.start_s,
                                "end": "%.6f" % h.end_s})
    text = http("%s/v1/takes/%d/export.bvh?%s" % (a.server, h.take_id, q),
                a.token, bvh.write(skel).encode()).decode()
    joints, ft, frames = parse_bvh(text)
    n_src = len(frames)
    check(n_src == h.end_frame - h.start_frame,
          "server BVH has the hit's %d frames" % (h.end_frame - h.start_frame))
    ratio = fps * ft
    check(abs(ratio - round(ratio)) < 1e-3, "scene fps a multiple of take's")
    ratio = int(round(ratio))
    f0, f1 = action.frame_range
    n_out = int(round(f1 - f0)) + 1
    check(n_out == (n_src - 1) * ratio + 1,
          "action has the hit's frame count at %g fps: %d (%d at %g fps)"
          % (fps, n_out, n_src, 1 / ft))

    names = {j["name"]: j for j in joints}
    rest = fk(joints, frames[0])
    # Thigh + shin of the rest pose (CMU 131's names, or the other CMU
    # conversion's).
    for hip, knee, ankle in (("LeftHip", "LeftKnee", "LeftAnkle"),
                             ("LeftUpLeg", "LeftLeg", "LeftFoot")):
        if hip in rest:
            break
    leg = ((rest[hip] - rest[knee]).length +
           (rest[knee] - rest[ankle]).length)
    worst = 0.0
    for src in (0, n_src // 2, n_src - 1):
        scene.frame_set(int(round(f0)) + src * ratio)
        want = fk(joints, frames[src])
        for pb in arm.pose.bones:
            got = arm.matrix_world @ pb.head
            exp = arm.matrix_world @ want[pb.name.replace(" ", "_")]
            worst = max(worst, (got - exp).length)
    check(len(names) >= len(arm.pose.bones), "every bone in the answer")
    print("leg length %.3f; worst bone distance %.5f (%.4f %% of the leg)"
          % (leg, worst, 100 * worst / leg))
    check(worst <= 0.01 * leg, "bones within 1 %% of leg length (%.4f %%)"
          % (100 * worst / leg))
    # Cross-check: the same hit onto the CMU take as the library stores it
    # (the file's Y-up skeleton, ?onto=ID) and turned to Blender's Z-up as
    # the importer does, against the armature: says whether the server
    # treats the Blender-side rest skeleton (Z-up, bones' axes) as the file.
    takes = json.loads(http("%s/v1/takes?limit=500" % a.server,
                            a.token))["takes"]
    stem = a.bvh.rsplit("/", 1)[-1].rsplit(".", 1)[0]
    same = [t["id"] for t in takes if t["name"] == stem]
    if same:
        from bpy_extras.io_utils import axis_conversion
        conv = axis_conversion(from_forward="-Z", from_up="Y").to_4x4()
        q = urllib.parse.urlencode({"start": "%.6f" % h.start_s,
                                    "end": "%.6f" % h.end_s,
                                    "onto": same[0]})
        j2, _, fr2 = parse_bvh(http("%s/v1/takes/%d/export.bvh?%s" % (
            a.server, h.take_id, q), a.token).decode())
        cross = 0.0
        for src in (0, n_src // 2, n_src - 1):
            scene.frame_set(int(round(f0)) + src * ratio)
            want = fk(j2, fr2[src])
            for pb in arm.pose.bones:
                got = arm.matrix_world @ pb.head
                cross = max(cross, (got - conv @ want[
                    pb.name.replace(" ", "")]).length)
        print("cross-check onto take %d (the file's skeleton): worst %.4f "
              "(%.3f %% of the leg)" % (same[0], cross, 100 * cross / leg))
        # Measured 0.0 %: the route is axis-agnostic. Bound: the 1 %.
        check(cross <= 0.01 * leg, "armature's rest skeleton retargets as "
              "the file's skeleton (%.3f %%)" % (100 * cross / leg))

    # Hit 2 at 24 fps (resampled down: 30 -> 24), keeping the old action.
    if len(hits) >= 2:
        h2 = hits[1]
        scene.render.fps, scene.render.fps_base = 24, 1.0
        state.old_action = "KEEP"
        prev = arm.animation_data.action
        r = bpy.ops.mocapdb.apply(index=1)
        check("FINISHED" in r and arm.animation_data.action != prev,
              "hit 2 applied at 24 fps")
        check(prev.use_fake_user and len(arm.animation_data.nla_tracks) == 1,
              "old action kept with a fake user, no new NLA track")
        q = urllib.parse.urlencode({"start": "%.6f" % h2.start_s,
                                    "end": "%.6f" % h2.end_s})
        j3, ft3, fr3 = parse_bvh(http("%s/v1/takes/%d/export.bvh?%s" % (
            a.server, h2.take_id, q), a.token,
            bvh.write(anim.rest_skeleton(arm, 24.0)[0]).encode()).decode())
        src_fps = round(1.0 / ft3)
        e0, e1 = arm.animation_data.action.frame_range
        n24 = int(round(e1 - e0)) + 1
        want_n = (len(fr3) - 1) * 24 // src_fps + 1
        check(n24 == want_n, "%d frames at %d fps -> %d at 24 (want %d)"
              % (len(fr3), src_fps, n24, want_n))
        # Output frames that fall on source frames: i * src_fps / 24 whole.
        on = [i for i in range(n24) if (i * src_fps) % 24 == 0]
        worst2 = 0.0
        for i in (on[0], on[len(on) // 2], on[-1]):
            scene.frame_set(int(round(e0)) + i)
            want = fk(j3, fr3[i * src_fps // 24])
            for pb in arm.pose.bones:
                worst2 = max(worst2, (pb.head - want[
                    pb.name.replace(" ", "_")]).length)
        check(worst2 <= 0.01 * leg, "resampled bones within 1 %% of the leg "
              "(%.4f %%)" % (100 * worst2 / leg))
        scene.render.fps, scene.render.fps_base = 120, 1.0
        state.old_action = "NLA"

    # Import as new armature: the hit on its own skeleton, at scene fps.
    before = set(bpy.data.objects)
    r = bpy.ops.mocapdb.import_hit(index=0)
    check("FINISHED" in r, "import finished")
    new = [o for o in bpy.data.objects if o not in before]
    check(len(new) == 1 and new[0].type == "ARMATURE" and
          new[0].name.startswith("%s_%s" % (h.session, h.take)),
          "a new armature named after the hit: %s" % new[0].name)
    ia = new[0].animation_data.action
    g0, g1 = ia.frame_range
    # The importer scales the take's 30 fps to the scene's 120 by time.
    check(abs((g1 - g0) - (n_src - 1) * ratio) <= 1.0,
          "imported action spans the hit: %g frames" % (g1 - g0 + 1))
    check(len(new[0].data.bones) >= 20, "imported skeleton has %d bones"
          % len(new[0].data.bones))

    # Open in browser: the UI's take page at the range (web/app.js).
    import webbrowser
    opened = []
    webbrowser.open = lambda url, *x, **y: opened.append(url) or True
    r = bpy.ops.mocapdb.open_in_browser(index=0)
    want = "%s/#/take/%d?start=%g&end=%g" % (a.server, h.take_id,
                                            round(h.start_s, 3),
                                            round(h.end_s, 3))
    check(opened == [want], "opened %s" % opened)

    print(json.dumps({"hits": len(hits), "frames": n_out,
                      "worst_leg_pct": 100 * worst / leg}))


main()
