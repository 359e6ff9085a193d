//! `softsub export SIMDIR --format usd,ply,vtk,surface [--frames A..B] [--out DIR]`: the
//! USD, PLY, VTK and surface files of a run already on disk, from its `.sim` frames
//! (velocities from the `.pdc` caches: every frame's, or none when the run wrote none; a
//! selection with some caches missing is refused. With `surface` and `usd` the stage
//! holds the meshes too, as a run's does). Times and the stage's rate are the run's, as
//! its `.sim` files record them, even when the scene's `FramesPerSecond` changed since.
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
use crate::recorded::{FrameRange, FramesCheck, RecordedError, RecordedRun};

/// Everything that can stop an export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Some of the frames' `.pdc` caches are missing (not all): the series would mix
    /// frames with velocities and frames without.
    #[error(
        "{missing} of the {caches} .pdc caches of these frames are missing ({names}{more}): the files would mix frames with velocities and frames without; restore them, or pick with --frames the frames that have them"
    )]
    MissingVelocities {
        /// How many are missing.
        missing: usize,
        /// How many the frames should have.
        caches: usize,
        /// The first missing ones, comma-separated.
        names: String,
        /// ", …" when more are missing than named.
        more: &'static str,
    },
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
/// mesh and colour, read from the `Filename` of `first`'s objects: relative to the sim folder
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
            // The scene's Colour (the default for an object it does not declare).
            let colour = run
                .scene
                .objects
                .iter()
                .find(|s| s.name == o.name)
                .map_or_else(crate::scene::ObjectDesc::default_colour, |s| s.colour);
            ObjectInfo {
                name: o.name.clone(),
                mesh,
                colour,
            }
        })
        .collect();
    info
}

/// Refuses the formats export cannot write: `sim` and `pdc`, the run's own input
/// ([`ExportError::InputFormat`]). [`export`] checks it first; `wedge` checks its
/// `--export-format` with it before it writes anything.
pub fn check_formats(formats: OutputFormats) -> Result<(), ExportError> {
    if formats.sim {
        return Err(ExportError::InputFormat("sim"));
    }
    if formats.pdc {
        return Err(ExportError::InputFormat("pdc"));
    }
    Ok(())
}

/// Writes `formats` (only `usd`, `ply`, `vtk`, `surface`) of the frames `range` (all without one)
/// of `run` into `out` (default: the sim folder itself), atomically per file, on a
/// writer thread while the next frame is read. `progress(done, total)` after each
/// frame. Returns what was written and the frames exported.
///
/// The output folder's lock ([`crate::output::lock::OutputLock`], as `run` takes it) is
/// held while the files are written.
///
/// Errors, before anything is written: [`ExportError::Lock`] when a run or another
/// export holds the output folder; [`ExportError::InputFormat`] for `sim`/`pdc`;
/// [`ExportError::Recorded`] for a range with frames not recorded, or a `.sim` that is
/// not a regular file, is truncated or numbered unlike its name
/// ([`RecordedRun::check_frames`]); [`ExportError::MissingVelocities`] when some but not
/// all of the frames' `.pdc` caches are there. While writing: [`ExportError::Recorded`]
/// naming a file that does not read (the frames before it are written in full);
/// [`ExportError::Output`] naming a file that does not write.
pub fn export(
    run: &RecordedRun,
    formats: OutputFormats,
    range: Option<FrameRange>,
    out: Option<PathBuf>,
    mut progress: impl FnMut(usize, usize),
) -> Result<(WriteStats, Vec<u32>), ExportError> {
    check_formats(formats)?;
    let frames = run.select(range)?;
    let Some(&first_n) = frames.first() else {
        return Ok((WriteStats::default(), frames));
    };
    // Before anything is written: every frame's .sim complete and numbered as named, and
    // velocities for every frame or for none.
    let velocities = velocity_policy(run, &run.check_frames(&frames)?)?;
    let read = |n: u32| -> Result<FrameRecord, ExportError> {
        let mut frame = run.read_frame(n)?;
        for f in &mut frame.fluids {
            if !velocities {
                f.velocities.clear();
            } else if f.velocities.len() != f.positions.len() {
                // Its cache went after the check.
                let path = run.layout()?.pdc_path(&f.name, n);
                return Err(ExportError::MissingVelocities {
                    missing: 1,
                    caches: frames.len() * run.scene.fluids.len(),
                    names: path.display().to_string(),
                    more: "",
                });
            }
        }
        Ok(frame)
    };
    let first = read(first_n)?;
    let out_dir = out.unwrap_or_else(|| run.sim_dir.clone());
    let mut info = stage_info(run, &first);
    let mut layout = OutputLayout::new(
        &run.scene_path,
        &run.scene.name,
        run.frames_per_second,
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
            None => match read(n) {
                Ok(f) => f,
                Err(e) => {
                    result = Err(e);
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

/// Whether the export carries velocities: yes when every cache of the frames is there,
/// no (with a warning) when none is (a run with `--format sim`), refused when some are
/// missing.
fn velocity_policy(run: &RecordedRun, check: &FramesCheck) -> Result<bool, ExportError> {
    let missing = check.missing_caches.len();
    if missing == 0 {
        return Ok(true);
    }
    if missing == check.caches {
        log::warn!(
            "{} holds no .pdc caches for these frames: the files carry positions only, no velocities",
            run.layout()?.pdc_dir().display()
        );
        return Ok(false);
    }
    const NAMED: usize = 5;
    Err(ExportError::MissingVelocities {
        missing,
        caches: check.caches,
        names: check
            .missing_caches
            .iter()
            .take(NAMED)
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        more: if missing > NAMED { ", …" } else { "" },
    })
}
