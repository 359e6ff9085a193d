"""Import a softsub run into Blender.

- **Fluids**: one vertex-only mesh (a point cloud) per fluid with the point
  attributes `velocity` (float vector), `id` (int, the particle's index in the scene,
  `particleId`) and `particle_size` (float, the fluid's ParticleSize: the diameter, for
  Geometry Nodes instancing), updated on frame change from the run's PLY frames
  (`ply/<Fluid>.<frame>.ply`), or the whole run through Blender's own USD importer
  (`source="USD"`, the run's `<Scene>.usd` stage). A Geometry Nodes modifier instances
  a sphere of diameter `particle_size` on every vertex, with the fluid's material,
  whose colour is its `Colour` (USD: `displayColor`).
- **Surfaces**: `surface/<Fluid>.<frame>.obj`, when the run wrote them, as a mesh
  updated on frame change.
- **Objects**: each `<Object>` as a mesh (its OBJ, in scene axes about its origin)
  animated by keyframes of every recorded frame's Position, Rotation and UniformScale.
- The Blender scene's frame range becomes the run's frames (frame n is the run's
  frame n) and its frame rate the scene's FramesPerSecond; the container (a wire box)
  and the camera come back too.

Every imported object keeps its scene's settings (its panel's properties, and its
geometry in `softsub_stored`), so exporting again writes the same `.scene`.
"""

import json
import os
import re
import xml.etree.ElementTree as ET

import bpy
import numpy as np

from . import params
from .axes import S2B, euler_degrees_to_blender, quaternion_to_blender, to_blender
from .scene_io import apply_scene_settings, read_scene

PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "int": "<i4", "int32": "<i4",
             "uint": "<u4", "uchar": "u1", "uint8": "u1", "char": "i1", "short": "<i2", "ushort": "<u2"}


