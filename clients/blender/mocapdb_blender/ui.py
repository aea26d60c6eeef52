"""The sidebar panel (View3D > N > mocapdb) and the hit list."""

import bpy


class MOCAPDB_UL_hits(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data,
                  active_propname, index):
        split = layout.split(factor=0.56, align=True)
        split.label(text="%d  %s" % (item.rank, item.take))
        split = split.split(factor=0.6, align=True)
        split.label(text="%.1f-%.1f s" % (item.start_s, item.end_s))
        if item.match >= 0:  # the server's match figure, when it has one
            split.label(text="%.2f" % item.match)
        else:
            split.label(text="%.2f" % item.score)


class MOCAPDB_PT_panel(bpy.types.Panel):
    bl_label = "mocapdb"
    bl_idname = "MOCAPDB_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "mocapdb"

    def draw(self, context):
        state = context.scene.mocapdb
        layout = self.layout
        obj = context.active_object
        col = layout.column(align=True)
        if obj is not None and obj.type == "ARMATURE":
            act = obj.animation_data.action if obj.animation_data else None
            col.label(text="%s: %s" % (obj.name, act.name if act else
                                       "no action"), icon="ARMATURE_DATA")
        else:
            col.label(text="Select an armature", icon="INFO")
        col.prop(state, "range_source")
        row = col.row(align=True)
        row.prop(state, "k")
        row.prop(state, "space", text="")
        col.prop(state, "session")
        col.prop(state, "label")
        col.prop(state, "mirror")
        row = layout.row(align=True)
        row.scale_y = 1.3
        row.operator("mocapdb.find", icon="VIEWZOOM")
        if state.busy:
            row.operator("mocapdb.cancel", text="", icon="CANCEL")
        if state.status:
            layout.label(text=state.status)
        layout.template_list("MOCAPDB_UL_hits", "", state, "hits", state,
                             "hit_index", rows=5)
        if 0 <= state.hit_index < len(state.hits):
            h = state.hits[state.hit_index]
            box = layout.box()
            col = box.column(align=True)
            col.label(text=h.take, icon="ACTION")
            col.label(text="%s, %.2f-%.2f s (frames %d-%d)" % (
                h.session, h.start_s, h.end_s, h.start_frame, h.end_frame))
            col.label(text=("match %.2f" % h.match if h.match >= 0 else
                            "score %.3f" % h.score) +
                      ", distance %.2f, %s" % (h.distance, h.space))
            col = box.column(align=True)
            col.operator("mocapdb.apply", icon="ARMATURE_DATA")
            col.prop(state, "old_action", text="")
            col.operator("mocapdb.import_hit", icon="IMPORT")
            col.operator("mocapdb.open_in_browser", icon="URL")


classes = [MOCAPDB_UL_hits, MOCAPDB_PT_panel]
