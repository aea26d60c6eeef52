"""Operators under bpy.ops.mocapdb.*.

A request runs in a client.Job (a worker thread, no bpy). Called from the
UI (INVOKE_DEFAULT) an operator turns modal and a window-manager timer
drains the job on the main thread; Esc or the panel's Cancel drop it.
Called from a script (EXEC_DEFAULT) or under `blender -b` (where timers
never fire) it waits for the job: the synchronous path the tests use.
"""

import os
import tempfile
import types
import urllib.parse
import webbrowser

import bpy
from bpy.props import IntProperty

from . import anim, bvh, client, compat, props

_running = []  # live jobs (one per running operator)


def cancel_all():
    for job in _running:
        job.cancel()


def _settings(context):
    p = props.prefs(context)
    if p is None:  # not enabled through the preferences (a test's import)
        return "http://127.0.0.1:8080", "", 30.0, 120.0
    _check_online(p.server_url)
    return p.server_url, p.token, p.timeout_query, p.timeout_export


def _check_online(url):
    # Blender 4.2+ asks add-ons to stay offline unless the user allows
    # online access; a server on this machine is not "online".
    if getattr(bpy.app, "online_access", True):
        return
    host = urllib.parse.urlsplit(client.build_url(url, "/")).hostname or ""
    if host in ("localhost", "127.0.0.1", "::1") or host.startswith("127."):
        return
    raise ValueError("the server %s is not on this machine and Blender's "
                     "online access is off (Preferences > System > Network "
                     "> Allow Online Access)" % host)


def _armature(context):
    obj = context.active_object
    if obj is not None and obj.type == "ARMATURE":
        return obj
    return None


def _not_editing(arm):
    # In Edit Mode the bones' rest data is not written back yet.
    if arm.mode == "EDIT":
        raise ValueError("leave Edit Mode on '%s' first (Tab)" % arm.name)


def _frame_range(context, state):
    scene = context.scene
    preview = (state.range_source == "PREVIEW" or
               (state.range_source == "AUTO" and scene.use_preview_range))
    if preview:
        return scene.frame_preview_start, scene.frame_preview_end
    return scene.frame_start, scene.frame_end


def _fps(scene):
    return scene.render.fps / scene.render.fps_base


def _redraw(context):
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _selected_hit(state, index):
    if index < 0:
        index = state.hit_index
    if not 0 <= index < len(state.hits):
        return None
    return state.hits[index]


def _hit_name(hit):
    return "%s %.2f-%.2fs" % (hit.take, hit.start_s, hit.end_s)


def _export_params(hit):
    return {"start": "%.6f" % hit.start_s, "end": "%.6f" % hit.end_s}


def _one_token_names(text):
    """Blender's exporter writes bone names as they are; many BVH readers
    take a name as one token, so whitespace becomes '_' (as in
    anim.rest_skeleton, whose answer bvh.parse reads token by token)."""
    out = []
    for line in text.split("\n"):
        words = line.split()
        if len(words) > 2 and words[0] in ("ROOT", "JOINT"):
            indent = line[:len(line) - len(line.lstrip())]
            line = "%s%s %s" % (indent, words[0], "_".join(words[1:]))
        elif words and words[0] == "MOTION":
            out.append(line)
            out.extend(text.split("\n")[len(out):])
            break
        out.append(line)
    return "\n".join(out)


