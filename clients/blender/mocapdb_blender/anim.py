"""Between Blender armatures and BVH: the rest skeleton out, a retargeted
motion in as a new action. Main thread only (bpy)."""

import math
import re

import bpy
from mathutils import Euler, Matrix, Quaternion, Vector

from . import bvh

DUMMY_ROOT = "mocapdb_root"


def _bvh_name(name, taken):
    # BVH names are one token: whitespace becomes '_', kept unique.
    base = re.sub(r"\s+", "_", name) or "bone"
    n, i = base, 1
    while n in taken:
        n = "%s_%d" % (base, i)
        i += 1
    taken.add(n)
    return n


def rest_skeleton(arm_obj, fps):
    """The armature's rest pose as a Bvh (armature space, one frame at
    rest) and the map BVH joint name -> bone name."""
    bones = list(arm_obj.data.bones)
    if not bones:
        raise ValueError("the armature '%s' has no bones" % arm_obj.name)
    out = bvh.Bvh()
    out.frame_time = 1.0 / fps
    names, taken = {}, set()
    index = {}
    roots = [b for b in bones if b.parent is None]
    if len(roots) > 1:
        # Several roots (IK targets, props): one dummy root above them, as
        # Blender's own exporter does; the server keeps it at rest.
        taken.add(DUMMY_ROOT)
        d = bvh.Joint(DUMMY_ROOT, -1)
        d.channels = ["Xposition", "Yposition", "Zposition",
                      "Zrotation", "Xrotation", "Yrotation"]
        out.joints.append(d)

    def add(bone, parent):
        j = bvh.Joint(_bvh_name(bone.name, taken), parent)
        names[j.name] = bone.name
        head = bone.head_local
        if bone.parent is not None:
            head = head - bone.parent.head_local
        j.offset = tuple(head)
        if parent < 0 or (len(roots) > 1 and bone.parent is None):
            j.channels = ["Xposition", "Yposition", "Zposition",
                          "Zrotation", "Xrotation", "Yrotation"]
        else:
            j.channels = ["Zrotation", "Xrotation", "Yrotation"]
        if not bone.children:
            j.end_site = tuple(bone.tail_local - bone.head_local)
        out.joints.append(j)
        index[bone.name] = len(out.joints) - 1
        for c in bone.children:
            add(c, index[bone.name])

    for r in roots:
        add(r, 0 if len(roots) > 1 else -1)
    _, width = out.channel_starts()
    frame = []
    for j in out.joints:
        for c in j.channels:
            # Position channels of a root carry its rest place.
            frame.append(j.offset["XYZ".index(c[0].upper())]
                         if c.lower().endswith("position") else 0.0)
    assert len(frame) == width
    out.frames = [frame]
    return out, names


def _local(joint, values):
    """A joint's local rotation (Quaternion) and position channels (Vector
    or None) from its channel values, degrees, in the listed order."""
    q = Quaternion()
    pos = None
    for c, v in zip(joint.channels, values):
        axis = c[0].upper()
        kind = c[1:].lower()
        if kind == "rotation":
            q = q @ Quaternion(Vector([axis == "X", axis == "Y", axis == "Z"]),
                               math.radians(v))
        elif kind == "position":
            if pos is None:
                pos = Vector(joint.offset)
            pos["XYZ".index(axis)] = v
    return q, pos


def _snap(ratio):
    """Frame-rate ratios within 0.1 % of a whole number (or of its inverse)
    are taken as exact: BVH frame times are rounded (CMU's 0.008333 s is
    120.0005 fps), and the sampled frames should land on source frames."""
    for r in (ratio, 1.0 / ratio):
        if r >= 1 and abs(r - round(r)) < 1e-3 * r:
            return float(round(r)) if r is ratio else 1.0 / round(r)
    return ratio


def sample(motion, fps_out):
    """Per output frame (at fps_out) per joint: (local Quaternion, position
    Vector or None), interpolated (slerp, lerp) between the source frames."""
    n = len(motion.frames)
    if n == 0:
        raise ValueError("the server's BVH has no frames")
    starts, _ = motion.channel_starts()
    per_frame = []
    for f in motion.frames:
        row = []
        for j, s in zip(motion.joints, starts):
            row.append(_local(j, f[s:s + len(j.channels)]))
        per_frame.append(row)
    ratio = _snap(fps_out * motion.frame_time)
    if ratio == 1.0:
        return per_frame
    count = int(math.floor((n - 1) * ratio + 1e-6)) + 1
    out = []
    for i in range(count):
        u = min(i / ratio, n - 1)
        a = int(math.floor(u))
        b = min(a + 1, n - 1)
        w = u - a
        row = []
        for (qa, pa), (qb, pb) in zip(per_frame[a], per_frame[b]):
            q = qa.slerp(qb, w) if w > 1e-9 else qa.copy()
            p = None if pa is None else pa.lerp(pb, w)
            row.append((q, p))
        out.append(row)
    return out


