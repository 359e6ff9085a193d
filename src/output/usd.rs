//! USD output (`--format usd`), for Houdini (Solaris), Blender, Omniverse and any USD
//! application (contract: `shared/spec/scene-format.md`, "Other outputs").
//!
//! Entry points: [`StageWriter`] (writes a run's layers frame
//! by frame), the encoders [`write_topology`], [`write_manifest`], [`write_clip`],
//! [`write_stage`], the paths [`stage_path`], [`clip_path`] (in [`OutputLayout::usd_dir`]), and
//! [`prim_name`].
//!
//! # Layout: one layer per frame, stitched as value clips
//! Like Houdini's `usdstitchclips` with `--templateMetadata`:
//!
//! | file | what |
//! |------|------|
//! | `<dir>/<SceneName>.usd` | the stage to open: stage metadata (`upAxis = "Y"`, `metersPerUnit = 1`, `timeCodesPerSecond` = `framesPerSecond` = `FramesPerSecond`, `startTimeCode`, `endTimeCode` = last frame written), the topology layer as a sublayer, and on `/<Scene>` the `clips` metadata (template `usd/<SceneName>.####.usda`, start/end = the frames on disk, stride 1) |
//! | `<dir>/usd/<SceneName>.topology.usda` | every prim with what does not change: the fluids' `ids`, `widths`, `primvars:displayColor`; the objects' meshes, their `primvars:displayColor` and `xformOpOrder` |
//! | `<dir>/usd/<SceneName>.manifest.usda` | the attributes that the clips hold (`points`, `velocities`, `extent`, `xformOp:*`, surface meshes) |
//! | `<dir>/usd/<SceneName>.<frame:04>.usda` | frame `n`'s clip: its time-varying values as time samples at time code `n` |
//!
//! Each file is written atomically; the stage is rewritten (a few hundred bytes) after
//! each frame's clip has landed, so it always ends at the last complete frame, and a run
//! stopped early leaves a stage whose `endTimeCode` is the last frame written. Nothing
//! grows with the number of frames: a long run holds no frame in memory after writing
//! it and rewrites no large file.
//!
//! Prims: `/<Scene>` (`Xform`), per fluid `/<Scene>/<Fluid>` (`Points`), per object
//! `/<Scene>/<Object>` (`Mesh`; `Xform` when its mesh is unknown) with
//! `xformOp:translate` (`Position`), `xformOp:orient` (`Rotation`) and `xformOp:scale`
//! (`UniformScale`) in that order (scale first, then rotate, then translate), and per
//! surfaced fluid `/<Scene>/<Fluid>_surface` (`Mesh`). Names that are not USD
//! identifiers are made into one by [`prim_name`] (`fig501-interactions` becomes
//! `fig501_interactions`).
//!
//! Text `usda`, not binary crate files: the one pure-Rust crate that writes crate files,
//! `openusd` (0.8.0, with a `CrateWriter` since 0.5), needs rustc 1.96 (this project
//! builds with 1.95) and is pre-1.0 with a writer API that changed between releases.
//! USD reads both behind the same `.usd` name.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::error::OutputError;
use super::frame::{FluidFrame, FrameRecord};
use super::layout::OutputLayout;
use super::save::Save;
use super::stage_info::{FluidInfo, StageInfo};
use crate::geometry::mesh::Mesh;

/// One fluid's surface mesh at one frame (the `surface` format's triangles), for
/// `/<Scene>/<Fluid>_surface`.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceMesh<'a> {
    /// The fluid's `Name`.
    pub fluid: &'a str,
    /// Vertex positions (length).
    pub vertices: &'a [[f32; 3]],
    /// One unit normal per vertex, or empty.
    pub normals: &'a [[f32; 3]],
    /// Triangles indexing `vertices`, counter-clockwise seen from outside.
    pub triangles: &'a [[u32; 3]],
}

/// `<sim dir>/<SceneName>.usd`, the stage to open.
pub fn stage_path(layout: &OutputLayout) -> PathBuf {
    layout
        .sim_dir()
        .join(format!("{}.usd", layout.scene_name()))
}

/// `<sim dir>/usd/<SceneName>.<frame:04>.usda`, frame `frame`'s clip layer.
pub fn clip_path(layout: &OutputLayout, frame: u32) -> PathBuf {
    layout
        .usd_dir()
        .join(format!("{}.{frame:04}.usda", layout.scene_name()))
}

fn topology_name(scene: &str) -> String {
    format!("{scene}.topology.usda")
}

