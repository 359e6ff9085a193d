//! The frame loop: advance a solver frame by frame, record snapshots through the
//! background writer, check health, report throughput.
//!
//! Entry points: [`simulate`], and [`simulate_long`] for runs that can stop on a signal,
//! checkpoint every recorded frame ([`crate::checkpoint`]) and resume. When recording,
//! each object's mesh is written once to `<SceneName>Geo/` before the first frame
//! ([`crate::output::geo::write_object_meshes`]).

use crate::analysis::health::{HealthBounds, check_health};
use crate::backend::error::SimError;
use crate::backend::solver::Solver;
use crate::checkpoint::{Fingerprint, RunState};
use crate::output::geo::write_object_meshes;
use crate::output::stage_info::StageInfo;
use crate::output::{FrameRecord, FrameWriter, OutputError, OutputLayout};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// What makes a run long-lived: a stop flag, a checkpoint, a state to resume from.
#[derive(Default)]
pub struct LongRun {
    /// Checked after every frame: when set, the run ends after the frame in hand, every
    /// queued file written (the CLI sets it on SIGINT/SIGTERM).
    pub stop: Option<Arc<AtomicBool>>,
    /// The solver already holds the state of this frame (restored from a checkpoint),
    /// whose files exist: the run continues with the next frame.
    pub resume_from: Option<u32>,
    /// Write the run state after each recorded frame's files (when recording).
    pub checkpoint: Option<CheckpointSpec>,
}

/// Where and what to checkpoint.
#[derive(Debug, Clone)]
pub struct CheckpointSpec {
    /// The state file ([`crate::checkpoint::state_path`]).
    pub path: PathBuf,
    pub fingerprint: Fingerprint,
    /// Rayon threads of this run (recorded: pair-once sums depend on them).
    pub threads: u32,
}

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
    /// The last frame simulated (and, when recording, written complete).
    pub last_frame: u32,
    /// Whether the stop flag ended the run early.
    pub interrupted: bool,
}

/// Runs `config.frames` frames. Frame 0 (the initial state) is recorded first. On a
/// simulation error every frame recorded before it is written in full before the error
/// returns; nothing after it is written.
pub fn simulate(
    solver: &mut dyn Solver,
    config: RunConfig,
    progress: impl FnMut(u32),
) -> Result<RunSummary, RunError> {
    simulate_long(solver, config, LongRun::default(), progress)
}

/// [`simulate`], stopping early when `long.stop` is set, writing the run state after
/// each recorded frame (`long.checkpoint`), and starting after `long.resume_from`.
pub fn simulate_long(
    solver: &mut dyn Solver,
    config: RunConfig,
    long: LongRun,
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
    let checkpoint = if recording { long.checkpoint } else { None };
    let first = long.resume_from.unwrap_or(0);
    let start = Instant::now();
    let mut result: Result<(), RunError> = Ok(());
    // Solver states captured at recorded frames, waiting for their frame's snapshot to
    // reach the writer (a GPU delivers snapshots later than it computes them).
    let mut states: VecDeque<(u32, Option<Vec<u8>>)> = VecDeque::new();
    let deliver = |solver: &mut dyn Solver,
                   states: &mut VecDeque<(u32, Option<Vec<u8>>)>,
                   wait: bool|
     -> Result<(), RunError> {
        for s in solver.take_snapshots(wait)? {
            check_health(&world, &s, &bounds)?;
            if let Some(w) = writer.as_ref() {
                w.submit(FrameRecord::from_snapshot(&s, &world))?;
                while states.front().is_some_and(|(f, _)| *f <= s.frame) {
                    let Some((f, blob)) = states.pop_front() else {
                        break;
                    };
                    if f != s.frame {
                        continue;
                    }
                    if let Some(cp) = checkpoint.as_ref() {
                        let cp = cp.clone();
                        w.submit_after(Box::new(move || {
                            let state = RunState {
                                fingerprint: cp.fingerprint,
                                last_frame: f,
                                threads: cp.threads,
                                solver: blob,
                            };
                            state
                                .write(&cp.path)
                                .map_err(|e| checkpoint_write_error(e, f))
                        }))?;
                    }
                }
            }
        }
        Ok(())
    };
    let capture = |solver: &mut dyn Solver,
                   states: &mut VecDeque<(u32, Option<Vec<u8>>)>,
                   f: u32|
     -> Result<(), RunError> {
        if checkpoint.is_some() {
            states.push_back((f, solver.save_state()?));
        }
        Ok(())
    };
    if recording && long.resume_from.is_none() {
        result = solver
            .request_snapshot(0)
            .map_err(RunError::from)
            .and_then(|()| capture(solver, &mut states, 0));
    }
    let mut last_frame = first;
    let mut interrupted = false;
    if result.is_ok() {
        for f in first + 1..=config.frames {
            let step = (|| -> Result<(), RunError> {
                solver.step_frame(f)?;
                let check = config.check_every > 0 && f % config.check_every == 0;
                if recording || check || f == config.frames {
                    solver.request_snapshot(f)?;
                    if recording {
                        capture(solver, &mut states, f)?;
                    }
                }
                deliver(solver, &mut states, false)
            })();
            if let Err(e) = step {
                result = Err(e);
                break;
            }
            last_frame = f;
            progress(f);
            if f < config.frames && long.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst)) {
                interrupted = true;
                break;
            }
        }
    }
    if result.is_ok() {
        result = deliver(solver, &mut states, true);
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
    let frames = last_frame - first;
    let work = particles as f64 * frames as f64 * world.substeps as f64;
    Ok(RunSummary {
        particles,
        frames,
        substeps_per_frame: world.substeps,
        seconds,
        particle_substeps_per_second: if seconds > 0.0 { work / seconds } else { 0.0 },
        files,
        bytes,
        last_frame,
        interrupted,
    })
}

fn checkpoint_write_error(e: crate::checkpoint::CheckpointError, frame: u32) -> OutputError {
    match e {
        crate::checkpoint::CheckpointError::Write { path, source } => OutputError::Write {
            frame,
            path,
            source,
        },
        other => OutputError::Write {
            frame,
            path: PathBuf::new(),
            source: std::io::Error::other(other.to_string()),
        },
    }
}
