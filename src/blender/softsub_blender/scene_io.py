"""Export the Blender scene as a softsub `.scene` (and its OBJ meshes), and read a
`.scene` back onto Blender objects' settings.

What each Blender thing becomes (see the add-on's README section):

- a mesh marked *Fluid* is a `<Fluid>` named after the object, filled by a `<Mesh>`
  generator (the evaluated mesh written as OBJ in world space, scene axes) or a
  `<Box>` generator (its world-space bounding box);
- a mesh marked *Rigid* is an `<Object>` with `Filename` = its mesh as OBJ in scene
  axes about its origin (its scale applied), `InitialPosition` and
  `InitialRotation` from its world transform, and, if asked, its initial velocities
  from its animation (frame start to the next frame);
- a mesh marked *Container* gives `<Environment>`'s Width, Height and Depth from its
  world bounding box (centred on x = y = 0 in Blender, its bottom at z = 0);
- the active camera gives `<Camera>` (Eye, angles, vertical field of view).

An imported run's objects carry their scene's geometry (`stored`, a JSON dict of
attribute texts and generator elements), which the exporter writes back as it was,
so that re-exporting an imported run writes the same `.scene`.
"""

import json
import math
import os
import shutil
import xml.etree.ElementTree as ET
from xml.sax.saxutils import quoteattr

import bpy
from mathutils import Vector

from . import params
from .axes import num, rotation_to_scene, to_scene, vec, world_matrix_parts


class ExportError(Exception):
    """A Blender scene that cannot be written as a valid scene file (says why)."""


def mesh_folder(scene_name):
    """The folder, beside the scene file, that holds the exported OBJ meshes."""
    return f"{scene_name}_meshes"


def element(tag, attrs, children=(), indent="  "):
    head = indent + "<" + tag + "".join(f" {k}={quoteattr(v)}" for k, v in attrs)
    if not children:
        return head + "/>\n"
    return head + ">\n" + "".join(children) + indent + "</" + tag + ">\n"


def group_attrs(group, elem, skip=(), only_function=None):
    """(name, text) of every property of `group`, in table order; with
    `only_function`, the attributes ruled "only with Function=..." of another function
    are left out."""
    out = []
    for p in params.own_params(elem):
        if p["name"] in skip:
            continue
        rule = p["rule"]
        if only_function is not None:
            if 'only with Function="Linear"' in rule and only_function != "Linear":
                continue
            if 'only with Function="LennardJones"' in rule and only_function != "LennardJones":
                continue
        out.append((p["name"], params.text_of(p, getattr(group, p["name"]))))
    return out


def evaluated_mesh(obj, depsgraph):
    ev = obj.evaluated_get(depsgraph)
    return ev, ev.to_mesh()


def write_obj(path, vertices, triangles, comment):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(f"# {comment}\n")
        for v in vertices:
            f.write(f"v {vec(v)}\n")
        for t in triangles:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def mesh_triangles(obj, depsgraph, transform):
    """The evaluated mesh of `obj`: (vertices through `transform` in scene axes, triangles)."""
    ev, mesh = evaluated_mesh(obj, depsgraph)
    try:
        mesh.calc_loop_triangles()
        verts = [to_scene(transform @ v.co) for v in mesh.vertices]
        tris = [tuple(t.vertices) for t in mesh.loop_triangles]
    finally:
        ev.to_mesh_clear()
    if not tris:
        raise ExportError(f"object `{obj.name}`: its mesh has no faces (a fluid or rigid mesh must be closed)")
    return verts, tris


def world_bounds_scene(obj):
    """(min, max) of `obj`'s world bounding box in scene axes."""
    pts = [to_scene(obj.matrix_world @ Vector(c)) for c in obj.bound_box]
    lo = tuple(min(p[i] for p in pts) for i in range(3))
    hi = tuple(max(p[i] for p in pts) for i in range(3))
    return lo, hi