fn manifest_name(scene: &str) -> String {
    format!("{scene}.manifest.usda")
}

/// `name` as a USD prim name (an identifier: `[A-Za-z_][A-Za-z0-9_]*`): every other
/// character becomes `_`, and a leading digit gets a `_` in front.
pub fn prim_name(name: &str) -> String {
    let mut out: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, '_');
    }
    out
}

/// Escapes `s` for a double-quoted usda string.
fn usd_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Checks that the scene's, fluids', objects' and surfaces' prim names are distinct
/// siblings (after [`prim_name`]).
fn check_prim_names(frame: &FrameRecord, surfaced: &[String]) -> Result<(), OutputError> {
    let mut seen: HashMap<String, &str> = HashMap::new();
    let surfaces: Vec<String> = surfaced.iter().map(|f| format!("{f}_surface")).collect();
    let names = frame
        .fluids
        .iter()
        .map(|f| f.name.as_str())
        .chain(frame.objects.iter().map(|o| o.name.as_str()))
        .chain(surfaces.iter().map(String::as_str));
    for name in names {
        if let Some(_other) = seen.insert(prim_name(name), name) {
            return Err(OutputError::InvalidName {
                name: name.to_string(),
                reason: "its USD prim name (letters, digits and _ only) is the same as another fluid's or object's",
            });
        }
    }
    Ok(())
}

/// Writes `[(x, y, z), ...]`.
fn vec3_array<T: std::fmt::Debug>(w: &mut impl Write, data: &[[T; 3]]) -> io::Result<()> {
    w.write_all(b"[")?;
    for (k, v) in data.iter().enumerate() {
        if k > 0 {
            w.write_all(b", ")?;
        }
        write!(w, "({:?}, {:?}, {:?})", v[0], v[1], v[2])?;
    }
    w.write_all(b"]")
}

/// The box of `points` grown by `pad` on every side, as a usda `float3[]` extent.
fn extent(points: &[[f32; 3]], pad: f32) -> Option<[[f32; 3]; 2]> {
    let first = points.first()?;
    let mut lo = *first;
    let mut hi = *first;
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    for a in 0..3 {
        lo[a] -= pad;
        hi[a] += pad;
    }
    Some([lo, hi])
}

fn fluid_info<'a>(info: Option<&'a StageInfo>, name: &str) -> Option<&'a FluidInfo> {
    info.and_then(|i| i.fluids.iter().find(|f| f.name == name))
}

fn object_mesh<'a>(info: Option<&'a StageInfo>, name: &str) -> Option<(&'a Mesh, [f64; 3])> {
    info.and_then(|i| i.objects.iter().find(|o| o.name == name))
        .and_then(|o| o.mesh.as_ref().map(|m| (m, o.colour)))
}

fn surfaced(info: Option<&StageInfo>) -> &[String] {
    info.map_or(&[], |i| i.surfaced.as_slice())
}

