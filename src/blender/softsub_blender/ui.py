"""The add-on's settings, operators and the "softsub" sidebar panel.

Every button is an operator a pipeline can call headless:
`bpy.ops.softsub.export_scene(filepath=...)`, `bpy.ops.softsub.check()`,
`bpy.ops.softsub.simulate(resume=False, wait=False)`, `bpy.ops.softsub.cancel()`,
`bpy.ops.softsub.wait()`, `bpy.ops.softsub.import_run(directory=..., source="PLY")`,
`bpy.ops.softsub.pair_add()` and `bpy.ops.softsub.pair_remove(index=...)`.
"""

import os

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, PointerProperty, StringProperty)

from . import importer, params, run, scene_io

G = params.GROUPS


class SOFTSUB_PG_object_settings(bpy.types.PropertyGroup):
    role: EnumProperty(
        name="softsub role",
        items=[("NONE", "None", "Not part of the softsub scene"),
               ("FLUID", "Fluid", "A fluid: its mesh (or its bounding box) is filled with particles"),
               ("RIGID", "Rigid", "A rigid object (<Object>): its mesh, transform, mass, attenuations"),
               ("CONTAINER", "Container", "The container (<Environment>): its bounding box's size")],
        default="NONE")
    fill: EnumProperty(
        name="Fill",
        items=[("MESH", "Mesh", "<Mesh>: fill the closed mesh by ray-parity voxelization"),
               ("BOX", "Box", "<Box>: fill the world-space bounding box")],
        default="MESH")
    fluid: PointerProperty(type=G["Fluid"])
    generator: PointerProperty(type=G["Box"])
    rigid: PointerProperty(type=G["Object"])
    velocity_from_animation: BoolProperty(
        name="Velocities from animation",
        description="Initial linear and angular velocity from the object's motion between the start frame and the next",
        default=False)


class SOFTSUB_PG_scene_settings(bpy.types.PropertyGroup):
    scene_name: StringProperty(name="Scene name", description="Scene/@Name (default: the scene file's stem)")
    scene: PointerProperty(type=G["Scene"])
    environment: PointerProperty(type=G["Environment"])
    use_fluid_fluid: BoolProperty(name="FluidFluid", description="Write <FluidFluid> (else its defaults apply)")
    fluid_fluid: PointerProperty(type=G["FluidFluid"])
    use_fluid_object: BoolProperty(name="FluidObject", description="Write <FluidObject> (else its defaults apply)")
    fluid_object: PointerProperty(type=G["FluidObject"])
    pairs: CollectionProperty(type=G["Pair"])
    use_camera: BoolProperty(name="Use active camera", description="Write the active camera as <Camera>", default=True)
    scene_path: StringProperty(name="Scene file", subtype="FILE_PATH", description="The last exported .scene")
    backend: EnumProperty(
        name="Backend",
        items=[("cpu", "CPU", "The CPU solver (a cancelled run can be resumed)"),
               ("auto", "Auto", "A hardware GPU if there is one, else the CPU"),
               ("gpu", "GPU", "The GPU solver (a cancelled run starts again)")],
        default="cpu")
    check_ok: BoolProperty(default=False)
    check_messages: StringProperty(description="softsub check's output for the last exported scene")
    run_state: StringProperty(default="")
    run_done: IntProperty(default=0)
    run_total: IntProperty(default=0)
    run_progress: FloatProperty(name="Progress", subtype="PERCENTAGE", min=0.0, max=100.0, default=0.0)


class SOFTSUB_Preferences(bpy.types.AddonPreferences):
    bl_idname = __package__
    binary: StringProperty(name="softsub binary", subtype="FILE_PATH",
                           description="The softsub executable (empty: softsub on PATH)")

    def draw(self, context):
        self.layout.prop(self, "binary")


def settings(context):
    return context.scene.softsub


def scene_path(context):
    path = bpy.path.abspath(settings(context).scene_path)
    if not path or not os.path.isfile(path):
        raise RuntimeError("export the scene first (softsub panel → Export)")
    return path


def run_check(context, path):
    s = settings(context)
    try:
        code, lines = run.check(path)
    except (RuntimeError, OSError) as e:
        s.check_ok = False
        s.check_messages = f"softsub check did not run: {e}"
        return False
    s.check_ok = code == 0
    s.check_messages = "\n".join(lines)
    return s.check_ok


