//! `softsub export SIMDIR --format usd,ply,vtk,surface [--frames A..B] [--out DIR]`: the
//! USD, PLY, VTK and surface files of a run already on disk, from its `.sim` frames
//! (velocities from the `.pdc` caches where present, else none; with `surface` and `usd`
//! the stage holds the meshes too, as a run's does).
//!
//! Entry points: [`export`] (reads the frames with [`crate::recorded::RecordedRun`] and
//! writes them through the same [`crate::output::writer::FrameWriter`] as `run --format`, so an
//! export's files equal those of the run, and a range's files equal those frames of a
//! full export) and [`stage_info`] (the USD stage's widths, colours and meshes of a
//! recorded run).

use std::path::{Path, PathBuf};

use crate::output::error::OutputError;
use crate::output::frame::FrameRecord;
use crate::output::layout::{OutputFormats, OutputLayout};
use crate::output::stage_info::{ObjectInfo, StageInfo};
use crate::output::writer::{FrameWriter, WriteStats};
use crate::recorded::{FrameRange, RecordedError, RecordedRun};

/// Everything that can stop an export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// `--format` names a format export cannot write.
    #[error("export writes usd, ply, vtk and surface; `{0}` is the run's own input format")]
    InputFormat(&'static str),
    /// Reading the recorded run failed (names the file).
    #[error(transparent)]
    Recorded(#[from] RecordedError),
    /// Writing failed (names the file).
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The output folder is locked by a run or another export (names the holder).
    #[error(transparent)]
    Lock(#[from] crate::output::lock::LockError),
}

/// What the USD stage needs for `run`: the scene's widths and colours and each object's
/// mesh, read from the `Filename` of `first`'s objects: relative to the sim folder
/// itself, where `run` writes `<SceneName>Geo/` (`output::layout::object_mesh_filename`),
/// else to the folder above it (the thesis's layout, `Geo` beside `Sim`). An object
/// whose mesh does not load gets a transform only (a warning).
pub fn stage_info(run: &RecordedRun, first: &FrameRecord) -> StageInfo {
    let mut info = StageInfo::from_scene(&run.scene, &[]);
    let above = run.sim_dir.parent().unwrap_or(Path::new(""));
    info.objects = first
        .objects
        .iter()
        .map(|o| {
            let (inside, beside) = (run.sim_dir.join(&o.filename), above.join(&o.filename));
            let path = if !inside.is_file() && beside.is_file() {
                beside
            } else {
                inside
            };
            let mesh = match crate::geometry::mesh::load_obj(&path) {
                Ok(m) => Some(m),
                Err(e) => {
                    log::warn!(
                        "object {:?}: no mesh for USD ({e}); its prim gets the transform only",
                        o.name
                    );
                    None
                }
            };
            ObjectInfo {
                name: o.name.clone(),
                mesh,
            }
        })
        .collect();
    info
}

/// Writes `formats` (only `usd`, `ply`, `vtk`, `surface`) of the frames `range` (all without one)
/// of `run` into `out` (default: the sim folder itself), atomically per file, on a
/// writer thread while the next frame is read. `progress(done, total)` after each
/// frame. Returns what was written and the frames exported.
///
/// The output folder's lock ([`crate::output::lock::OutputLock`], as `run` takes it) is
/// held while the files are written.
///
/// Errors: [`ExportError::Lock`] when a run or another export holds the output folder;
/// [`ExportError::InputFormat`] for `sim`/`pdc`; [`ExportError::Recorded`] for
/// a range with frames not recorded, or naming a file that does not read (the frames
/// before it are written in full); [`ExportError::Output`] naming a file that does not
/// write.
pub fn export(
    run: &RecordedRun,
    formats: OutputFormats,
    range: Option<FrameRange>,
    out: Option<PathBuf>,
    mut progress: impl FnMut(usize, usize),
) -> Result<(WriteStats, Vec<u32>), ExportError> {
    if formats.sim {
        return Err(ExportError::InputFormat("sim"));
    }
    if formats.pdc {
        return Err(ExportError::InputFormat("pdc"));
    }
    let frames = run.select(range)?;
    let Some(&first_n) = frames.first() else {
        return Ok((WriteStats::default(), frames));
    };
    let first = run.read_frame(first_n)?;
    let out_dir = out.unwrap_or_else(|| run.sim_dir.clone());
    let mut info = stage_info(run, &first);
    let mut layout = OutputLayout::new(
        &run.scene_path,
        &run.scene.name,
        run.scene.frames_per_second,
        Some(out_dir),
        formats,
    )?;
    if formats.surface {
        // As `softsub surface` and `run --format surface` make them (refused before
        // anything is written when the machine cannot hold them).
        let job = crate::surface::SurfaceJob::of_scene(&run.scene);
        job.check_memory(|i| &run.scene.fluids[i].positions)
            .map_err(OutputError::Surface)?;
        info.surfaced = run.scene.fluids.iter().map(|f| f.name.clone()).collect();
        layout = layout.with_surface(job);
    }
    let layout = layout.with_stage_info(info);
    // One writer a folder: the lock `run` takes, held until every file is written (a
    // `run --resume` into the same folder is refused meanwhile, and this export is
    // refused while one runs).
    std::fs::create_dir_all(layout.sim_dir()).map_err(|source| OutputError::CreateDir {
        path: layout.sim_dir().to_path_buf(),
        source,
    })?;
    let _lock = crate::output::lock::OutputLock::acquire(layout.sim_dir())?;
    layout.prepare()?;
    let writer = FrameWriter::start(layout)?;
    let total = frames.len();
    let mut pending = Some(first);
    let mut result: Result<(), ExportError> = Ok(());
    for (k, &n) in frames.iter().enumerate() {
        let frame = match pending.take() {
            Some(f) => f,
            None => match run.read_frame(n) {
                Ok(f) => f,
                Err(e) => {
                    result = Err(e.into());
                    break;
                }
            },
        };
        if let Err(e) = writer.submit(frame) {
            result = Err(e.into());
            break;
        }
        progress(k + 1, total);
    }
    // Frames submitted before a failure are written in full.
    let stats = writer.finish();
    result?;
    Ok((stats?, frames))
}
