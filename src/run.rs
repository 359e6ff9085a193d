//! The frame loop: advance a solver frame by frame, record snapshots through the
//! background writer, check health, report throughput.
//!
//! Entry point: [`simulate`]. When recording, each object's mesh is written once to
//! `<SceneName>Geo/` before frame 0 ([`crate::output::geo::write_object_meshes`]).

use crate::analysis::health::{HealthBounds, check_health};
use crate::backend::error::SimError;
use crate::backend::solver::Solver;
use crate::output::geo::write_object_meshes;
use crate::output::stage_info::StageInfo;
use crate::output::{FrameRecord, FrameWriter, OutputError, OutputLayout};
use std::time::Instant;

/// Errors of a run: the simulation's or the output's.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// What to run.
pub struct RunConfig {
    /// Frames to simulate after frame 0.
    pub frames: u32,
    /// Where to record; `None` simulates without writing (`--no-record`).
    pub layout: Option<OutputLayout>,
    /// Check every recorded frame for divergence (and every `check_every` frames when not
    /// recording); 0 checks recorded frames only.
    pub check_every: u32,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    pub particles: usize,
    pub frames: u32,
    pub substeps_per_frame: u32,
    /// Wall time of the whole loop (seconds), writing included.
    pub seconds: f64,
    /// Particle-substeps per second over the loop.
    pub particle_substeps_per_second: f64,
    /// Files written (0 with `--no-record`).
    pub files: u64,
    /// Bytes written.
    pub bytes: u64,
}

/// Runs `config.frames` frames. Frame 0 (the initial state) is recorded first. On a
/// simulation error every frame recorded before it is written in full before the error
/// returns; nothing after it is written.
pub fn simulate(
    solver: &mut dyn Solver,
    config: RunConfig,
    mut progress: impl FnMut(u32),
) -> Result<RunSummary, RunError> {
    let world = solver.world().clone();
    let bounds = HealthBounds::of(solver.world());
    let mut geo = (0, 0);
    let writer = match config.layout {
        Some(layout) => {
            let meshes: Vec<(&str, &crate::geometry::mesh::Mesh)> = world
                .bodies
                .iter()
                .map(|b| (b.body.name.as_str(), &*b.mesh))
                .collect();
            geo = write_object_meshes(&layout, &meshes)?;
            let layout = if layout.formats().usd && layout.stage_info().is_none() {
                layout.with_stage_info(StageInfo::from_scene(&world.scene, &meshes))
            } else {
                layout
            };
            Some(FrameWriter::start(layout)?)
        }
        None => None,
    };
    let recording = writer.is_some();
    let start = Instant::now();
    let mut result: Result<(), RunError> = Ok(());
    let deliver = |solver: &mut dyn Solver, wait: bool| -> Result<(), RunError> {
        for s in solver.take_snapshots(wait)? {
            check_health(&world, &s, &bounds)?;
            if let Some(w) = writer.as_ref() {
                w.submit(FrameRecord::from_snapshot(&s, &world))?;
            }
        }
        Ok(())
    };
    if recording {
        result = solver.request_snapshot(0).map_err(RunError::from);
    }
    if result.is_ok() {
        for f in 1..=config.frames {
            let step = (|| -> Result<(), RunError> {
                solver.step_frame(f)?;
                let check = config.check_every > 0 && f % config.check_every == 0;
                if recording || check || f == config.frames {
                    solver.request_snapshot(f)?;
                }
                deliver(solver, false)
            })();
            if let Err(e) = step {
                result = Err(e);
                break;
            }
            progress(f);
        }
    }
    if result.is_ok() {
        result = deliver(solver, true);
    } else {
        // Keep what was good: frames already read back are written; the rest dropped.
        let _ = solver.take_snapshots(true);
    }
    let stats = writer.map(|w| w.finish());
    let seconds = start.elapsed().as_secs_f64();
    result?;
    let (files, bytes) = match stats {
        Some(s) => {
            let s = s?;
            (s.files + geo.0, s.bytes + geo.1)
        }
        None => (0, 0),
    };
    let particles = world.particle_count();
    let work = particles as f64 * config.frames as f64 * world.substeps as f64;
    Ok(RunSummary {
        particles,
        frames: config.frames,
        substeps_per_frame: world.substeps,
        seconds,
        particle_substeps_per_second: if seconds > 0.0 { work / seconds } else { 0.0 },
        files,
        bytes,
    })
}