/// Encodes the topology layer: every prim of the frame's fluids and objects (and the
/// surfaced fluids' `_surface` meshes) with what does not change over the run.
/// `frame` gives the prims (names, particle counts and ids); `info` the widths,
/// colours and object meshes.
pub fn write_topology(
    scene_name: &str,
    info: Option<&StageInfo>,
    frame: &FrameRecord,
    out: impl Write,
) -> io::Result<()> {
    let mut w = io::BufWriter::with_capacity(1 << 20, out);
    writeln!(w, "#usda 1.0")?;
    writeln!(
        w,
        "(\n    doc = \"softsub: prims and static attributes of {}\"\n)\n",
        usd_string(scene_name).trim_matches('"')
    )?;
    writeln!(w, "def Xform {}\n{{", usd_string(&prim_name(scene_name)))?;
    for fluid in &frame.fluids {
        writeln!(
            w,
            "    def Points {}\n    {{\n        point3f[] points\n        vector3f[] velocities\n        float3[] extent",
            usd_string(&prim_name(&fluid.name))
        )?;
        let n = fluid.positions.len();
        let varying = fluid_info(info, &fluid.name).is_some_and(|f| f.changes_count);
        if varying {
            // A pouring fluid: each clip holds its frame's ids and widths.
            w.write_all(b"        int64[] ids\n        float[] widths\n")?;
        } else {
            ids_array(&mut w, fluid)?;
        }
        if let Some(fi) = fluid_info(info, &fluid.name) {
            if !varying {
                widths_array(&mut w, n, fi.particle_size as f32)?;
            }
            let c = fi.colour.map(|c| c as f32);
            writeln!(
                w,
                "        color3f[] primvars:displayColor = [({:?}, {:?}, {:?})] (\n            interpolation = \"constant\"\n        )",
                c[0], c[1], c[2]
            )?;
        }
        writeln!(w, "    }}\n")?;
    }
    for object in &frame.objects {
        let name = usd_string(&prim_name(&object.name));
        match object_mesh(info, &object.name) {
            Some((mesh, colour)) => {
                writeln!(w, "    def Mesh {name}\n    {{")?;
                w.write_all(b"        point3f[] points = ")?;
                let points: Vec<[f32; 3]> =
                    mesh.vertices.iter().map(|v| v.map(|c| c as f32)).collect();
                vec3_array(&mut w, &points)?;
                w.write_all(b"\n        int[] faceVertexCounts = [")?;
                for k in 0..mesh.triangles.len() {
                    if k > 0 {
                        w.write_all(b", ")?;
                    }
                    w.write_all(b"3")?;
                }
                w.write_all(b"]\n        int[] faceVertexIndices = [")?;
                for (k, t) in mesh.triangles.iter().enumerate() {
                    if k > 0 {
                        w.write_all(b", ")?;
                    }
                    write!(w, "{}, {}, {}", t[0], t[1], t[2])?;
                }
                w.write_all(b"]\n")?;
                if let Some([lo, hi]) = extent(&points, 0.0) {
                    writeln!(
                        w,
                        "        float3[] extent = [({:?}, {:?}, {:?}), ({:?}, {:?}, {:?})]",
                        lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
                    )?;
                }
                writeln!(w, "        uniform token subdivisionScheme = \"none\"")?;
                let c = colour.map(|c| c as f32);
                writeln!(
                    w,
                    "        color3f[] primvars:displayColor = [({:?}, {:?}, {:?})] (\n            interpolation = \"constant\"\n        )",
                    c[0], c[1], c[2]
                )?;
            }
            None => writeln!(w, "    def Xform {name}\n    {{")?,
        }
        // Clips hold values only: every attribute they give values to is declared
        // here (without a value, which would be stronger than the clips').
        writeln!(
            w,
            "        double3 xformOp:translate\n        quatd xformOp:orient\n        double3 xformOp:scale\n        uniform token[] xformOpOrder = [\"xformOp:translate\", \"xformOp:orient\", \"xformOp:scale\"]\n    }}\n"
        )?;
    }
    for fluid in surfaced(info) {
        writeln!(
            w,
            "    def Mesh {}\n    {{\n        point3f[] points\n        normal3f[] normals\n        int[] faceVertexCounts\n        int[] faceVertexIndices\n        float3[] extent\n        uniform token subdivisionScheme = \"none\"\n    }}\n",
            usd_string(&prim_name(&format!("{fluid}_surface")))
        )?;
    }
    writeln!(w, "}}")?;
    w.flush()
}

/// `int64[] ids = [...]` of the fluid's particles, a line.
fn ids_array(w: &mut impl Write, fluid: &FluidFrame) -> io::Result<()> {
    w.write_all(b"        int64[] ids = [")?;
    for k in 0..fluid.positions.len() {
        if k > 0 {
            w.write_all(b", ")?;
        }
        write!(w, "{}", fluid.id(k))?;
    }
    w.write_all(b"]\n")
}

/// `float[] widths = [...]`, `n` times `width`, a line.
fn widths_array(w: &mut impl Write, n: usize, width: f32) -> io::Result<()> {
    w.write_all(b"        float[] widths = [")?;
    for k in 0..n {
        if k > 0 {
            w.write_all(b", ")?;
        }
        write!(w, "{width:?}")?;
    }
    w.write_all(b"]\n")
}