def read_ply(path):
    """A binary little-endian PLY's vertex element as a numpy structured array."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        fmt = None
        count = 0
        fields = []
        in_vertex = False
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: the header has no end_header")
            words = line.decode("ascii").split()
            if not words:
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                in_vertex = words[1] == "vertex"
                if in_vertex:
                    count = int(words[2])
            elif words[0] == "property" and in_vertex:
                fields.append((words[2], PLY_TYPES[words[1]]))
            elif words[0] == "end_header":
                break
        if fmt != "binary_little_endian":
            raise ValueError(f"{path}: format {fmt}, expected binary_little_endian")
        data = np.frombuffer(f.read(np.dtype(fields).itemsize * count), dtype=np.dtype(fields), count=count)
    return data


def read_obj(path):
    """(vertices, faces) of an OBJ file (`v` and `f` lines; faces as vertex indices)."""
    verts, faces = [], []
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            w = line.split()
            if not w:
                continue
            if w[0] == "v":
                verts.append(tuple(float(x) for x in w[1:4]))
            elif w[0] == "f":
                idx = [int(t.split("/")[0]) for t in w[1:]]
                faces.append(tuple(i - 1 if i > 0 else len(verts) + i for i in idx))
    return verts, faces


def to_blender_array(xyz):
    """An (n, 3) array of scene points in Blender axes (x, -z, y)."""
    out = np.empty_like(xyz, dtype=np.float32)
    out[:, 0] = xyz[:, 0]
    out[:, 1] = -xyz[:, 2]
    out[:, 2] = xyz[:, 1]
    return out


def sim_frames(run_dir, scene_name):
    pat = re.compile(re.escape(scene_name) + r"\.(\d{4,})\.sim$")
    frames = sorted(int(m.group(1)) for n in os.listdir(run_dir) if (m := pat.match(n)))
    return frames


def find_scene_name(run_dir):
    for n in sorted(os.listdir(run_dir)):
        m = re.match(r"(.+)\.(\d{4,})\.sim$", n)
        if m:
            return m.group(1)
    raise ValueError(f"{run_dir}: no .sim frames: is it a softsub run's folder?")


def read_sim_objects(path):
    """name -> (UniformScale, Position, Rotation x y z w, Filename) of one .sim frame."""
    root = ET.parse(path).getroot()
    out = {}
    for o in root.iter("Object"):
        a = o.attrib
        out[a["Name"]] = (float(a["UniformScale"]), tuple(float(x) for x in a["Position"].split()),
                          tuple(float(x) for x in a["Rotation"].split()), a["Filename"])
    return out


def material(name, colour):
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    rgba = (colour[0], colour[1], colour[2], 1.0)
    mat.diffuse_color = rgba
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = rgba
    return mat


def points_node_group():
    """Geometry Nodes: a sphere of diameter `particle_size` with the modifier's material
    instanced on every vertex (the vertices become points of that radius first)."""
    name = "softsub particles"
    tree = bpy.data.node_groups.get(name)
    if tree is not None:
        return tree
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.interface.new_socket(name="Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket(name="Material", in_out="INPUT", socket_type="NodeSocketMaterial")
    tree.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    n, link = tree.nodes, tree.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    size = n.new("GeometryNodeInputNamedAttribute")
    size.data_type = "FLOAT"
    size.inputs["Name"].default_value = "particle_size"
    half = n.new("ShaderNodeMath")
    half.operation = "MULTIPLY"
    half.inputs[1].default_value = 0.5
    link(size.outputs["Attribute"], half.inputs[0])
    pts = n.new("GeometryNodeMeshToPoints")
    link(gin.outputs[0], pts.inputs["Mesh"])
    link(half.outputs[0], pts.inputs["Radius"])
    ball = n.new("GeometryNodeMeshIcoSphere")
    ball.inputs["Radius"].default_value = 1.0
    ball.inputs["Subdivisions"].default_value = 2
    smooth = n.new("GeometryNodeSetShadeSmooth")
    link(ball.outputs["Mesh"], smooth.inputs["Geometry"])
    mat = n.new("GeometryNodeSetMaterial")
    link(smooth.outputs[0], mat.inputs["Geometry"])
    link(gin.outputs[1], mat.inputs["Material"])
    inst = n.new("GeometryNodeInstanceOnPoints")
    link(pts.outputs[0], inst.inputs["Points"])
    link(mat.outputs[0], inst.inputs["Instance"])
    link(half.outputs[0], inst.inputs["Scale"])
    link(inst.outputs[0], gout.inputs[0])
    return tree


def set_points(mesh, ply, size):
    n = len(ply)
    if len(mesh.vertices) != n:
        mesh.clear_geometry()
        mesh.vertices.add(n)
    pos = to_blender_array(np.stack([ply["x"], ply["y"], ply["z"]], axis=1))
    mesh.vertices.foreach_set("co", pos.ravel())
    attrs = mesh.attributes
    for name, kind in (("velocity", "FLOAT_VECTOR"), ("id", "INT"), ("particle_size", "FLOAT")):
        if name not in attrs:
            attrs.new(name, kind, "POINT")
    if "vx" in ply.dtype.names:
        vel = to_blender_array(np.stack([ply["vx"], ply["vy"], ply["vz"]], axis=1))
        attrs["velocity"].data.foreach_set("vector", vel.ravel())
    if "id" in ply.dtype.names:
        attrs["id"].data.foreach_set("value", np.asarray(ply["id"], dtype=np.int32))
    attrs["particle_size"].data.foreach_set("value", np.full(n, size, dtype=np.float32))
    mesh.update()


def set_surface(mesh, path):
    verts, faces = read_obj(path)
    mesh.clear_geometry()
    mesh.from_pydata([to_blender(v) for v in verts], [], faces)
    mesh.update()


def frame_file(obj, frame):
    seq = json.loads(obj["softsub_seq"])
    frames = seq["frames"]
    f = max(f for f in frames if f <= frame) if frame >= frames[0] else frames[0]
    return f, seq["pattern"].replace("{frame}", f"{f:04d}"), seq


def update_sequences(scene):
    """Loads every sequence object's file for the scene's current frame."""
    for obj in scene.objects:
        if "softsub_seq" not in obj or obj.type != "MESH":
            continue
        f, path, seq = frame_file(obj, scene.frame_current)
        if obj.get("softsub_loaded") == f or not os.path.isfile(path):
            continue
        if seq["kind"] == "ply":
            set_points(obj.data, read_ply(path), seq["size"])
        else:
            set_surface(obj.data, path)
        obj["softsub_loaded"] = f


@bpy.app.handlers.persistent
def on_frame_change(scene, depsgraph=None):
    update_sequences(scene)


def new_object(name, collection, data):
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    return obj


def resolve(rel, *dirs):
    for d in dirs:
        p = os.path.join(d, rel)
        if os.path.isfile(p):
            return os.path.abspath(p)
    return None


def import_run(context, run_dir, scene_file=None, source="PLY"):
    """Imports the run in `run_dir`; returns the collection of its objects."""
    run_dir = os.path.abspath(bpy.path.abspath(run_dir))
    name = find_scene_name(run_dir)
    if not scene_file:
        scene_file = os.path.join(os.path.dirname(run_dir), f"{name}.scene")
    scene_file = os.path.abspath(bpy.path.abspath(scene_file))
    if not os.path.isfile(scene_file):
        raise ValueError(f"the run's scene file {scene_file} is not there: give scene_file=")
    scene_dir = os.path.dirname(scene_file)
    data = read_scene(scene_file)
    scene = context.scene
    apply_scene_settings(scene, data)
    frames = sim_frames(run_dir, name)
    fps = float(dict(data["attrs"]).get("FramesPerSecond", params.param("Scene", "FramesPerSecond")["default"]["value"]))
    scene.frame_start = frames[0]
    scene.frame_end = frames[-1]
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps

    coll = bpy.data.collections.new(f"softsub {name}")
    scene.collection.children.link(coll)

    if data["environment"] is not None:
        env = dict(data["environment"])
        w, h, d = (float(env[k]) for k in ("Width", "Height", "Depth"))
        mesh = bpy.data.meshes.new(f"{name}_container")
        xs, ys = (-w / 2, w / 2), (-d / 2, d / 2)
        verts = [(x, y, z) for z in (0.0, h) for y in ys for x in xs]
        faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        mesh.from_pydata(verts, [], faces)
        box = new_object(f"{name}_container", coll, mesh)
        box.display_type = "WIRE"
        box.hide_render = True
        box.softsub.role = "CONTAINER"

    if data["camera"] is not None:
        cam_attrs = dict(data["camera"])
        cam_data = bpy.data.cameras.new(f"{name}_camera")
        cam = new_object(f"{name}_camera", coll, cam_data)
        fov = float(cam_attrs.get("FieldOfView", "45"))
        cam_data.sensor_fit = "VERTICAL"
        cam_data.angle_y = np.radians(fov)
        eye = tuple(float(x) for x in cam_attrs.get("Eye", "0 0 0").split())
        h = float(cam_attrs.get("HorizontalAngle", "0"))
        v = float(cam_attrs.get("VerticalAngle", "0"))
        # The scene's camera turns by VerticalAngle about x, then HorizontalAngle about y
        # (forward = (-sin h cos v, sin v, -cos h cos v)); Blender's camera looks down
        # its -Z with +Y up, so it first turns 90 degrees about X to look along the
        # scene's -z (Blender's +y) with the scene's +y (Blender's +z) up.
        from mathutils import Matrix

        rot_b = euler_degrees_to_blender((v, h, 0.0))
        m = rot_b @ Matrix.Rotation(np.pi / 2, 3, "X")
        cam.matrix_world = Matrix.Translation(to_blender(eye)) @ m.to_4x4()
        scene.camera = cam
        cam["softsub_stored"] = json.dumps({
            "attrs": data["camera"],
            "matrix": [round(x, 6) for row in cam.matrix_world for x in row],
        })

    if source == "USD":
        import_usd_stage(context, run_dir, name, data, scene_dir, coll)
    else:
        import_sequences(run_dir, name, data, scene_dir, frames, coll)
    scene.frame_set(frames[0])
    update_sequences(scene)
    return coll


def stored_generators(gens, scene_dir):
    """The generator elements of a fluid, with each Mesh's file found (for re-export)."""
    for g in gens:
        if g["tag"] == "Mesh":
            g["source"] = resolve(dict(g["attrs"])["Filename"], scene_dir)
    return gens


