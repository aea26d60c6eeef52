"""Preferences (per install) and the scene's search state and hits."""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty,
                       FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

# The preferences id: the package name, whatever the zip or the extension
# platform made it (mocapdb_blender, bl_ext.user_default.mocapdb_blender).
ADDON_ID = __package__


def prefs(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    return addon.preferences if addon else None


class Preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    server_url: StringProperty(
        name="Server URL", default="http://127.0.0.1:8080",
        description="Where 'mocapdb serve' listens")
    token: StringProperty(
        name="Token", subtype="PASSWORD", default="",
        description="The server's --token (sent as 'Authorization: Bearer')")
    timeout_query: FloatProperty(
        name="Query timeout (s)", default=30.0, min=1.0, max=600.0,
        description="How long a search may take before it is given up")
    timeout_export: FloatProperty(
        name="Export timeout (s)", default=120.0, min=1.0, max=3600.0,
        description="How long a retargeted or plain export may take")

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "server_url")
        col.prop(self, "token")
        row = col.row()
        row.prop(self, "timeout_query")
        row.prop(self, "timeout_export")
        col.operator("mocapdb.check_server", icon="URL")


class Hit(bpy.types.PropertyGroup):
    rank: IntProperty()
    take_id: IntProperty()
    take: StringProperty()
    session: StringProperty()
    start_s: FloatProperty()
    end_s: FloatProperty()
    start_frame: IntProperty()
    end_frame: IntProperty()
    score: FloatProperty()
    match: FloatProperty(default=-1.0)  # the server's match figure, if any
    distance: FloatProperty()
    space: StringProperty()


class SceneState(bpy.types.PropertyGroup):
    k: IntProperty(name="k", default=10, min=1, max=100,
                   description="How many distinct hits to ask for")
    space: EnumProperty(
        name="Space", default="both",
        items=[("both", "Both", "Latents and codes"),
               ("latent", "Latent", "Continuous latents (FLANN)"),
               ("codes", "Codes", "Codebook indices (VQ)")])
    session: StringProperty(name="Session",
                            description="Only hits from this session")
    label: StringProperty(name="Label",
                          description="Only takes with this label "
                                      "(key=value or value)")
    mirror: BoolProperty(name="Mirrored",
                         description="Also find the mirrored motion")
    range_source: EnumProperty(
        name="Range", default="AUTO",
        items=[("AUTO", "Auto", "The preview range when it is on, else the "
                "scene range"),
               ("SCENE", "Scene", "The scene's frame range"),
               ("PREVIEW", "Preview", "The preview range")])
    old_action: EnumProperty(
        name="Old action", default="NLA",
        items=[("NLA", "Push to NLA", "Keep the armature's old action as a "
                "muted NLA track"),
               ("KEEP", "Keep", "Keep the old action in the file (fake user) "
                "without an NLA track")])
    hits: CollectionProperty(type=Hit)
    hit_index: IntProperty(name="Hit", default=0)
    status: StringProperty(name="Status")
    busy: StringProperty(name="Busy")  # what a running job does, or ""


classes = [Preferences, Hit, SceneState]
