//! The `surface` output format: `surface/<FluidName>.<frame:04>.obj` per fluid per frame
//! (spec, "Other outputs"), the meshes of [`crate::surface`], each file written atomically.
//!
//! Entry points: [`surface_frame`] (every fluid of a frame), [`write_frame_surfaces`] (the
//! frame's files, as the writer thread calls it), [`surface_path`].

use std::path::PathBuf;

use super::error::OutputError;
use super::frame::FrameRecord;
use super::layout::{OutputLayout, check_file_component};
use crate::surface::{FluidSurface, SurfaceError, SurfaceJob, obj, surface_fluid};

/// The surfaces of every fluid of `frame`, in scene order.
pub fn surface_frame(
    job: &SurfaceJob,
    frame: &FrameRecord,
) -> Result<Vec<FluidSurface>, SurfaceError> {
    if frame.fluids.len() != job.fluids.len() {
        return Err(SurfaceError::FluidCount {
            frame: frame.number,
            found: frame.fluids.len(),
            expected: job.fluids.len(),
        });
    }
    frame
        .fluids
        .iter()
        .zip(&job.fluids)
        .map(|(f, s)| surface_fluid(&f.positions, s, job.walls))
        .collect()
}

/// Writes `path` atomically as the writer does (`.<name>.tmp-<pid>` in the same folder,
/// optionally `sync_data`, rename; the temporary file removed on failure). Here rather than
/// shared with `output::writer`, which calls this module. Returns the file's size.
fn write_atomic(
    path: &std::path::Path,
    frame: u32,
    sync: bool,
    encode: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<u64, OutputError> {
    let tmp = crate::host::files::temp_path(path);
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        encode(&mut file)?;
        if sync {
            file.sync_data()?;
        }
        let bytes = file.metadata()?.len();
        drop(file);
        std::fs::rename(&tmp, path)?;
        Ok(bytes)
    })();
    result.map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        OutputError::Write {
            frame,
            path: path.to_path_buf(),
            source,
        }
    })
}

/// `<sim dir>/surface/<fluid>.<frame:04>.obj`.
pub fn surface_path(layout: &OutputLayout, fluid: &str, frame: u32) -> PathBuf {
    layout.surface_dir().join(format!("{fluid}.{frame:04}.obj"))
}

/// What [`write_frame_surfaces`] did for one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameSurfaceStats {
    /// Files written.
    pub files: usize,
    /// Bytes written.
    pub bytes: u64,
    /// Triangles, all fluids.
    pub triangles: usize,
    /// Per fluid (scene order): enclosed volume and `N × s³` (length³).
    pub volumes: Vec<(f64, f64)>,
}

/// Surfaces every fluid of `frame` and writes `surface/<fluid>.<frame:04>.obj` under the
/// layout's folder, each atomically (temporary name in the same folder, then rename).
pub fn write_frame_surfaces(
    layout: &OutputLayout,
    job: &SurfaceJob,
    frame: &FrameRecord,
) -> Result<FrameSurfaceStats, OutputError> {
    let surfaces = surface_frame(job, frame).map_err(OutputError::Surface)?;
    write_surfaces(layout, frame, &surfaces)
}

/// Writes `surfaces` (one per fluid of `frame`, scene order, from [`surface_frame`]) as
/// `surface/<fluid>.<frame:04>.obj` under the layout's folder, each atomically.
pub fn write_surfaces(
    layout: &OutputLayout,
    frame: &FrameRecord,
    surfaces: &[FluidSurface],
) -> Result<FrameSurfaceStats, OutputError> {
    let dir = layout.surface_dir();
    std::fs::create_dir_all(&dir).map_err(|source| OutputError::CreateDir {
        path: dir.clone(),
        source,
    })?;
    let mut stats = FrameSurfaceStats::default();
    for (f, s) in frame.fluids.iter().zip(surfaces) {
        check_file_component(&f.name)?;
        let path = surface_path(layout, &f.name, frame.number);
        stats.bytes += write_atomic(&path, frame.number, layout.sync(), |out| {
            obj::write_obj(&s.mesh, &f.name, out)
        })?;
        stats.files += 1;
        stats.triangles += s.mesh.triangles.len();
        stats.volumes.push((s.volume, s.target_volume));
    }
    Ok(stats)
}

/// One fluid's surface as the USD stage takes it: vertices as `f32` (as the OBJ writes
/// them).
pub fn usd_vertices(surface: &FluidSurface) -> Vec<[f32; 3]> {
    (surface.mesh.positions.iter())
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect()
}
