"""Driven by tests/integration/blender.rs in headless bpy: install the add-on from the zip that
`softsub blender-addon` wrote, author a scene in code, export it, check it, simulate
(cancel, resume), import the run, compare with the .sim frames, re-export.

Usage: python roundtrip.py ZIP SOFTSUB_BINARY WORKDIR
Prints `ok: ...` lines; any failed check raises (non-zero exit).
"""

import math
import os
import re
import sys
import time
import xml.etree.ElementTree as ET

import bpy
import numpy as np
from mathutils import Matrix, Quaternion, Vector

zip_path, softsub, work = (os.path.abspath(a) for a in sys.argv[1:4])
TOL = 1e-5


def ok(msg):
    print("ok:", msg, flush=True)


def to_blender(p):
    return (p[0], -p[2], p[1])


# ---------------------------------------------------------------- install from the zip
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="softsub_blender")
import softsub_blender  # noqa: E402  (installed just above)
from softsub_blender import run as sb_run  # noqa: E402

installed = os.path.dirname(softsub_blender.__file__)
assert os.path.abspath(installed).startswith(os.path.abspath(os.environ["BLENDER_USER_SCRIPTS"])), installed
bpy.context.preferences.addons["softsub_blender"].preferences.binary = softsub
ok(f"add-on installed from {os.path.basename(zip_path)} into {installed}")

# ---------------------------------------------------------------- author a scene
scene = bpy.context.scene
S = scene.softsub
# Enough substeps that the run is still going when it is cancelled after frame 0.
S.scene.Frames = 8
S.scene.Substeps = 400
S.scene.FramesPerSecond = 24

bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0, 0, 6))
box = bpy.context.active_object
box.name = "tank"
box.scale = (12.0, 8.0, 12.0)
box.softsub.role = "CONTAINER"
S.environment.NormalAttenuation = 0.4

# A box-filled fluid: a 4 x 3 x 2 lattice at spacing 1 (24 particles).
bpy.ops.mesh.primitive_cube_add(size=1.0, location=(-2.5, 0.5, 2.0))
honey = bpy.context.active_object
honey.name = "honey"
honey.scale = (3.0, 2.0, 1.0)
honey.softsub.role = "FLUID"
honey.softsub.fill = "BOX"
honey.softsub.generator.Spacing = 1.0
honey.softsub.fluid.Viscosity = 0.8
honey.softsub.fluid.Colour = (1.0, 0.7, 0.1)

# A mesh-filled fluid: a sphere, rotated (world-space mesh).
bpy.ops.mesh.primitive_uv_sphere_add(radius=1.6, location=(2.5, 0.0, 2.5), rotation=(0.3, 0.2, 0.0))
oil = bpy.context.active_object
oil.name = "oil"
oil.softsub.role = "FLUID"
oil.softsub.fill = "MESH"
oil.softsub.generator.Spacing = 0.8
oil.softsub.fluid.Colour = (0.2, 0.4, 0.9)
oil.softsub.fluid.ParticleSize = 0.8

# A dynamic rigid cube, turned about two axes, thrown sideways.
bpy.ops.mesh.primitive_cube_add(size=1.5, location=(0.0, 1.0, 5.5), rotation=(0.4, 0.0, 0.6))
cube = bpy.context.active_object
cube.name = "crate"
cube.softsub.role = "RIGID"
cube.softsub.rigid.Mass = 3.0
cube.softsub.rigid.ParticleSize = 0.5
# Its initial velocity comes from its animation: 1/24 along x in the first frame at
# 24 fps, so InitialLinearVelocity is "1 0 0" and its angular velocity 0.
cube.softsub.velocity_from_animation = True
scene.frame_set(scene.frame_start)
cube.keyframe_insert("location", frame=scene.frame_start)
cube.location.x += 1.0 / 24.0
cube.keyframe_insert("location", frame=scene.frame_start + 1)
cube.location.x -= 1.0 / 24.0
scene.frame_set(scene.frame_start)

bpy.ops.object.camera_add(location=(0, -30, 8), rotation=(math.radians(80), 0, 0))
scene.camera = bpy.context.active_object