class _AsyncOperator:
    """begin() (main thread) returns a Job or None after reporting why;
    finish(job) (main thread) turns the job's result into Blender data."""

    _job = None
    _timer = None

    def begin(self, context):
        raise NotImplementedError

    def finish(self, context, job):
        raise NotImplementedError

    def _end(self, context, job):
        state = context.scene.mocapdb
        state.busy = ""
        if job in _running:
            _running.remove(job)
        if job.error is not None:
            state.status = str(job.error)
            self.report({"ERROR"}, str(job.error))
            return {"CANCELLED"}
        try:
            return self.finish(context, job)
        except (ValueError, bvh.BvhError) as e:
            state.status = str(e)
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}

    def _start(self, context):
        try:
            job = self.begin(context)
        except (ValueError, bvh.BvhError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return None
        if job is not None:
            _running.append(job)
            context.scene.mocapdb.busy = job.label
        return job

    def execute(self, context):
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        job.wait()
        return self._end(context, job)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        self._job = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        _redraw(context)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" or job.cancelled:
            job.cancel()
            self._stop_timer(context)
            state = context.scene.mocapdb
            state.busy = ""
            state.status = "%s: cancelled" % job.label
            if job in _running:
                _running.remove(job)
            self.report({"INFO"}, "mocapdb: %s cancelled" % job.label)
            _redraw(context)
            return {"CANCELLED"}
        if event.type == "TIMER" and job.done():
            self._stop_timer(context)
            r = self._end(context, job)
            _redraw(context)
            return r
        return {"PASS_THROUGH"}

    def _stop_timer(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None


class MOCAPDB_OT_find(_AsyncOperator, bpy.types.Operator):
    """Find motion like the active armature's action over the scene (or
    preview) range in the mocapdb library"""
    bl_idname = "mocapdb.find"
    bl_label = "Find similar motion"

    @classmethod
    def poll(cls, context):
        return _armature(context) is not None and not _running

    def begin(self, context):
        scene = context.scene
        state = scene.mocapdb
        arm = _armature(context)
        if arm is None:
            raise ValueError("select an armature first")
        _not_editing(arm)
        if arm.animation_data is None or arm.animation_data.action is None:
            raise ValueError("the armature '%s' has no action to search with"
                             % arm.name)
        first, last = _frame_range(context, state)
        fps = _fps(scene)
        seconds = (last - first + 1) / fps
        if seconds < 0.5:
            raise ValueError("the range is %.2f s (frames %d-%d); a query "
                             "needs at least 0.5 s" % (seconds, first, last))
        fd, path = tempfile.mkstemp(suffix=".bvh", prefix="mocapdb_query_")
        os.close(fd)
        try:
            # Blender's exporter reads context.object and context.scene only.
            ctx = types.SimpleNamespace(object=arm, scene=scene)
            compat.bvh_exporter().write_armature(
                ctx, path, frame_start=first, frame_end=last,
                global_scale=1.0, rotate_mode="NATIVE")
            with open(path, "r", encoding="utf-8") as f:
                body = _one_token_names(f.read()).encode("utf-8")
        finally:
            os.remove(path)
        params = {"k": state.k, "space": state.space,
                  "name": "%s %d-%d" % (arm.name, first, last)}
        if state.mirror:
            params["mirror"] = "true"
        if state.session.strip():
            params["session"] = state.session.strip()
        if state.label.strip():
            params["label"] = state.label.strip()
        base, token, timeout, _ = _settings(context)
        url = client.build_url(base, "/v1/query", params)
        state.status = "searching %.1f s of '%s'..." % (seconds, arm.name)
        return client.Job(lambda: client.request_json(
            "POST", url, body=body, content_type="application/x-bvh",
            token=token, timeout=timeout), label="find")

    def finish(self, context, job):
        state = context.scene.mocapdb
        answer = job.result
        state.hits.clear()
        for h in answer.get("hits", []):
            item = state.hits.add()
            item.rank = int(h.get("rank", len(state.hits)))
            item.take_id = int(h["take_id"])
            item.take = str(h.get("take", ""))
            item.session = str(h.get("session", ""))
            item.start_s = float(h["start_s"])
            item.end_s = float(h["end_s"])
            item.start_frame = int(h.get("start_frame", 0))
            item.end_frame = int(h.get("end_frame", 0))
            item.score = float(h.get("score", 0.0))
            item.distance = float(h.get("distance", 0.0))
            item.match = float(h["match"]) if "match" in h else -1.0
            item.space = str(h.get("space", ""))
        state.hit_index = 0
        ms = answer.get("timings_ms", {}).get("server", 0.0)
        if not state.hits:
            state.status = "no hits (%.0f ms)" % ms
            self.report({"WARNING"}, "mocapdb: no hits")
        else:
            top = state.hits[0]
            state.status = "%d hits in %.0f ms" % (len(state.hits), ms)
            self.report({"INFO"}, "mocapdb: %d hits; top: %s/%s"
                        % (len(state.hits), top.session, _hit_name(top)))
        return {"FINISHED"}


class MOCAPDB_OT_apply(_AsyncOperator, bpy.types.Operator):
    """Retarget the hit onto the active armature's skeleton (on the
    server) and make it the armature's action, at the scene's fps"""
    bl_idname = "mocapdb.apply"
    bl_label = "Apply to armature"

    index: IntProperty(name="Hit", default=-1,
                       description="Index in the hit list (-1: selected)")

    @classmethod
    def poll(cls, context):
        return (_armature(context) is not None and not _running and
                len(context.scene.mocapdb.hits) > 0)

    def begin(self, context):
        scene = context.scene
        state = scene.mocapdb
        hit = _selected_hit(state, self.index)
        if hit is None:
            raise ValueError("no hit selected: run Find similar motion")
        arm = _armature(context)
        if arm is None:
            raise ValueError("select the armature to apply the hit to")
        _not_editing(arm)
        skeleton, names = anim.rest_skeleton(arm, _fps(scene))
        body = bvh.write(skeleton).encode("utf-8")
        base, token, _, timeout = _settings(context)
        url = client.build_url(base, "/v1/takes/%d/export.bvh" % hit.take_id,
                               _export_params(hit))
        self._arm_name = arm.name
        self._names = names
        self._hit = (hit.session, hit.take, hit.start_s, hit.end_s)
        state.status = "retargeting %s onto '%s'..." % (_hit_name(hit),
                                                       arm.name)

        def work():
            data = client.request("POST", url, body=body,
                                  content_type="application/octet-stream",
                                  token=token, timeout=timeout)
            return bvh.parse(data.decode("utf-8", "replace"), "the answer")
        return client.Job(work, label="apply")

    def finish(self, context, job):
        scene = context.scene
        arm = bpy.data.objects.get(self._arm_name)
        if arm is None or arm.type != "ARMATURE":
            raise ValueError("the armature '%s' is gone" % self._arm_name)
        session, take, a, b = self._hit
        first, _ = _frame_range(context, scene.mocapdb)
        name = "%s_%s_%.2f-%.2f" % (session, take, a, b)
        action, frames = anim.write_action(
            arm, job.result, self._names, _fps(scene), first, name,
            scene.mocapdb.old_action)
        scene.mocapdb.status = "applied %s: %d frames" % (action.name, frames)
        self.report({"INFO"}, "mocapdb: '%s' on '%s', %d frames at %g fps"
                    % (action.name, arm.name, frames, _fps(scene)))
        return {"FINISHED"}


class MOCAPDB_OT_import(_AsyncOperator, bpy.types.Operator):
    """Import the hit on its own skeleton as a new armature"""
    bl_idname = "mocapdb.import_hit"
    bl_label = "Import as new armature"

    index: IntProperty(name="Hit", default=-1,
                       description="Index in the hit list (-1: selected)")

    @classmethod
    def poll(cls, context):
        return not _running and len(context.scene.mocapdb.hits) > 0

    def begin(self, context):
        state = context.scene.mocapdb
        hit = _selected_hit(state, self.index)
        if hit is None:
            raise ValueError("no hit selected: run Find similar motion")
        base, token, _, timeout = _settings(context)
        url = client.build_url(base, "/v1/takes/%d/export.bvh" % hit.take_id,
                               _export_params(hit))
        self._name = "%s_%s_%.2f-%.2f" % (hit.session, hit.take, hit.start_s,
                                          hit.end_s)
        state.status = "downloading %s..." % _hit_name(hit)

        def work():
            data = client.request("GET", url, token=token, timeout=timeout)
            bvh.parse(data.decode("utf-8", "replace"), "the answer")  # check
            d = tempfile.mkdtemp(prefix="mocapdb_")
            path = os.path.join(d, "hit.bvh")
            with open(path, "wb") as f:
                f.write(data)
            return path
        return client.Job(work, label="import")

    def finish(self, context, job):
        path = job.result
        try:
            compat.patch_bvh_importer()
            first, _ = _frame_range(context, context.scene.mocapdb)
            r = bpy.ops.import_anim.bvh(filepath=path, use_fps_scale=True,
                                        rotate_mode="NATIVE",
                                        frame_start=first)
        finally:
            os.remove(path)
            os.rmdir(os.path.dirname(path))
        if "FINISHED" not in r:
            raise ValueError("Blender's BVH importer failed on the hit")
        obj = context.view_layer.objects.active
        if obj is not None:
            obj.name = self._name[:63]
            if obj.animation_data and obj.animation_data.action:
                obj.animation_data.action.name = self._name[:63]
        context.scene.mocapdb.status = "imported %s" % self._name
        self.report({"INFO"}, "mocapdb: imported '%s'" % self._name)
        return {"FINISHED"}


class MOCAPDB_OT_open(bpy.types.Operator):
    """Open the hit's take page at its range in the browser UI"""
    bl_idname = "mocapdb.open_in_browser"
    bl_label = "Open in browser"

    index: IntProperty(name="Hit", default=-1)

    @classmethod
    def poll(cls, context):
        return len(context.scene.mocapdb.hits) > 0

    def execute(self, context):
        hit = _selected_hit(context.scene.mocapdb, self.index)
        if hit is None:
            self.report({"ERROR"}, "no hit selected")
            return {"CANCELLED"}
        p = props.prefs(context)
        base = client.build_url(p.server_url if p else
                                "http://127.0.0.1:8080", "/")
        url = "%s#/take/%d?start=%g&end=%g" % (base, hit.take_id,
                                               round(hit.start_s, 3),
                                               round(hit.end_s, 3))
        webbrowser.open(url)
        self.report({"INFO"}, "mocapdb: opened %s" % url)
        return {"FINISHED"}


class MOCAPDB_OT_cancel(bpy.types.Operator):
    """Stop waiting for the server (the answer is dropped)"""
    bl_idname = "mocapdb.cancel"
    bl_label = "Cancel"

    def execute(self, context):
        cancel_all()
        return {"FINISHED"}


class MOCAPDB_OT_check(_AsyncOperator, bpy.types.Operator):
    """Ask the server whether it is up and ready"""
    bl_idname = "mocapdb.check_server"
    bl_label = "Check server"

    def begin(self, context):
        base, token, timeout, _ = _settings(context)
        url = client.build_url(base, "/v1/ready")
        return client.Job(lambda: client.request_json(
            "GET", url, token=token, timeout=min(timeout, 10.0)),
            label="check")

    def finish(self, context, job):
        msg = "mocapdb: server ready: %s" % ", ".join(
            "%s %s" % (k, v) for k, v in sorted(job.result.items())
            if isinstance(v, (int, float, str)))
        context.scene.mocapdb.status = "server ready"
        self.report({"INFO"}, msg)
        return {"FINISHED"}


classes = [MOCAPDB_OT_find, MOCAPDB_OT_apply, MOCAPDB_OT_import,
           MOCAPDB_OT_open, MOCAPDB_OT_cancel, MOCAPDB_OT_check]
