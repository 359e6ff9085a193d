//! The frame loop: advance a solver frame by frame, record snapshots through the
//! background writer, check health, report throughput.
//!
//! Entry points: [`simulate`], and [`simulate_long`] for runs that can stop on a signal,
//! checkpoint every recorded frame ([`crate::checkpoint`]) and resume. When recording,
//! each object's mesh is written once to `<SceneName>Geo/` before the first frame
//! ([`crate::output::geo::write_object_meshes`]).

use crate::analysis::health::{HealthBounds, check_health};
use crate::backend::error::SimError;
use crate::backend::memory::queue_frames_for;
use crate::backend::solver::{Snapshot, Solver};
use crate::checkpoint::{Fingerprint, StateFields};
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
    /// Particle-substeps per second over the loop (wall time, writing included).
    pub particle_substeps_per_second: f64,
    /// Of `seconds`, the time the loop did not spend waiting for the writer thread
    /// (a full queue, a large frame's turn, the last frames at the end): the solver's
    /// own time, with the writer thread competing for the cores.
    pub solver_seconds: f64,
    /// Particle-substeps per second of `solver_seconds`.
    pub solver_particle_substeps_per_second: f64,
    /// Seconds the writer thread spent making surfaces (the `surface` format), all
    /// frames together (0 without it).
    pub mesher_seconds: f64,
    /// Frames the writer wrote (the meshed frames, with `surface`).
    pub written_frames: u64,
    /// Files written (0 with `--no-record`).
    pub files: u64,
    /// Bytes written.
    pub bytes: u64,
    /// The last frame simulated (and, when recording, written complete).
    pub last_frame: u32,
    /// Whether the stop flag ended the run early.
    pub interrupted: bool,
    /// Whether the run state it wrote holds the solver's state, so that `--resume` can
    /// continue it (a checkpointing run on a backend that can save its state: the CPU).
    pub resumable: bool,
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

/// Runs `f`, adding its wall time to `waited` (the run's time spent waiting for the
/// writer thread), and returns what it returned.
fn timed<R>(waited: &std::cell::Cell<std::time::Duration>, f: impl FnOnce() -> R) -> R {
    let t = Instant::now();
    let r = f();
    waited.set(waited.get() + t.elapsed());
    r
}