S.use_fluid_fluid = True
S.fluid_fluid.Damping = 0.2
assert bpy.ops.softsub.pair_add() == {"FINISHED"}
pair = S.pairs[-1]
# A new pair starts as the interaction it overrides, not at zero forces.
assert pair.Damping == S.fluid_fluid.Damping and abs(pair.Damping - 0.2) < 1e-6, (pair.Damping, S.fluid_fluid.Damping)
assert pair.Function == S.fluid_fluid.Function and pair.Amplitude == S.fluid_fluid.Amplitude
pair.A, pair.B = "honey", "oil"
pair.Function = "Linear"
pair.Distance = 1.2
pair.Intercept, pair.Slope = 6.0, -5.0
pair.MinimumForce, pair.MaximumForce = 0.0, 5.0



class Layout:
    """Stands in for a panel's layout (headless Blender has no UI): records what the
    panel draws and checks that every property it shows exists."""

    def __init__(self, log):
        self.log = log

    def box(self):
        return Layout(self.log)

    row = column = box

    def prop(self, data, name, **kw):
        assert hasattr(data, name), (data, name)
        self.log.append(("prop", name))

    def label(self, text="", **kw):
        self.log.append(("label", text))

    def operator(self, idname, **kw):
        module, op = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), op), idname
        self.log.append(("operator", idname))
        return type("Props", (), {})()


def draw_panel(active):
    log = []
    bpy.context.view_layer.objects.active = active
    panel = softsub_blender.ui.SOFTSUB_PT_panel
    panel.draw(type("P", (), {"layout": Layout(log)})(), bpy.context)
    return log


for obj in (honey, oil, cube, box):
    drawn = draw_panel(obj)
    assert ("prop", "role") in drawn and ("operator", "softsub.export_scene") in drawn, drawn
assert ("prop", "Viscosity") in draw_panel(honey) and ("prop", "Mass") in draw_panel(cube)
ok("the sidebar panel draws every role's properties")

a_dir = os.path.join(work, "a")
os.makedirs(a_dir, exist_ok=True)
a_scene = os.path.join(a_dir, "blend.scene")
assert bpy.ops.softsub.export_scene(filepath=a_scene) == {"FINISHED"}
text_a = open(a_scene, encoding="utf-8").read()
print(text_a)
assert S.check_ok, S.check_messages
print(S.check_messages)

shown = [t for kind, t in draw_panel(honey) if kind == "label"]
assert any("will slump" in t for t in shown), shown
ok("softsub check's messages, its 'will it stand' warnings among them, show in the panel")

# The honey box: a lattice from its scene-space min corner, 4 x 3 x 2 points.
root = ET.fromstring(text_a)
b = root.find("Fluid[@Name='honey']/Box")
lo = [float(x) for x in b.get("Min").split()]
hi = [float(x) for x in b.get("Max").split()]
assert all(abs(l - e) < 1e-6 for l, e in zip(lo, (-4.0, 1.5, -1.5))), lo
assert all(abs(h - e) < 1e-6 for h, e in zip(hi, (-1.0, 2.5, 0.5))), hi
counts = {k: int(v) for k, v in re.findall(r"fluid `(\w+)`: (\d+) particles", S.check_messages)}
assert counts.get("honey") == 4 * 2 * 3, counts
# The sphere's count is what `softsub voxelize` fills the exported mesh with.
import subprocess  # noqa: E402

vox = subprocess.run([softsub, "voxelize", os.path.join(a_dir, "blend_meshes", "oil.obj"), "--spacing", "0.8"],
                     capture_output=True, text=True, check=True).stdout
assert counts.get("oil") == int(re.search(r"particles: (\d+)", vox).group(1)) > 20, (counts, vox)
assert re.search(r"object `crate` \(dynamic\): \d+ particles", S.check_messages), S.check_messages
crate_el = root.find("Object[@Name='crate']")
assert crate_el.get("InitialLinearVelocity") == "1 0 0", crate_el.attrib
assert crate_el.get("InitialAngularVelocity") == "0 0 0", crate_el.attrib
ok(f"exported {a_scene}; softsub check accepts it; its counts {counts}")