def tag_fluid(obj, attrs, gens, scene_dir):
    obj.softsub.role = "FLUID"
    params.set_from_attrs(obj.softsub.fluid, "Fluid", dict(attrs))
    obj["softsub_stored"] = json.dumps({"generators": stored_generators(gens, scene_dir)})


def tag_object(obj, attrs, scene_dir):
    a = dict(attrs)
    derived = params.DERIVED["Object"] - {"Name"}
    obj.softsub.role = "RIGID"
    params.set_from_attrs(obj.softsub.rigid, "Object", a)
    geo = [(k, v) for k, v in attrs if k in derived]
    src = resolve(a["Filename"], scene_dir) if "Filename" in a else None
    obj["softsub_stored"] = json.dumps({"attrs": geo, "source": src})


def import_sequences(run_dir, name, data, scene_dir, frames, coll):
    """Fluids from the PLY frames, surfaces from the OBJ frames, objects keyframed from
    the .sim frames."""
    for attrs, gens in data["fluids"]:
        a = dict(attrs)
        fname = a["Name"]
        size = float(a.get("ParticleSize", params.param("Fluid", "ParticleSize")["default"]["value"]))
        colour = tuple(float(x) for x in a.get("Colour", "1 1 1").split())
        pattern = os.path.join(run_dir, "ply", f"{fname}.{{frame}}.ply")
        ply_frames = [f for f in frames if os.path.isfile(pattern.replace("{frame}", f"{f:04d}"))]
        if not ply_frames:
            raise ValueError(f"{run_dir}/ply has no frames of fluid `{fname}`: run with --format ply "
                             "(the add-on's Simulate does), or import with source='USD'")
        obj = new_object(fname, coll, bpy.data.meshes.new(fname))
        obj["softsub_seq"] = json.dumps({"kind": "ply", "pattern": pattern, "frames": ply_frames, "size": size})
        mod = obj.modifiers.new("softsub particles", "NODES")
        tree = points_node_group()
        mod.node_group = tree
        mat = material(f"softsub {fname}", colour)
        mod[tree.interface.items_tree["Material"].identifier] = mat
        obj.data.materials.append(mat)
        obj.color = colour + (1.0,)
        tag_fluid(obj, attrs, gens, scene_dir)
        surf_pattern = os.path.join(run_dir, "surface", f"{fname}.{{frame}}.obj")
        surf_frames = [f for f in frames if os.path.isfile(surf_pattern.replace("{frame}", f"{f:04d}"))]
        if surf_frames:
            s = new_object(f"{fname}_surface", coll, bpy.data.meshes.new(f"{fname}_surface"))
            s["softsub_seq"] = json.dumps({"kind": "obj", "pattern": surf_pattern, "frames": surf_frames})
            s.data.materials.append(material(f"softsub {fname}", colour))

    if not data["objects"]:
        return
    per_frame = {f: read_sim_objects(os.path.join(run_dir, f"{name}.{f:04d}.sim")) for f in frames}
    for attrs in data["objects"]:
        a = dict(attrs)
        oname = a["Name"]
        first = per_frame[frames[0]].get(oname)
        if first is None:
            raise ValueError(f"object `{oname}` is in the scene but not in the run's frames")
        mesh_path = resolve(first[3], scene_dir, run_dir)
        mesh = bpy.data.meshes.new(oname)
        if mesh_path:
            verts, faces = read_obj(mesh_path)
            mesh.from_pydata([to_blender(v) for v in verts], [], faces)
        obj = new_object(oname, coll, mesh)
        colour = tuple(float(x) for x in a.get("Colour", params.param("Object", "Colour")["default"]["value"]).split())
        obj.data.materials.append(material(f"softsub {oname}", colour))
        obj.rotation_mode = "QUATERNION"
        for f in frames:
            s, pos, rot, _ = per_frame[f][oname]
            obj.location = to_blender(pos)
            obj.rotation_quaternion = quaternion_to_blender(rot)
            obj.scale = (s, s, s)
            for path in ("location", "rotation_quaternion", "scale"):
                obj.keyframe_insert(path, frame=f)
        if obj.animation_data and obj.animation_data.action:
            for fc in _fcurves(obj.animation_data.action):
                for k in fc.keyframe_points:
                    k.interpolation = "LINEAR"
        tag_object(obj, attrs, scene_dir)


