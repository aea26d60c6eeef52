"""The add-on in Blender's UI (under Xvfb): the modal path end to end,
and the panel's screenshot.

xvfb-run -s '-screen 0 1280x800x24' blender --factory-startup \
    --enable-event-simulate --window-geometry 0 0 1100 720 EMPTY.blend \
    --python tests/blender/panel_ui.py -- \
    --addon-dir clients/blender --server URL --token T --bvh CMU.bvh \
    --out PNG [--widen 170]

(tests/blender/run_addon_test.sh runs it so.)

Clicks are simulated by invoking the operators (INVOKE_DEFAULT) in the 3D
view: the find turns modal and a timer drains its worker thread. Exits 0
when the hits arrived and the hit was applied that way, 1 otherwise.
"""

import argparse
import os
import sys
import time
import traceback

import addon_utils
import bpy

argv = sys.argv[sys.argv.index("--") + 1:]
p = argparse.ArgumentParser()
p.add_argument("--addon-dir", required=True)
p.add_argument("--server", required=True)
p.add_argument("--token", default="")
p.add_argument("--bvh", required=True)
p.add_argument("--session", default="")
p.add_argument("--out", required=True)
p.add_argument("--tab-offset", type=int, default=190,
               help="pixels from the sidebar's top to the mocapdb tab")
p.add_argument("--widen", type=int, default=0,
               help="drag the sidebar this many pixels wider")
p.add_argument("--scale", type=float, default=1.0,
               help="scale the screenshot by this")
a = p.parse_args(argv)


def quit(code, why):
    print("panel_ui: %s" % why, flush=True)
    os._exit(code)  # bpy.ops.wm.quit_blender would ask to save


def view3d():
    win = bpy.context.window_manager.windows[0]
    for area in win.screen.areas:
        if area.type == "VIEW_3D":
            region = [r for r in area.regions if r.type == "WINDOW"][0]
            return win, area, region
    raise RuntimeError("no 3D view")


steps = []
deadline = [0.0]


def step():
    try:
        if not steps:
            return None
        r = steps[0]()
        if r is True:  # done: next step
            steps.pop(0)
            deadline[0] = time.monotonic() + 60
        elif time.monotonic() > deadline[0]:
            quit(1, "timed out in step %s" % steps[0].__name__)
        return 0.2
    except Exception:
        traceback.print_exc()
        quit(1, "failed")


def setup():
    sys.path.insert(0, a.addon_dir)
    mod = addon_utils.enable("mocapdb_blender", default_set=True)
    if mod is None:
        quit(1, "enable failed")
    prefs = bpy.context.preferences.addons["mocapdb_blender"].preferences
    prefs.server_url = a.server
    prefs.token = a.token
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        bpy.ops.import_anim.bvh(filepath=a.bvh, update_scene_fps=True,
                                update_scene_duration=True, global_scale=0.06)
    scene = bpy.context.scene
    scene.frame_start = 1
    scene.frame_end = 480
    scene.mocapdb.k = 8
    scene.mocapdb.session = a.session
    space = area.spaces.active
    space.show_region_ui = True
    space.overlay.show_floor = True
    return True


def sidebar_tab():
    # Blender 4.x can set the sidebar's tab; 3.4 cannot, so click on it
    # (needs --enable-event-simulate). The tab strip is the region's right
    # edge; mocapdb comes after Item, Tool and View.
    win, area, region = view3d()
    ui = [r for r in area.regions if r.type == "UI"][0]
    if hasattr(ui, "active_panel_category"):
        ui.active_panel_category = "mocapdb"
        return True
    x = ui.x + ui.width - 8
    y = ui.y + ui.height - a.tab_offset
    win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    win.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    win.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
    return True


drag = [0]


def widen():
    # Drag the sidebar's left edge, one mouse event a tick.
    if a.widen <= 0:
        return True
    win, area, region = view3d()
    ui = [r for r in area.regions if r.type == "UI"][0]
    i = drag[0]
    drag[0] += 1
    x0 = getattr(widen, "x0", None)
    if x0 is None:
        widen.x0 = x0 = ui.x + 8
        widen.y0 = ui.y + ui.height // 2
    y = widen.y0
    if i == 0:
        win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x0, y=y)
    elif i == 1:
        win.event_simulate(type="LEFTMOUSE", value="PRESS", x=x0, y=y)
    elif i < 12:
        win.event_simulate(type="MOUSEMOVE", value="NOTHING",
                           x=x0 - a.widen * (i - 1) // 10, y=y)
    else:
        win.event_simulate(type="LEFTMOUSE", value="RELEASE",
                           x=x0 - a.widen, y=y)
        print("panel_ui: sidebar %d -> %d px wide" % (a.widen, ui.width))
        return True
    return False


def find_cancelled():
    # Esc or the panel's Cancel: the modal drops the job at its next tick.
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        r = bpy.ops.mocapdb.find("INVOKE_DEFAULT")
        if "RUNNING_MODAL" not in r:
            quit(1, "find did not turn modal: %s" % r)
        bpy.ops.mocapdb.cancel()
    return True


def wait_cancelled():
    s = bpy.context.scene.mocapdb
    if s.busy:
        return False
    if s.status != "find: cancelled" or len(s.hits) != 0:
        quit(1, "cancel: status %r, %d hits" % (s.status, len(s.hits)))
    print("panel_ui: cancelled: %s" % s.status)
    return True


def find():
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        r = bpy.ops.mocapdb.find("INVOKE_DEFAULT")
    if "RUNNING_MODAL" not in r:
        quit(1, "find did not turn modal: %s" % r)
    print("panel_ui: find is modal, busy=%r" % bpy.context.scene.mocapdb.busy)
    return True


def wait_hits():
    s = bpy.context.scene.mocapdb
    if s.busy:
        return False
    if len(s.hits) == 0:
        quit(1, "no hits: %s" % s.status)
    print("panel_ui: %d hits through the timer (%s)" % (len(s.hits), s.status))
    return True


def apply_hit():
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        r = bpy.ops.mocapdb.apply("INVOKE_DEFAULT")
    if "RUNNING_MODAL" not in r:
        quit(1, "apply did not turn modal: %s" % r)
    return True


def wait_applied():
    s = bpy.context.scene.mocapdb
    if s.busy:
        return False
    if not s.status.startswith("applied"):
        quit(1, "apply failed: %s" % s.status)
    print("panel_ui: %s" % s.status)
    scene = bpy.context.scene
    scene.frame_set(60)
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        bpy.ops.view3d.view_all(center=False)
    # Move the figure left of the sidebar (it overlaps the view).
    from mathutils import Vector
    r3d = area.spaces.active.region_3d
    r3d.view_distance *= 1.15
    r3d.view_location += r3d.view_rotation @ Vector(
        (0.3 * r3d.view_distance, 0.0, 0.0))
    return True


shots = [0]


def shoot():
    shots[0] += 1
    if shots[0] < 3:  # let the UI redraw first
        return False
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        bpy.ops.screen.screenshot_area(filepath=a.out)
    if a.scale != 1.0:
        img = bpy.data.images.load(a.out)
        img.scale(int(img.size[0] * a.scale), int(img.size[1] * a.scale))
        img.filepath_raw = a.out
        img.file_format = "PNG"
        img.save()
    print("panel_ui: wrote %s (%d bytes)" % (a.out, os.path.getsize(a.out)))
    quit(0, "ok")


steps.extend([setup, sidebar_tab, widen, find_cancelled,
              wait_cancelled, find, wait_hits, apply_hit, wait_applied,
              shoot])
deadline[0] = time.monotonic() + 60
bpy.app.timers.register(step, first_interval=1.0)