# ---------------------------------------------------------------- simulate: cancel, resume
sim_dir = os.path.join(a_dir, "blendSim")
assert bpy.ops.softsub.simulate() == {"FINISHED"}
job = sb_run.JOB
deadline = time.monotonic() + 120
while time.monotonic() < deadline:
    state, done, total = job.poll()
    if state != "running" or os.path.exists(os.path.join(sim_dir, "blend.0000.sim")):
        break
    time.sleep(0.002)
assert state == "running", f"the run ended ({state}) before it could be cancelled: {job.output()}"
assert bpy.ops.softsub.cancel() == {"FINISHED"}
assert S.run_state == "cancelled", (S.run_state, job.returncode, job.output())
assert S.run_done < S.scene.Frames, (S.run_done, job.output())
cancelled_at = S.run_done
ok(f"cancelled after frame {cancelled_at} of {S.scene.Frames} (exit {job.returncode})")
assert bpy.ops.softsub.simulate(resume=True, wait=True) == {"FINISHED"}
assert S.run_state == "done" and S.run_done == S.scene.Frames, (S.run_state, S.run_done, sb_run.JOB.output())
assert any("already complete" in l or "frames" in l for l in sb_run.JOB.output()), sb_run.JOB.output()
ok(f"resumed from frame {cancelled_at} to {S.run_done}: {sb_run.JOB.output()[-1]}")


# ---------------------------------------------------------------- import into an empty scene
def read_sim(frame):
    r = ET.parse(os.path.join(sim_dir, f"blend.{frame:04d}.sim")).getroot()
    fluids = {f.get("Name"): np.array(f.find("Particles").text.split(), dtype=np.float32).reshape(-1, 3)
              for f in r.iter("Fluid")}
    objects = {o.get("Name"): o.attrib for o in r.iter("Object")}
    return fluids, objects


for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
for m in list(bpy.data.meshes):
    bpy.data.meshes.remove(m)
assert bpy.ops.softsub.import_run(directory=sim_dir) == {"FINISHED"}
assert (scene.frame_start, scene.frame_end) == (0, S.scene.Frames), (scene.frame_start, scene.frame_end)
assert abs(scene.render.fps / scene.render.fps_base - 24.0) < 1e-9
honey, oil, crate = (bpy.data.objects[n] for n in ("honey", "oil", "crate"))
for obj, colour in ((honey, (1.0, 0.7, 0.1)), (oil, (0.2, 0.4, 0.9))):
    mat = obj.data.materials[0]
    assert np.allclose(mat.diffuse_color[:3], colour, atol=1e-6), (obj.name, mat.diffuse_color[:])

def world_points(obj):
    """The object's evaluated points in world space (an (n, 3) array)."""
    # A PLY-imported fluid is a vertex-only mesh (its modifier draws points from it);
    # a USD one is a point cloud read by a cache modifier: its evaluated geometry.
    ev = obj if obj.type == "MESH" else obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    attr = ev.data.attributes["position"]
    n = len(attr.data)
    local = np.empty(3 * n, dtype=np.float32)
    attr.data.foreach_get("vector", local)
    local = local.reshape(-1, 3).astype(np.float64)
    m = np.array(ev.matrix_world, dtype=np.float64)
    return local @ m[:3, :3].T + m[:3, 3], ev.data, m[:3, :3]


def attribute(data, name, n, width=1):
    a = data.attributes[name]
    out = np.empty(n * width, dtype=np.float32 if a.data_type.startswith("FLOAT") else np.int32)
    a.data.foreach_get("vector" if width == 3 else "value", out)
    return out


