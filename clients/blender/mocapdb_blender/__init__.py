"""mocapdb for Blender: find motion like the active armature's in a
mocapdb library and put the hits on the armature (retargeted by the
server). Talks to `mocapdb serve` over HTTP; standard library only."""

bl_info = {
    "name": "mocapdb",
    "author": "mocapdb",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar (N) > mocapdb",
    "description": "Find similar motion in a mocapdb library and apply "
                   "the hits to your armature",
    "category": "Animation",
}

import bpy

from . import compat, operators, props, ui

_classes = props.classes + operators.classes + ui.classes


def register():
    for c in _classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.mocapdb = bpy.props.PointerProperty(type=props.SceneState)
    compat.apply()


def unregister():
    operators.cancel_all()
    compat.undo()
    del bpy.types.Scene.mocapdb
    for c in reversed(_classes):
        bpy.utils.unregister_class(c)
