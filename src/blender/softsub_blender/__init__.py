"""softsub for Blender: author a softsub scene, simulate it with the softsub command
line in the background, and import the run back.

Written by `softsub blender-addon`, which embeds this source in the binary, so the
add-on always matches the binary that wrote it (`params.json` inside the zip is that
binary's `softsub params --json`).
"""

bl_info = {
    "name": "softsub",
    "author": "softsub",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "View3D > Sidebar > softsub",
    "description": "Soft and viscous substances: export, simulate and import softsub scenes",
    "category": "Physics",
}

import bpy

from . import importer, params, ui


def register():
    for cls in params.classes() + ui.CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.softsub = bpy.props.PointerProperty(type=ui.SOFTSUB_PG_scene_settings)
    bpy.types.Object.softsub = bpy.props.PointerProperty(type=ui.SOFTSUB_PG_object_settings)
    if importer.on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(importer.on_frame_change)


def unregister():
    if importer.on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(importer.on_frame_change)
    del bpy.types.Object.softsub
    del bpy.types.Scene.softsub
    for cls in reversed(params.classes() + ui.CLASSES):
        bpy.utils.unregister_class(cls)