def compare_with_sim(label, frames, mesh_in_scene_axes=False):
    """Largest difference of the imported fluids' world positions and the crate's
    transform from the .sim frames. Blender's USD importer keeps a mesh's points in the
    stage's (scene) axes under a parent that turns Y-up into Z-up: its transform then
    acts on scene-axes points, and the comparison turns them first."""
    axes = Matrix(((1, 0, 0, 0), (0, 0, 1, 0), (0, -1, 0, 0), (0, 0, 0, 1)))
    honey, oil, crate = (bpy.data.objects[n] for n in ("honey", "oil", "crate"))
    worst = 0.0
    for frame in frames:
        scene.frame_set(frame)
        fluids, objects = read_sim(frame)
        for obj in (honey, oil):
            want = fluids[obj.name]
            got, data, m3 = world_points(obj)
            n = len(got)
            assert n == len(want), (label, obj.name, n, len(want))
            conv = np.stack([want[:, 0], -want[:, 2], want[:, 1]], axis=1)
            err = float(np.abs(got - conv).max())
            worst = max(worst, err)
            assert err <= TOL, (label, obj.name, frame, err)
            ply = softsub_blender.importer.read_ply(os.path.join(sim_dir, "ply", f"{obj.name}.{frame:04d}.ply"))
            ids = attribute(data, "id", n)
            assert np.array_equal(ids, ply["id"]), (label, obj.name, ids[:4], ply["id"][:4])
            # Attributes are in the object's space: turned into world space as its points are.
            vel = attribute(data, "velocity", n, 3).reshape(-1, 3) @ m3.T
            want_v = np.stack([ply["vx"], -ply["vz"], ply["vy"]], axis=1)
            assert np.abs(vel - want_v).max() <= TOL * max(1.0, float(np.abs(want_v).max())), (label, obj.name)
            size = attribute(data, "particle_size", n)
            assert np.allclose(size, obj.softsub.fluid.ParticleSize, rtol=1e-6), (label, obj.name, size[:3])
        o = objects["crate"]
        s = float(o["UniformScale"])
        pos = [float(x) for x in o["Position"].split()]
        x, y, z, w = (float(v) for v in o["Rotation"].split())
        want_m = (Matrix.Translation(to_blender(pos))
                  @ Quaternion((w, *to_blender((x, y, z)))).to_matrix().to_4x4()
                  @ Matrix.Diagonal((s, s, s, 1.0)))
        got_m = crate.matrix_world @ axes if mesh_in_scene_axes else crate.matrix_world
        err = max(abs(a - b) for ra, rb in zip(got_m, want_m) for a, b in zip(ra, rb))
        worst = max(worst, err)
        assert err <= TOL, (label, "crate", frame, err)
    return worst


def clear_scene():
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    for m in list(bpy.data.meshes):
        bpy.data.meshes.remove(m)
    for c in list(bpy.data.collections):
        bpy.data.collections.remove(c)


def reexport(label, sub):
    d = os.path.join(work, sub)
    os.makedirs(d, exist_ok=True)
    path = os.path.join(d, "blend.scene")
    assert bpy.ops.softsub.export_scene(filepath=path) == {"FINISHED"}
    text = open(path, encoding="utf-8").read()
    if text != text_a:
        import difflib

        sys.stdout.writelines(difflib.unified_diff(text_a.splitlines(True), text.splitlines(True), "a", sub))
        raise AssertionError(f"{label}: the re-exported scene differs")
    for rel in ("blend_meshes/oil.obj", "blend_meshes/crate.obj"):
        assert open(os.path.join(a_dir, rel), "rb").read() == open(os.path.join(d, rel), "rb").read(), rel
    assert S.check_ok, S.check_messages


frames = (0, 3, S.scene.Frames)
worst = compare_with_sim("PLY", frames)
for obj, colour in ((bpy.data.objects["honey"], (1.0, 0.7, 0.1)), (bpy.data.objects["oil"], (0.2, 0.4, 0.9))):
    assert np.allclose(obj.data.materials[0].diffuse_color[:3], colour, atol=1e-6), obj.name
ok(f"imported (PLY sequences): positions, ids, velocities and the crate's transform equal the .sim at "
   f"frames {frames} (largest difference {worst:.2e})")
reexport("PLY import", "b")
ok("re-exported the PLY import: the same .scene and meshes")

clear_scene()
assert bpy.ops.softsub.import_run(directory=sim_dir, source="USD") == {"FINISHED"}
worst = compare_with_sim("USD", frames, mesh_in_scene_axes=True)
ok(f"imported (USD stage): positions, ids, velocities and the crate's transform equal the .sim at "
   f"frames {frames} (largest difference {worst:.2e})")
reexport("USD import", "c")
ok("re-exported the USD import: the same .scene and meshes")