class SOFTSUB_OT_export_scene(bpy.types.Operator):
    """Write the softsub .scene and its OBJ meshes, then run softsub check on it"""
    bl_idname = "softsub.export_scene"
    bl_label = "Export softsub scene"
    filepath: StringProperty(subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.scene", options={"HIDDEN"})
    check: BoolProperty(name="Check", default=True, description="Run softsub check on the written scene")

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = bpy.path.abspath(settings(context).scene_path) or "untitled.scene"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if not self.filepath:
            self.report({"ERROR"}, "give filepath=")
            return {"CANCELLED"}
        try:
            scene_io.export_scene(context, self.filepath)
        except scene_io.ExportError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        path = os.path.abspath(bpy.path.abspath(self.filepath))
        settings(context).scene_path = path
        if self.check and not run_check(context, path):
            self.report({"WARNING"}, "softsub check refused the scene: " + settings(context).check_messages[-500:])
        else:
            self.report({"INFO"}, f"wrote {path}")
        return {"FINISHED"}


class SOFTSUB_OT_check(bpy.types.Operator):
    """Run softsub check on the exported scene (messages in the panel)"""
    bl_idname = "softsub.check"
    bl_label = "Check"

    def execute(self, context):
        try:
            path = scene_path(context)
        except RuntimeError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        ok = run_check(context, path)
        self.report({"INFO"} if ok else {"WARNING"}, "check passed" if ok else "check refused the scene")
        return {"FINISHED"}


def show_progress(context, state, done, total):
    s = settings(context)
    s.run_state, s.run_done, s.run_total = state, done, total
    s.run_progress = 100.0 * done / total if total else 0.0
    ws = getattr(context, "workspace", None)
    if ws is not None:
        ws.status_text_set(None if state != "running" else f"softsub: frame {done} of {total}")


class SOFTSUB_OT_simulate(bpy.types.Operator):
    """Run softsub on the exported scene in the background (progress in the status bar)"""
    bl_idname = "softsub.simulate"
    bl_label = "Simulate"
    resume: BoolProperty(name="Resume", description="Continue from the last complete frame (softsub run --resume)")
    wait: BoolProperty(name="Wait", description="Block until the run ends (headless pipelines)")
    _timer = None

    def execute(self, context):
        s = settings(context)
        try:
            path = scene_path(context)
            name = s.scene_name or os.path.splitext(os.path.basename(path))[0]
            job = run.start(path, name, s.scene.Frames, s.backend, self.resume)
        except (RuntimeError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if self.wait:
            state, done, total = job.wait()
            show_progress(context, state, done, total)
            if state != "done":
                self.report({"ERROR"}, f"softsub run {state}: " + " | ".join(job.output()[-5:]))
                return {"CANCELLED"}
            self.report({"INFO"}, f"simulated {done} frames into {job.out_dir}")
            return {"FINISHED"}
        show_progress(context, "running", 0, s.scene.Frames)
        if bpy.app.background or context.window is None:
            return {"FINISHED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.progress_begin(0, max(1, s.scene.Frames))
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER" or run.JOB is None:
            return {"PASS_THROUGH"}
        state, done, total = run.JOB.poll()
        show_progress(context, state, done, total)
        context.window_manager.progress_update(done)
        for area in context.screen.areas if context.screen else []:
            area.tag_redraw()
        if state == "running":
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.progress_end()
        level = {"INFO"} if state in ("done", "cancelled") else {"ERROR"}
        self.report(level, f"softsub run {state} at frame {done} of {total}")
        return {"FINISHED"}


class SOFTSUB_OT_cancel(bpy.types.Operator):
    """Stop the running simulation cleanly (it finishes the frame in hand; Resume continues)"""
    bl_idname = "softsub.cancel"
    bl_label = "Cancel"

    def execute(self, context):
        if run.JOB is None:
            self.report({"WARNING"}, "no simulation is running")
            return {"CANCELLED"}
        show_progress(context, *run.JOB.cancel())
        return {"FINISHED"}


class SOFTSUB_OT_wait(bpy.types.Operator):
    """Wait for the running simulation to end"""
    bl_idname = "softsub.wait"
    bl_label = "Wait for the simulation"

    def execute(self, context):
        if run.JOB is None:
            return {"CANCELLED"}
        show_progress(context, *run.JOB.wait())
        return {"FINISHED"}


class SOFTSUB_OT_import_run(bpy.types.Operator):
    """Import a softsub run: fluids as point clouds, objects animated, frame range and fps"""
    bl_idname = "softsub.import_run"
    bl_label = "Import softsub run"
    directory: StringProperty(subtype="DIR_PATH", description="The run's folder (<SceneName>Sim/)")
    scene_file: StringProperty(subtype="FILE_PATH", description="Its .scene (default: beside the folder)")
    source: EnumProperty(
        name="Source",
        items=[("PLY", "PLY + OBJ sequences", "Fluids from ply/, surfaces from surface/, objects from the .sim frames"),
               ("USD", "USD stage", "The run's <Scene>.usd through Blender's USD importer")],
        default="PLY")

    def invoke(self, context, event):
        s = settings(context)
        if not self.directory and s.scene_path:
            p = bpy.path.abspath(s.scene_path)
            name = s.scene_name or os.path.splitext(os.path.basename(p))[0]
            self.directory = run.run_dir(p, name)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            importer.import_run(context, self.directory, self.scene_file or None, self.source)
        except (ValueError, OSError, KeyError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class SOFTSUB_OT_pair_add(bpy.types.Operator):
    """Add a <Pair>: an interaction that overrides the global one for two named entities"""
    bl_idname = "softsub.pair_add"
    bl_label = "Add pair"

    def execute(self, context):
        s = settings(context)
        pair = s.pairs.add()
        # A new pair starts as the fluid-fluid interaction it overrides (its function,
        # amplitude, clamp, viscosity...), not at zero forces.
        for p in params.own_params("Pair"):
            if p["name"] in s.fluid_fluid.bl_rna.properties:
                setattr(pair, p["name"], getattr(s.fluid_fluid, p["name"]))
        return {"FINISHED"}


class SOFTSUB_OT_pair_remove(bpy.types.Operator):
    """Remove a <Pair>"""
    bl_idname = "softsub.pair_remove"
    bl_label = "Remove pair"
    index: IntProperty()

    def execute(self, context):
        pairs = settings(context).pairs
        if 0 <= self.index < len(pairs):
            pairs.remove(self.index)
        return {"FINISHED"}


def draw_group(layout, group, element):
    for p in params.own_params(element):
        layout.prop(group, p["name"])


class SOFTSUB_PT_panel(bpy.types.Panel):
    bl_label = "softsub"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "softsub"

    def draw(self, context):
        s = settings(context)
        lay = self.layout
        obj = context.active_object
        box = lay.box()
        box.label(text="Active object")
        if obj is not None and obj.type in ("MESH", "POINTCLOUD"):
            st = obj.softsub
            box.prop(st, "role")
            if st.role == "FLUID":
                box.prop(st, "fill")
                draw_group(box, st.generator, "Box")
                draw_group(box, st.fluid, "Fluid")
            elif st.role == "RIGID":
                box.prop(st, "velocity_from_animation")
                draw_group(box, st.rigid, "Object")
        else:
            box.label(text="select a mesh")
        box = lay.box()
        box.label(text="Scene")
        box.prop(s, "scene_name")
        draw_group(box, s.scene, "Scene")
        box.prop(s, "use_camera")
        box = lay.box()
        box.label(text="Container")
        draw_group(box, s.environment, "Environment")
        box = lay.box()
        box.label(text="Interactions")
        box.prop(s, "use_fluid_fluid")
        if s.use_fluid_fluid:
            draw_group(box, s.fluid_fluid, "FluidFluid")
        box.prop(s, "use_fluid_object")
        if s.use_fluid_object:
            draw_group(box, s.fluid_object, "FluidObject")
        for i, pair in enumerate(s.pairs):
            sub = box.box()
            sub.label(text=f"Pair {i + 1}")
            draw_group(sub, pair, "Pair")
            sub.operator("softsub.pair_remove", text="Remove").index = i
        box.operator("softsub.pair_add")
        box = lay.box()
        box.prop(s, "scene_path")
        box.operator("softsub.export_scene", text="Export")
        box.operator("softsub.check")
        for line in s.check_messages.splitlines()[-20:]:
            box.label(text=line, icon="INFO" if s.check_ok else "ERROR")
        box = lay.box()
        box.prop(s, "backend")
        row = box.row()
        row.operator("softsub.simulate", text="Simulate")
        row.operator("softsub.cancel")
        row.operator("softsub.simulate", text="Resume").resume = True
        if s.run_state:
            box.label(text=f"{s.run_state}: frame {s.run_done} of {s.run_total}")
        box.operator("softsub.import_run", text="Import run")


CLASSES = [
    SOFTSUB_PG_object_settings, SOFTSUB_PG_scene_settings, SOFTSUB_Preferences,
    SOFTSUB_OT_export_scene, SOFTSUB_OT_check, SOFTSUB_OT_simulate, SOFTSUB_OT_cancel,
    SOFTSUB_OT_wait, SOFTSUB_OT_import_run, SOFTSUB_OT_pair_add, SOFTSUB_OT_pair_remove,
    SOFTSUB_PT_panel,
]