def _set_fcurve(action, path, index, group, frames, values):
    fc = action.fcurves.new(path, index=index, action_group=group)
    fc.keyframe_points.add(len(frames))
    co = [0.0] * (2 * len(frames))
    co[0::2] = frames
    co[1::2] = values
    fc.keyframe_points.foreach_set("co", co)
    for k in fc.keyframe_points:
        k.interpolation = "LINEAR"
    fc.update()


def write_action(arm_obj, motion, names, fps_out, frame_start, action_name,
                 old_action="NLA"):
    """Writes motion (a Bvh on the armature's rest skeleton, as
    rest_skeleton wrote it) as a new action on arm_obj at fps_out, keys
    from frame_start. old_action: 'NLA' (a muted NLA track) or 'KEEP'
    (fake user). Returns (action, frames)."""
    frames = sample(motion, fps_out)
    idx = motion.index()
    bones = arm_obj.data.bones
    # Each bone's rest frame in armature space (3x3) and head.
    rest = {b.name: (b.matrix_local.to_quaternion(), b.head_local.copy())
            for b in bones}
    dummy = idx.get(DUMMY_ROOT)
    missing = [b.name for b in bones
               if b.name not in names.values()]
    if missing:
        raise ValueError("the server's BVH lacks bones %s"
                         % ", ".join(missing[:5]))
    by_bone = {bone: idx[jn] for jn, bone in names.items() if jn in idx}
    if len(by_bone) != len(bones):
        lost = sorted(set(b.name for b in bones) - set(by_bone))
        raise ValueError("the server's BVH lacks joints for bones %s"
                         % ", ".join(lost[:5]))

    action = bpy.data.actions.new(action_name[:63])
    keys = [frame_start + i for i in range(len(frames))]
    for bone in bones:
        pb = arm_obj.pose.bones[bone.name]
        ji = by_bone[bone.name]
        rq, head = rest[bone.name]
        rqi = rq.inverted()
        rots, locs = [], []
        prev = None
        for row in frames:
            q, p = row[ji]
            if bone.parent is None and dummy is not None:
                dq, dp = row[dummy]
                q = dq @ q
                p = dp + dq @ (p if p is not None
                               else Vector(motion.joints[ji].offset))
            # BVH local turn L in armature axes -> pose basis R^-1 L R.
            basis = rqi @ q @ rq
            if prev is not None:
                basis.make_compatible(prev)
            prev = basis
            rots.append(basis)
            if bone.parent is None and p is not None:
                locs.append(rqi @ (p - head))
        group = bone.name
        esc = bpy.utils.escape_identifier(bone.name)
        mode = pb.rotation_mode
        if mode == "QUATERNION":
            path, comps = 'pose.bones["%s"].rotation_quaternion' % esc, \
                [tuple(q) for q in rots]
        elif mode == "AXIS_ANGLE":
            path = 'pose.bones["%s"].rotation_axis_angle' % esc
            comps = []
            for q in rots:
                axis, ang = q.to_axis_angle()
                comps.append((ang, *axis))
        else:
            path = 'pose.bones["%s"].rotation_euler' % esc
            comps, e = [], None
            for q in rots:
                e = q.to_euler(mode, e) if e is not None else q.to_euler(mode)
                comps.append(tuple(e))
        for c in range(len(comps[0])):
            _set_fcurve(action, path, c, group, keys, [v[c] for v in comps])
        if locs:
            lp = 'pose.bones["%s"].location' % esc
            for c in range(3):
                _set_fcurve(action, lp, c, group, keys, [v[c] for v in locs])

    ad = arm_obj.animation_data or arm_obj.animation_data_create()
    old = ad.action
    if old is not None:
        if old_action == "NLA":
            track = ad.nla_tracks.new()
            track.name = old.name
            track.strips.new(old.name, int(old.frame_range[0]), old)
            track.mute = True  # the new action plays alone
        else:
            old.use_fake_user = True
    ad.action = action
    return action, len(frames)