/// Encodes the clips' manifest: every attribute the clip layers hold, declared without
/// values.
pub fn write_manifest(
    scene_name: &str,
    info: Option<&StageInfo>,
    frame: &FrameRecord,
    out: impl Write,
) -> io::Result<()> {
    let mut w = io::BufWriter::new(out);
    writeln!(w, "#usda 1.0\n")?;
    writeln!(w, "over {}\n{{", usd_string(&prim_name(scene_name)))?;
    for fluid in &frame.fluids {
        let varying = fluid_info(info, &fluid.name).is_some_and(|f| f.changes_count);
        writeln!(
            w,
            "    over {}\n    {{\n        point3f[] points\n        vector3f[] velocities\n        float3[] extent{}\n    }}",
            usd_string(&prim_name(&fluid.name)),
            if varying {
                "\n        int64[] ids\n        float[] widths"
            } else {
                ""
            }
        )?;
    }
    for object in &frame.objects {
        writeln!(
            w,
            "    over {}\n    {{\n        double3 xformOp:translate\n        quatd xformOp:orient\n        double3 xformOp:scale\n    }}",
            usd_string(&prim_name(&object.name))
        )?;
    }
    for fluid in surfaced(info) {
        writeln!(
            w,
            "    over {}\n    {{\n        point3f[] points\n        normal3f[] normals\n        int[] faceVertexCounts\n        int[] faceVertexIndices\n        float3[] extent\n    }}",
            usd_string(&prim_name(&format!("{fluid}_surface")))
        )?;
    }
    writeln!(w, "}}")?;
    w.flush()
}