def marked(scene, role):
    return sorted(
        (o for o in scene.objects if o.softsub.role == role),
        key=lambda o: o.name,
    )


def camera_element(scene):
    cam = scene.camera
    if cam is None:
        return None
    stored = cam.get("softsub_stored")
    if stored:
        s = json.loads(stored)
        if s.get("matrix") == [round(x, 6) for row in cam.matrix_world for x in row]:
            return element("Camera", [(k, v) for k, v in s["attrs"]])
    loc, rot, _ = world_matrix_parts(cam.matrix_world)
    forward = to_scene(rot @ Vector((0.0, 0.0, -1.0)))
    v = math.degrees(math.asin(max(-1.0, min(1.0, forward[1]))))
    h = math.degrees(math.atan2(-forward[0], -forward[2]))
    fov = math.degrees(cam.data.angle_y) if cam.data.type == "PERSP" else 45.0
    fov = min(179.0, max(1.0, fov))
    return element(
        "Camera",
        [("Eye", vec(to_scene(loc))), ("VerticalAngle", num(v)), ("HorizontalAngle", num(h)),
         ("FieldOfView", num(fov))],
    )


def environment_element(scene, settings):
    boxes = marked(scene, "CONTAINER")
    if not boxes:
        return None
    if len(boxes) > 1:
        raise ExportError("more than one object is marked Container: " + ", ".join(o.name for o in boxes))
    box = boxes[0]
    lo, hi = world_bounds_scene(box)
    tol = 1e-4 * max(1.0, *(abs(c) for c in lo + hi))
    if abs(lo[0] + hi[0]) > tol or abs(lo[2] + hi[2]) > tol or abs(lo[1]) > tol:
        raise ExportError(
            f"container `{box.name}`: the scene's container is centred on x = y = 0 (Blender) with its "
            f"bottom at z = 0, but its bounds are x {num(lo[0])}..{num(hi[0])}, "
            f"y {num(-hi[2])}..{num(-lo[2])}, z {num(lo[1])}..{num(hi[1])}: move it there"
        )
    dims = [("Width", num(hi[0] - lo[0])), ("Height", num(hi[1])), ("Depth", num(hi[2] - lo[2]))]
    return element("Environment", dims + group_attrs(settings.environment, "Environment"))


def interactions_element(settings):
    children = []
    for tag, use, group in (
        ("FluidFluid", settings.use_fluid_fluid, settings.fluid_fluid),
        ("FluidObject", settings.use_fluid_object, settings.fluid_object),
    ):
        if use:
            children.append(element(tag, group_attrs(group, tag, only_function=group.Function), indent="    "))
    for pair in settings.pairs:
        children.append(element("Pair", group_attrs(pair, "Pair", only_function=pair.Function), indent="    "))
    if not children:
        return None
    return element("Interactions", [], children)


def copy_stored_file(src_abs, dest_dir, rel):
    dest = os.path.join(dest_dir, rel)
    if os.path.abspath(src_abs) != os.path.abspath(dest):
        if not os.path.isfile(src_abs):
            raise ExportError(f"the mesh {src_abs} this imported object came from is gone")
        os.makedirs(os.path.dirname(dest), exist_ok=True)
        shutil.copyfile(src_abs, dest)


