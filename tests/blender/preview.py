"""Renders the README's "From Blender" picture with Blender itself (Workbench,
headless): the add-on installed from the zip, a scene authored in code (a block of
honey and a ball of oil in a tank, a crate dropped on them), exported, simulated,
imported, and frame FRAME drawn from the scene's camera.

Usage: python preview.py ZIP SOFTSUB_BINARY WORKDIR OUT.png
(Blender's user folders should point inside WORKDIR: see tests/integration/blender.rs's run_bpy.)
"""

import math
import os
import sys

import bpy

zip_path, softsub, work, out_png = (os.path.abspath(a) for a in sys.argv[1:5])
FRAME = 36

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="softsub_blender")
bpy.context.preferences.addons["softsub_blender"].preferences.binary = softsub
scene = bpy.context.scene
S = scene.softsub
S.scene.Frames = FRAME
S.scene.Substeps = 8

bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0, 0, 5))
tank = bpy.context.active_object
tank.name = "tank"
tank.scale = (16.0, 10.0, 10.0)
tank.softsub.role = "CONTAINER"

bpy.ops.mesh.primitive_cube_add(size=1.0, location=(-3.5, 0.0, 3.0))
honey = bpy.context.active_object
honey.name = "honey"
honey.scale = (6.0, 6.0, 5.0)
honey.softsub.role = "FLUID"
honey.softsub.fill = "BOX"
honey.softsub.fluid.Viscosity = 0.8
honey.softsub.fluid.Colour = (1.0, 0.62, 0.08)

bpy.ops.mesh.primitive_uv_sphere_add(radius=2.6, location=(4.0, 0.0, 3.2))
oil = bpy.context.active_object
oil.name = "oil"
oil.softsub.role = "FLUID"
oil.softsub.fill = "MESH"
oil.softsub.generator.Spacing = 1.0
oil.softsub.fluid.Viscosity = 0.3
oil.softsub.fluid.Amplitude = 1.0
oil.softsub.fluid.Colour = (0.25, 0.45, 0.95)

bpy.ops.mesh.primitive_cube_add(size=2.0, location=(-3.0, 0.0, 7.6), rotation=(0.5, 0.3, 0.2))
crate = bpy.context.active_object
crate.name = "crate"
crate.softsub.role = "RIGID"
crate.softsub.rigid.Mass = 8.0
crate.softsub.rigid.Colour = (0.55, 0.4, 0.3)

bpy.ops.mesh.primitive_plane_add(size=60.0, location=(0, 0, -0.5))
bpy.context.active_object.name = "floor"

bpy.ops.object.camera_add(location=(0, -26, 11), rotation=(math.radians(72), 0, 0))
scene.camera = bpy.context.active_object
S.use_fluid_fluid = True

os.makedirs(work, exist_ok=True)
path = os.path.join(work, "fromblender.scene")
assert bpy.ops.softsub.export_scene(filepath=path) == {"FINISHED"} and S.check_ok, S.check_messages
print(S.check_messages)
assert bpy.ops.softsub.simulate(wait=True) == {"FINISHED"}
for o in list(bpy.data.objects):
    if o.name != "floor":
        bpy.data.objects.remove(o)
assert bpy.ops.softsub.import_run(directory=os.path.join(work, "fromblenderSim")) == {"FINISHED"}
scene.frame_set(FRAME)

r = scene.render
r.engine = "BLENDER_WORKBENCH"
r.resolution_x, r.resolution_y, r.resolution_percentage = 720, 405, 100
shading = scene.display.shading
shading.light = "STUDIO"
shading.color_type = "MATERIAL"
shading.show_shadows = True
shading.show_cavity = True
scene.display.render_aa = "8"
world = bpy.data.worlds.new("softsub")
world.color = (0.05, 0.05, 0.06)
scene.world = world
r.filepath = out_png
r.image_settings.file_format = "PNG"
r.image_settings.color_mode = "RGB"
r.image_settings.compression = 100
bpy.ops.render.render(write_still=True)
print("wrote", out_png)