/// Encodes frame `frame.number`'s clip layer: its points, velocities (when known) and
/// extents, the objects' transforms, and the given surface meshes, as time samples at
/// time code `frame.number`.
pub fn write_clip(
    scene_name: &str,
    info: Option<&StageInfo>,
    frame: &FrameRecord,
    surfaces: &[SurfaceMesh<'_>],
    out: impl Write,
) -> io::Result<()> {
    let t = frame.number;
    let mut w = io::BufWriter::with_capacity(1 << 20, out);
    writeln!(
        w,
        "#usda 1.0\n(\n    startTimeCode = {t}\n    endTimeCode = {t}\n)\n"
    )?;
    writeln!(w, "over {}\n{{", usd_string(&prim_name(scene_name)))?;
    for fluid in &frame.fluids {
        writeln!(
            w,
            "    over {}\n    {{",
            usd_string(&prim_name(&fluid.name))
        )?;
        write!(
            w,
            "        point3f[] points.timeSamples = {{\n            {t}: "
        )?;
        vec3_array(&mut w, &fluid.positions)?;
        writeln!(w, ",\n        }}")?;
        if let Some(fi) = fluid_info(info, &fluid.name).filter(|f| f.changes_count) {
            // A pouring fluid: this frame's ids and widths (readers follow the ids).
            let mut line = Vec::new();
            ids_array(&mut line, fluid)?;
            let text = String::from_utf8_lossy(&line);
            let values = text.trim().trim_start_matches("int64[] ids = ");
            writeln!(
                w,
                "        int64[] ids.timeSamples = {{\n            {t}: {values},\n        }}"
            )?;
            line.clear();
            widths_array(&mut line, fluid.positions.len(), fi.particle_size as f32)?;
            let text = String::from_utf8_lossy(&line);
            let values = text.trim().trim_start_matches("float[] widths = ");
            writeln!(
                w,
                "        float[] widths.timeSamples = {{\n            {t}: {values},\n        }}"
            )?;
        }
        if !fluid.velocities.is_empty() {
            write!(
                w,
                "        vector3f[] velocities.timeSamples = {{\n            {t}: "
            )?;
            vec3_array(&mut w, &fluid.velocities)?;
            writeln!(w, ",\n        }}")?;
        }
        let pad = fluid_info(info, &fluid.name).map_or(0.0, |f| (f.particle_size / 2.0) as f32);
        if let Some([lo, hi]) = extent(&fluid.positions, pad) {
            writeln!(
                w,
                "        float3[] extent.timeSamples = {{\n            {t}: [({:?}, {:?}, {:?}), ({:?}, {:?}, {:?})],\n        }}",
                lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
            )?;
        }
        writeln!(w, "    }}")?;
    }
    for object in &frame.objects {
        let p = object.position;
        let q = object.rotation; // x y z w; usda quaternions are (real, i, j, k)
        let s = object.uniform_scale;
        writeln!(
            w,
            "    over {}\n    {{\n        double3 xformOp:translate.timeSamples = {{ {t}: ({:?}, {:?}, {:?}) }}\n        quatd xformOp:orient.timeSamples = {{ {t}: ({:?}, {:?}, {:?}, {:?}) }}\n        double3 xformOp:scale.timeSamples = {{ {t}: ({s:?}, {s:?}, {s:?}) }}\n    }}",
            usd_string(&prim_name(&object.name)),
            p[0],
            p[1],
            p[2],
            q[3],
            q[0],
            q[1],
            q[2]
        )?;
    }
    for surface in surfaces {
        writeln!(
            w,
            "    over {}\n    {{",
            usd_string(&prim_name(&format!("{}_surface", surface.fluid)))
        )?;
        write!(w, "        point3f[] points.timeSamples = {{ {t}: ")?;
        vec3_array(&mut w, surface.vertices)?;
        writeln!(w, " }}")?;
        if surface.normals.len() == surface.vertices.len() && !surface.normals.is_empty() {
            write!(w, "        normal3f[] normals.timeSamples = {{ {t}: ")?;
            vec3_array(&mut w, surface.normals)?;
            writeln!(w, " }}")?;
        }
        write!(w, "        int[] faceVertexCounts.timeSamples = {{ {t}: [")?;
        for k in 0..surface.triangles.len() {
            if k > 0 {
                w.write_all(b", ")?;
            }
            w.write_all(b"3")?;
        }
        write!(
            w,
            "] }}\n        int[] faceVertexIndices.timeSamples = {{ {t}: ["
        )?;
        for (k, tri) in surface.triangles.iter().enumerate() {
            if k > 0 {
                w.write_all(b", ")?;
            }
            write!(w, "{}, {}, {}", tri[0], tri[1], tri[2])?;
        }
        writeln!(w, "] }}")?;
        if let Some([lo, hi]) = extent(surface.vertices, 0.0) {
            writeln!(
                w,
                "        float3[] extent.timeSamples = {{ {t}: [({:?}, {:?}, {:?}), ({:?}, {:?}, {:?})] }}",
                lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
            )?;
        }
        writeln!(w, "    }}")?;
    }
    writeln!(w, "}}")?;
    w.flush()
}

/// Encodes the stage: metadata, the topology sublayer, and the clips over frames
/// `first..=last` at `fps` frames per second.
pub fn write_stage(
    scene_name: &str,
    fps: f64,
    first: u32,
    last: u32,
    out: impl Write,
) -> io::Result<()> {
    let prim = prim_name(scene_name);
    let mut w = io::BufWriter::new(out);
    writeln!(w, "#usda 1.0")?;
    writeln!(w, "(")?;
    writeln!(w, "    defaultPrim = {}", usd_string(&prim))?;
    writeln!(
        w,
        "    doc = \"softsub run of {}: frames {first} to {last}\"",
        usd_string(scene_name).trim_matches('"')
    )?;
    writeln!(w, "    upAxis = \"Y\"")?;
    writeln!(w, "    metersPerUnit = 1")?;
    writeln!(w, "    timeCodesPerSecond = {fps:?}")?;
    writeln!(w, "    framesPerSecond = {fps:?}")?;
    writeln!(w, "    startTimeCode = {first}")?;
    writeln!(w, "    endTimeCode = {last}")?;
    writeln!(
        w,
        "    subLayers = [\n        @./usd/{}@\n    ]",
        topology_name(scene_name)
    )?;
    writeln!(w, ")\n")?;
    writeln!(w, "over {} (", usd_string(&prim))?;
    writeln!(w, "    clips = {{")?;
    writeln!(w, "        dictionary default = {{")?;
    writeln!(
        w,
        "            asset manifestAssetPath = @./usd/{}@",
        manifest_name(scene_name)
    )?;
    writeln!(
        w,
        "            string primPath = {}",
        usd_string(&format!("/{prim}"))
    )?;
    writeln!(
        w,
        "            string templateAssetPath = {}",
        usd_string(&format!("./usd/{scene_name}.####.usda"))
    )?;
    writeln!(w, "            double templateStartTime = {first}")?;
    writeln!(w, "            double templateEndTime = {last}")?;
    writeln!(w, "            double templateStride = 1")?;
    writeln!(w, "        }}")?;
    writeln!(w, "    }}")?;
    writeln!(w, ")\n{{\n}}")?;
    w.flush()
}

/// Writes a run's USD layers frame by frame (see the module docs): on the first frame
/// the topology and manifest, on every frame its clip ([`Self::write_frame`]) and then
/// the stage ([`Self::finish_frame`]).
#[derive(Debug, Default)]
pub struct StageWriter {
    started: bool,
    /// First and last frame the stage covers (all clips in between are on disk).
    span: Option<(u32, u32)>,
}

impl StageWriter {
    /// A writer that has written nothing yet.
    pub fn new() -> StageWriter {
        StageWriter::default()
    }

    /// Writes frame `frame`'s clip layer (and, on the first frame, the topology and
    /// manifest layers), each atomically. Returns (files, bytes).
    ///
    /// Errors: [`OutputError::InvalidName`] when two prim names collide (before anything
    /// is written); [`OutputError::CreateDir`]; [`OutputError::Write`] naming the file.
    pub fn write_frame(
        &mut self,
        layout: &OutputLayout,
        save: Save<'_>,
        frame: &FrameRecord,
        surfaces: &[SurfaceMesh<'_>],
    ) -> Result<(usize, u64), OutputError> {
        let scene = layout.scene_name();
        let info = layout.stage_info();
        let dir = layout.usd_dir();
        let mut files = 0;
        let mut bytes = 0;
        if !self.started {
            check_prim_names(frame, surfaced(info))?;
            create_dir(&dir)?;
            for (name, manifest) in [(topology_name(scene), false), (manifest_name(scene), true)] {
                bytes += save(&dir.join(name), frame.number, &mut |f| {
                    if manifest {
                        write_manifest(scene, info, frame, f)
                    } else {
                        write_topology(scene, info, frame, f)
                    }
                })?;
                files += 1;
            }
            self.started = true;
        }
        bytes += save(&clip_path(layout, frame.number), frame.number, &mut |f| {
            write_clip(scene, info, frame, surfaces, f)
        })?;
        Ok((files + 1, bytes))
    }

    /// Rewrites the stage so that it ends at `frame` (whose clip
    /// [`Self::write_frame`] wrote). It starts at the first frame this writer wrote, or
    /// earlier where the clips of the frames before it are already on disk (an export of
    /// a later range joins an earlier one). After a gap (a frame that does not follow
    /// the last one) the stage restarts from the new frame. Returns the bytes written.
    pub fn finish_frame(
        &mut self,
        layout: &OutputLayout,
        save: Save<'_>,
        frame: u32,
    ) -> Result<u64, OutputError> {
        let span = match self.span {
            Some((first, last)) if last.checked_add(1) == Some(frame) => (first, frame),
            previous => {
                if previous.is_some() {
                    log::warn!(
                        "USD: frame {frame} does not follow the last frame written; the stage restarts at it"
                    );
                }
                let mut first = frame;
                while first > 0 && clip_path(layout, first - 1).is_file() {
                    first -= 1;
                }
                (first, frame)
            }
        };
        let bytes = save(&stage_path(layout), frame, &mut |f| {
            write_stage(
                layout.scene_name(),
                layout.frames_per_second(),
                span.0,
                span.1,
                f,
            )
        })?;
        self.span = Some(span);
        Ok(bytes)
    }

    /// First and last frame the stage covers so far.
    pub fn span(&self) -> Option<(u32, u32)> {
        self.span
    }
}

fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::{FluidFrame, ObjectFrame};

    #[test]
    fn prim_names_are_identifiers() {
        assert_eq!(prim_name("fig501-interactions"), "fig501_interactions");
        assert_eq!(prim_name("3d"), "_3d");
        assert_eq!(prim_name(""), "_");
        assert_eq!(prim_name("jam"), "jam");
    }

    #[test]
    fn colliding_prim_names_are_refused() {
        let fluid = |name: &str| FluidFrame {
            name: name.into(),
            positions: vec![],
            velocities: vec![],
            first_id: 0,
            ids: Vec::new(),
        };
        let frame = FrameRecord {
            number: 0,
            time: 0.0,
            fluids: vec![fluid("a-b"), fluid("a_b")],
            objects: vec![],
        };
        assert!(matches!(
            check_prim_names(&frame, &[]),
            Err(OutputError::InvalidName { .. })
        ));
    }

    #[test]
    fn clip_holds_samples_at_the_frame() {
        let frame = FrameRecord {
            number: 12,
            time: 0.5,
            fluids: vec![FluidFrame {
                name: "jam".into(),
                positions: vec![[1.0, 2.0, 3.0]],
                velocities: vec![[0.0, -1.0, 0.0]],
                first_id: 0,
                ids: Vec::new(),
            }],
            objects: vec![ObjectFrame {
                name: "ball".into(),
                uniform_scale: 2.0,
                position: [0.0, 3.5, 0.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
                filename: "x.obj".into(),
            }],
        };
        let mut out = Vec::new();
        write_clip("s", None, &frame, &[], &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("12: [(1.0, 2.0, 3.0)]"), "{text}");
        assert!(text.contains("quatd xformOp:orient.timeSamples = { 12: (1.0, 0.0, 0.0, 0.0) }"));
        assert!(text.contains("double3 xformOp:scale.timeSamples = { 12: (2.0, 2.0, 2.0) }"));
    }
}