def usd_fluid_node_group():
    """Geometry Nodes after the USD cache: `id` = the point's index + the fluid's first
    particleId (the modifier's input) when the importer gave no `id` and "Index ids" is
    on (a fluid whose count never changes: a pouring one's ids are not its indices, and
    Blender 4.5's importer does not read UsdGeomPoints `ids`, so it gets none),
    `particle_size` = 2 × radius (USD widths)."""
    name = "softsub USD particles v2"
    tree = bpy.data.node_groups.get(name)
    if tree is not None:
        return tree
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.interface.new_socket(name="Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket(name="First id", in_out="INPUT", socket_type="NodeSocketInt")
    tree.interface.new_socket(name="Index ids", in_out="INPUT", socket_type="NodeSocketBool")
    tree.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    n, link = tree.nodes, tree.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    index = n.new("GeometryNodeInputIndex")
    add = n.new("ShaderNodeMath")
    add.operation = "ADD"
    link(index.outputs[0], add.inputs[0])
    link(gin.outputs[1], add.inputs[1])
    store_id = n.new("GeometryNodeStoreNamedAttribute")
    store_id.data_type = "INT"
    store_id.domain = "POINT"
    store_id.inputs["Name"].default_value = "id"
    link(gin.outputs[0], store_id.inputs["Geometry"])
    # An `id` the importer gave is kept (a field switch: where it exists).
    had = n.new("GeometryNodeInputNamedAttribute")
    had.data_type = "INT"
    had.inputs["Name"].default_value = "id"
    keep = n.new("GeometryNodeSwitch")
    keep.input_type = "INT"
    link(had.outputs["Exists"], keep.inputs["Switch"])
    link(add.outputs[0], keep.inputs["False"])
    link(had.outputs["Attribute"], keep.inputs["True"])
    link(keep.outputs[0], store_id.inputs["Value"])
    # Index ids only where asked (a single value, as a geometry switch needs).
    pick = n.new("GeometryNodeSwitch")
    pick.input_type = "GEOMETRY"
    link(gin.outputs[2], pick.inputs["Switch"])
    link(gin.outputs[0], pick.inputs["False"])
    link(store_id.outputs[0], pick.inputs["True"])
    radius = n.new("GeometryNodeInputRadius")
    double = n.new("ShaderNodeMath")
    double.operation = "MULTIPLY"
    double.inputs[1].default_value = 2.0
    link(radius.outputs[0], double.inputs[0])
    store_size = n.new("GeometryNodeStoreNamedAttribute")
    store_size.data_type = "FLOAT"
    store_size.domain = "POINT"
    store_size.inputs["Name"].default_value = "particle_size"
    link(pick.outputs[0], store_size.inputs["Geometry"])
    link(double.outputs[0], store_size.inputs["Value"])
    link(store_size.outputs[0], gout.inputs[0])
    return tree


def changes_count(data, attrs, gens):
    """Whether the fluid's count can change (an Emitter, a Lifespan, or a Sink that
    removes it): its ids are then not its indices."""
    a = dict(attrs)
    if "Lifespan" in a or any(g["tag"] == "Emitter" for g in gens):
        return True
    for sink in data.get("sinks", []):
        names = dict(sink).get("Fluids", "").replace(",", " ").split()
        if not names or a.get("Name") in names:
            return True
    return False


def import_usd_stage(context, run_dir, name, data, scene_dir, coll):
    """The run's stage through Blender's own USD importer: fluids come as point clouds
    (positions, `velocity`, `radius`, `displayColor` from the stage, read by a Mesh
    Sequence Cache), objects as meshes moved by a Transform Cache; then the fluids get
    `id` and `particle_size` (Geometry Nodes), materials, and every object its scene's
    settings."""
    stage = os.path.join(run_dir, f"{name}.usd")
    if not os.path.isfile(stage):
        raise ValueError(f"{stage}: no USD stage: run with --format usd (the add-on's Simulate does)")
    before = set(bpy.data.objects)
    result = bpy.ops.wm.usd_import(filepath=stage, set_frame_range=False, import_usd_preview=True)
    if result != {"FINISHED"}:
        raise ValueError(f"Blender's USD importer refused {stage}")
    new = [o for o in bpy.data.objects if o not in before]
    for o in new:
        for c in list(o.users_collection):
            c.objects.unlink(o)
        coll.objects.link(o)
    by_prim = {}
    for o in new:
        by_prim.setdefault(o.name.split(".")[0], o)
    scene = context.scene
    scene.frame_set(scene.frame_start)
    depsgraph = context.evaluated_depsgraph_get()
    first_id = 0
    for attrs, gens in data["fluids"]:
        a = dict(attrs)
        fname = a["Name"]
        obj = by_prim.get(fname)
        if obj is None:
            raise ValueError(f"the stage {stage} has no prim for fluid `{fname}`")
        # A fluid with no particles at the first frame (a pour) has no `position` yet.
        evaluated = obj.evaluated_get(depsgraph).data.attributes
        count = len(evaluated["position"].data) if "position" in evaluated else 0
        mod = obj.modifiers.new("softsub ids", "NODES")
        tree = usd_fluid_node_group()
        mod.node_group = tree
        mod[tree.interface.items_tree["First id"].identifier] = first_id
        mod[tree.interface.items_tree["Index ids"].identifier] = not changes_count(data, attrs, gens)
        first_id += count
        colour = tuple(float(x) for x in a.get("Colour", "1 1 1").split())
        if not obj.data.materials:
            obj.data.materials.append(material(f"softsub {fname}", colour))
        tag_fluid(obj, attrs, gens, scene_dir)
    for attrs in data["objects"]:
        oname = dict(attrs)["Name"]
        obj = by_prim.get(oname)
        if obj is None:
            raise ValueError(f"the stage {stage} has no prim for object `{oname}`")
        tag_object(obj, attrs, scene_dir)


def _fcurves(action):
    """Every F-curve of an action (Blender 4.4+ keeps them in layered channelbags)."""
    if hasattr(action, "fcurves") and len(action.fcurves):
        return list(action.fcurves)
    out = []
    for layer in getattr(action, "layers", []):
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", []):
                out.extend(bag.fcurves)
    return out