def fluid_element(obj, depsgraph, dest_dir, scene_name):
    st = obj.softsub
    attrs = [("Name", obj.name)] + group_attrs(st.fluid, "Fluid")
    stored = obj.get("softsub_stored")
    if stored:
        children = []
        for gen in json.loads(stored)["generators"]:
            if gen["tag"] == "Mesh" and gen.get("source"):
                copy_stored_file(gen["source"], dest_dir, dict(gen["attrs"])["Filename"])
            text = gen.get("text")
            children.append(element(gen["tag"], gen["attrs"], indent="    ") if text is None
                            else f"    <Particles>{text}</Particles>\n")
        return element("Fluid", attrs, children)
    g = st.generator
    if st.fill == "BOX":
        lo, hi = world_bounds_scene(obj)
        child = element("Box", [("Min", vec(lo)), ("Max", vec(hi))] + group_attrs(g, "Box"), indent="    ")
    else:
        rel = f"{mesh_folder(scene_name)}/{obj.name}.obj"
        verts, tris = mesh_triangles(obj, depsgraph, obj.matrix_world)
        write_obj(os.path.join(dest_dir, rel), verts, tris, f"fluid volume {obj.name} (world space, Y up)")
        mesh_names = {p["name"] for p in params.BY_ELEMENT["Mesh"]}
        mesh_attrs = [a for a in group_attrs(g, "Box") if a[0] in mesh_names]
        child = element("Mesh", [("Filename", rel)] + mesh_attrs, indent="    ")
    return element("Fluid", attrs, [child])


def initial_velocities(obj, scene):
    """(linear, angular) initial velocities of `obj` in scene axes from its animation:
    the change from the start frame to the next, times the frame rate."""
    fps = scene.render.fps / scene.render.fps_base
    f0 = scene.frame_start
    keep = scene.frame_current
    scene.frame_set(f0)
    m0 = obj.matrix_world.copy()
    scene.frame_set(f0 + 1)
    m1 = obj.matrix_world.copy()
    scene.frame_set(keep)
    lin = (m1.translation - m0.translation) * fps
    dq = m1.to_quaternion() @ m0.to_quaternion().inverted()
    axis, angle = dq.to_axis_angle()
    if angle > math.pi:
        angle -= 2 * math.pi
    ang = axis * (angle * fps)
    return to_scene(lin), to_scene(ang)


def object_element(obj, scene, depsgraph, dest_dir, scene_name):
    st = obj.softsub
    stored = obj.get("softsub_stored")
    if stored:
        s = json.loads(stored)
        geo = s["attrs"]
        if s.get("source"):
            copy_stored_file(s["source"], dest_dir, dict(geo)["Filename"])
    else:
        loc, rot, scale = world_matrix_parts(obj.matrix_world)
        rel = f"{mesh_folder(scene_name)}/{obj.name}.obj"
        from mathutils import Matrix

        scale_m = Matrix.Diagonal(scale.to_4d())
        verts, tris = mesh_triangles(obj, depsgraph, scale_m)
        write_obj(os.path.join(dest_dir, rel), verts, tris, f"rigid object {obj.name} (about its origin, Y up)")
        euler = rotation_to_scene(rot).to_euler("XYZ")
        geo = [("Filename", rel), ("InitialPosition", vec(to_scene(loc))),
               # Angles within 1e-5 degrees of 0 are the matrix's rounding: written as 0.
               ("InitialRotation", vec(0.0 if abs(math.degrees(a)) < 1e-5 else math.degrees(a) for a in euler))]
    rigid = obj.softsub.rigid
    attrs = [("Name", obj.name)]
    own = dict(group_attrs(rigid, "Object"))
    if st.velocity_from_animation and not stored:
        lin, ang = initial_velocities(obj, scene)
        own["InitialLinearVelocity"] = vec(lin)
        own["InitialAngularVelocity"] = vec(ang)
    merged = dict(geo)
    merged.update(own)
    for p in params.BY_ELEMENT["Object"]:
        if p["name"] in merged:
            attrs.append((p["name"], merged[p["name"]]))
    return element("Object", attrs)