/// [`simulate`], stopping early when `long.stop` is set, writing the run state after
/// each recorded frame (`long.checkpoint`), and starting after `long.resume_from`.
///
/// Memory (see [`crate::backend::memory`]): the world's initial copy of the state is
/// released once the solver holds its own ([`Solver::release_initial_state`]); a
/// snapshot is converted into its frame record as it is freed; the writer's queue is
/// bounded in bytes ([`queue_frames_for`]); a frame's solver state is streamed to a
/// pending state file as soon as it is captured and only renamed over the run state
/// once the frame's files are written, so no state is held in memory meanwhile.
pub fn simulate_long(
    solver: &mut dyn Solver,
    config: RunConfig,
    long: LongRun,
    mut progress: impl FnMut(u32),
) -> Result<RunSummary, RunError> {
    // The health bounds come from the initial state: the frame-0 snapshot (recorded
    // too), or, resuming, the world's copy (the solver holds a later state).
    // The world's copy is released before the snapshot is taken, so the two are not
    // held at once.
    let mut initial = None;
    let bounds = if long.resume_from.is_some() {
        let bounds = HealthBounds::of(solver.world());
        solver.release_initial_state();
        bounds
    } else {
        solver.release_initial_state();
        let s = solver.snapshot_now(0)?;
        let bounds = HealthBounds::of_state(solver.world(), &s);
        initial = Some(s);
        bounds
    };
    let world = solver.world();
    let (particles, substeps) = (world.particle_count(), world.substeps);
    let mut geo = (0, 0);
    let mut large_frames = false;
    let writer = match config.layout {
        Some(layout) => {
            let meshes: Vec<(&str, &crate::geometry::mesh::Mesh)> = world
                .bodies
                .iter()
                .map(|b| (b.body.name.as_str(), &*b.mesh))
                .collect();
            geo = write_object_meshes(&layout, &meshes)?;
            let layout = if layout.formats().usd && layout.stage_info().is_none() {
                let mut info = StageInfo::from_scene(&world.scene, &meshes);
                if layout.formats().surface {
                    info.surfaced = world.scene.fluids.iter().map(|f| f.name.clone()).collect();
                }
                layout.with_stage_info(info)
            } else {
                layout
            };
            // Large frames queue fewer (the queue is bounded in bytes too).
            let queue = queue_frames_for(FrameRecord::bytes_for(particles));
            large_frames = queue == 0;
            Some(FrameWriter::start_with_queue(layout, queue)?)
        }
        None => None,
    };
    let recording = writer.is_some();
    // Time spent waiting for the writer thread (not the solver's).
    let waited = std::cell::Cell::new(std::time::Duration::ZERO);
    // With large frames (no queue) the run holds one frame at a time: a snapshot is
    // built or read back only once the frame before it is written.
    let wait_written = || {
        if large_frames && let Some(w) = writer.as_ref() {
            timed(&waited, || w.wait_written());
        }
    };
    let checkpoint = if recording { long.checkpoint } else { None };
    let first = long.resume_from.unwrap_or(0);
    let start = Instant::now();
    // Frames whose records reached the writer: 0..=delivered (recording: every frame).
    let mut delivered: Option<u32> = None;
    // State files written for recorded frames, waiting for their frame's files (a GPU
    // delivers snapshots later than it computes them).
    let mut pending: VecDeque<Pending> = VecDeque::new();
    // Every pending state file written (those in `pending` too), for the clean-up
    // after a failed write.
    let mut written_states: Vec<PathBuf> = Vec::new();
    // Whether the last state captured holds the solver's state.
    let mut resumable = false;
    let deliver = |solver: &mut dyn Solver,
                   delivered: &mut Option<u32>,
                   s: Snapshot|
     -> Result<(), RunError> {
        let world = solver.world();
        check_health(world, &s, &bounds)?;
        let frame = s.frame;
        if let Some(w) = writer.as_ref() {
            let record = FrameRecord::from_snapshot_owned(s, world);
            timed(&waited, || w.submit(record))?;
            *delivered = Some(frame);
        }
        Ok(())
    };
    let deliver_ready = |solver: &mut dyn Solver,
                         delivered: &mut Option<u32>,
                         wait: bool|
     -> Result<(), RunError> {
        // One at a time: each is handed over (and freed) before the next is taken;
        // with large frames, only once the writer has written the one before (a GPU
        // converts a snapshot from its staging buffer when it is taken).
        loop {
            wait_written();
            let Some(s) = solver.take_snapshot(wait)? else {
                return Ok(());
            };
            deliver(solver, delivered, s)?;
        }
    };
    // Writes frame `f`'s solver state to its pending file now (the state is dropped at
    // once), to be published after the frame's files.
    let mut capture = |solver: &mut dyn Solver,
                       pending: &mut VecDeque<Pending>,
                       f: u32|
     -> Result<(), RunError> {
        if let Some(cp) = checkpoint.as_ref() {
            let fields = StateFields {
                fingerprint: cp.fingerprint.clone(),
                last_frame: Some(f),
                threads: cp.threads,
            };
            let tmp = crate::checkpoint::pending_path(&cp.path, Some(f));
            let bytes = crate::checkpoint::write_streamed(&fields, &tmp, &cp.path, |sink| {
                let saved = solver.save_state_to(sink);
                resumable = matches!(saved, Ok(true));
                saved
            })?
            .map_err(|e| checkpoint_write_error(e, f))?;
            written_states.push(tmp.clone());
            pending.push_back((f, tmp, bytes));
        }
        Ok(())
    };
    // Queues the publication of every pending state whose frame has reached the writer.
    let publish = |pending: &mut VecDeque<Pending>,
                   delivered: Option<u32>|
     -> Result<(), RunError> {
        let (Some(w), Some(cp), Some(d)) = (writer.as_ref(), checkpoint.as_ref(), delivered) else {
            return Ok(());
        };
        while pending.front().is_some_and(|(f, _, _)| *f <= d) {
            let Some((f, tmp, bytes)) = pending.pop_front() else {
                break;
            };
            let path = cp.path.clone();
            let task: crate::output::writer::AfterTask = Box::new(move || {
                crate::checkpoint::publish(&tmp, &path)
                    .map(|()| bytes)
                    .map_err(|e| checkpoint_write_error(e, f))
            });
            timed(&waited, || w.submit_after(task))?;
        }
        Ok(())
    };
    let mut result: Result<(), RunError> = Ok(());
    if let Some(s) = initial.take() {
        result = if recording {
            deliver(solver, &mut delivered, s)
                .and_then(|()| capture(solver, &mut pending, 0))
                .and_then(|()| publish(&mut pending, delivered))
        } else {
            Ok(())
        };
    }
    let mut last_frame = first;
    let mut interrupted = false;
    if result.is_ok() {
        for f in first + 1..=config.frames {
            // Checked before each frame, so a stop asked for before the first (while
            // the folder was being cleared) ends the run after the frame in hand too.
            if long.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst)) {
                interrupted = true;
                break;
            }
            let step = (|| -> Result<(), RunError> {
                solver.step_frame(f)?;
                let check = config.check_every > 0 && f % config.check_every == 0;
                if recording || check || f == config.frames {
                    // Large frames: the previous frame is written and freed before
                    // this one's snapshot is built (see `deliver_ready`).
                    wait_written();
                    solver.request_snapshot(f)?;
                }
                // The snapshot is handed over (a CPU's at once) before the state is
                // captured, so the two are not in memory together.
                deliver_ready(solver, &mut delivered, false)?;
                if recording {
                    capture(solver, &mut pending, f)?;
                }
                publish(&mut pending, delivered)
            })();
            if let Err(e) = step {
                result = Err(e);
                break;
            }
            last_frame = f;
            progress(f);
        }
    }
    if result.is_ok() {
        result = deliver_ready(solver, &mut delivered, true)
            .and_then(|()| publish(&mut pending, delivered));
    } else {
        // Keep what was good: frames already read back are written; the rest dropped.
        let _ = solver.take_snapshots(true);
    }
    let stats = timed(&waited, || writer.map(|w| w.finish()));
    // States whose frame never reached the disk are not published: those still
    // waiting, and those whose publication the writer dropped when it failed (a
    // published one is renamed away, so it is no longer there to remove).
    for tmp in &written_states {
        let _ = std::fs::remove_file(tmp);
    }
    let seconds = start.elapsed().as_secs_f64();
    result?;
    let (files, bytes, mesher_seconds, written_frames) = match stats {
        Some(s) => {
            let s = s?;
            (
                s.files + geo.0,
                s.bytes + geo.1,
                s.mesher.as_secs_f64(),
                s.frames,
            )
        }
        None => (0, 0, 0.0, 0),
    };
    let frames = last_frame - first;
    let work = particles as f64 * frames as f64 * substeps as f64;
    let solver_seconds = (seconds - waited.get().as_secs_f64()).max(0.0);
    let rate = |t: f64| if t > 0.0 { work / t } else { 0.0 };
    Ok(RunSummary {
        particles,
        frames,
        substeps_per_frame: substeps,
        seconds,
        particle_substeps_per_second: rate(seconds),
        solver_seconds,
        solver_particle_substeps_per_second: rate(solver_seconds),
        mesher_seconds,
        written_frames,
        files,
        bytes,
        last_frame,
        interrupted,
        resumable,
    })
}

/// A recorded frame's state file, written and waiting for the frame's files: the frame,
/// the pending file, its bytes.
type Pending = (u32, PathBuf, u64);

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