def scene_text(context, dest_dir, scene_name):
    """The `.scene` text of the Blender scene (and its meshes written under `dest_dir`)."""
    scene = context.scene
    settings = scene.softsub
    depsgraph = context.evaluated_depsgraph_get()
    fluids = marked(scene, "FLUID")
    rigids = marked(scene, "RIGID")
    names = [o.name for o in fluids + rigids]
    for o in fluids + rigids:
        if "/" in o.name or "\\" in o.name:
            raise ExportError(f"object `{o.name}`: a fluid or rigid object's name becomes a file name: no / or \\")
    if len(set(names)) != len(names):
        raise ExportError("fluid and object names must be unique")
    if not fluids and not rigids:
        raise ExportError("nothing to export: mark a mesh as Fluid or Rigid in the softsub panel")
    root = [("Name", scene_name)] + group_attrs(settings.scene, "Scene")
    children = []
    if settings.use_camera:
        cam = camera_element(scene)
        if cam is not None:
            children.append(cam)
    env = environment_element(scene, settings)
    if env is not None:
        children.append(env)
    inter = interactions_element(settings)
    if inter is not None:
        children.append(inter)
    for o in fluids:
        children.append(fluid_element(o, depsgraph, dest_dir, scene_name))
    for o in rigids:
        children.append(object_element(o, scene, depsgraph, dest_dir, scene_name))
    head = '<?xml version="1.0" encoding="UTF-8"?>\n<!-- written by the softsub Blender add-on -->\n'
    return head + element("Scene", root, children, indent="")


def export_scene(context, filepath):
    """Writes the scene file `filepath` and its meshes; returns the scene name."""
    filepath = os.path.abspath(bpy.path.abspath(filepath))
    dest_dir = os.path.dirname(filepath)
    scene_name = context.scene.softsub.scene_name or os.path.splitext(os.path.basename(filepath))[0]
    text = scene_text(context, dest_dir, scene_name)
    tmp = filepath + ".tmp"
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)
    os.replace(tmp, filepath)
    return scene_name


# ------------------------------------------------------------------ reading a .scene


def read_scene(path):
    """The scene file as plain data: {"attrs", "camera", "environment", "interactions":
    [(tag, attrs)], "fluids": [(attrs, [generator dicts])], "objects": [attrs]}, every
    attribute as (name, text) in file order."""
    root = ET.parse(path).getroot()
    items = lambda e: list(e.attrib.items())
    out = {"attrs": items(root), "camera": None, "environment": None, "interactions": [],
           "fluids": [], "objects": []}
    for child in root:
        if child.tag == "Camera":
            out["camera"] = items(child)
        elif child.tag == "Environment":
            out["environment"] = items(child)
        elif child.tag == "Interactions":
            out["interactions"] = [(c.tag, items(c)) for c in child]
        elif child.tag == "Fluid":
            gens = []
            for g in child:
                if g.tag == "Particles":
                    gens.append({"tag": "Particles", "attrs": [], "text": " ".join((g.text or "").split())})
                elif g.tag != "Surface":
                    gens.append({"tag": g.tag, "attrs": items(g)})
            out["fluids"].append((items(child), gens))
        elif child.tag == "Object":
            out["objects"].append(items(child))
        elif child.tag == "Sink":
            out.setdefault("sinks", []).append(items(child))
    return out


def apply_scene_settings(scene, data):
    """Sets the Blender scene's softsub settings from a read scene file."""
    s = scene.softsub
    attrs = dict(data["attrs"])
    s.scene_name = attrs.get("Name", "")
    params.set_from_attrs(s.scene, "Scene", attrs)
    if data["environment"] is not None:
        params.set_from_attrs(s.environment, "Environment", dict(data["environment"]))
    s.use_fluid_fluid = False
    s.use_fluid_object = False
    s.pairs.clear()
    for tag, a in data["interactions"]:
        a = dict(a)
        if tag == "FluidFluid":
            s.use_fluid_fluid = True
            params.set_from_attrs(s.fluid_fluid, tag, a)
        elif tag == "FluidObject":
            s.use_fluid_object = True
            params.set_from_attrs(s.fluid_object, tag, a)
        elif tag == "Pair":
            params.set_from_attrs(s.pairs.add(), tag, a)
    s.use_camera = data["camera"] is not None
