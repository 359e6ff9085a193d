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
use crate::output::writer::WriteStats;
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
    /// Particles at the start (frame 0's, objects' included).
    pub particles: usize,
    /// The most particles of a frame this run delivered (a pouring run's count
    /// changes, issue 26); `particles` when none was delivered.
    pub peak_particles: usize,
    /// The particles of the last frame delivered; `particles` when none was.
    pub final_particles: usize,
    pub frames: u32,
    pub substeps_per_frame: u32,
    /// Wall time of the whole loop (seconds), writing included.
    pub seconds: f64,
    /// Particle-substeps per second over the loop (wall time, writing included). A
    /// pouring run's particles are counted by frame: the frames up to a delivered
    /// frame at its count.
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
fn timed<R>(waited: &mut std::time::Duration, f: impl FnOnce() -> R) -> R {
    let t = Instant::now();
    let r = f();
    *waited += t.elapsed();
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
    let (bounds, initial) = initial_bounds(solver, long.resume_from.is_some())?;
    let world = solver.world();
    let (particles, substeps) = (world.particle_count(), world.substeps);
    let RunConfig {
        frames,
        layout,
        check_every,
    } = config;
    let (writer, geo, large_frames) = match layout {
        Some(layout) => {
            let (writer, geo, large) = start_writer(world, layout)?;
            (Some(writer), geo, large)
        }
        None => (None, (0, 0), false),
    };
    let first = long.resume_from.unwrap_or(0);
    let mut run = FrameLoop::new(
        bounds,
        writer,
        large_frames,
        long.checkpoint,
        (first, particles),
    );
    let start = Instant::now();
    let mut result = match initial {
        Some(s) if run.recording() => run.record_initial(solver, s),
        _ => Ok(()),
    };
    let mut last_frame = first;
    let mut interrupted = false;
    if result.is_ok() {
        for f in first + 1..=frames {
            // Checked before each frame, so a stop asked for before the first (while
            // the folder was being cleared) ends the run after the frame in hand too.
            if long.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst)) {
                interrupted = true;
                break;
            }
            if let Err(e) = run.frame(solver, f, frames, check_every) {
                result = Err(e);
                break;
            }
            last_frame = f;
            progress(f);
        }
    }
    let (result, stats) = run.finish(solver, result);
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
    let simulated = last_frame - first;
    // Frames after the last delivered one at its count.
    let (counted, n) = run.counted;
    let frame_particles =
        run.frame_particles + last_frame.saturating_sub(counted) as f64 * n as f64;
    let work = frame_particles * substeps as f64;
    let solver_seconds = (seconds - run.waited.as_secs_f64()).max(0.0);
    let rate = |t: f64| if t > 0.0 { work / t } else { 0.0 };
    Ok(RunSummary {
        particles,
        peak_particles: run.counts.map_or(particles, |c| c.0),
        final_particles: run.counts.map_or(particles, |c| c.1),
        frames: simulated,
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
        resumable: run.resumable,
    })
}

/// The health bounds, from the initial state: the frame-0 snapshot (returned, to be
/// recorded too), or, resuming, the world's copy (the solver holds a later state). The
/// world's copy is released before the snapshot is taken, so the two are not held at
/// once.
fn initial_bounds(
    solver: &mut dyn Solver,
    resuming: bool,
) -> Result<(HealthBounds, Option<Snapshot>), RunError> {
    if resuming {
        let bounds = HealthBounds::of(solver.world());
        solver.release_initial_state();
        Ok((bounds, None))
    } else {
        solver.release_initial_state();
        let s = solver.snapshot_now(0)?;
        let bounds = HealthBounds::of_state(solver.world(), &s);
        Ok((bounds, Some(s)))
    }
}

/// Writes the objects' meshes and starts the writer thread on `layout` (with the USD
/// stage's description when it writes USD). Returns the writer, the meshes' files and
/// bytes, and whether frames are large (no queue: one frame held at a time).
fn start_writer(
    world: &crate::world::World,
    layout: OutputLayout,
) -> Result<(FrameWriter, (u64, u64), bool), RunError> {
    let meshes: Vec<(&str, &crate::geometry::mesh::Mesh)> = world
        .bodies
        .iter()
        .map(|b| (b.body.name.as_str(), &*b.mesh))
        .collect();
    let geo = write_object_meshes(&layout, &meshes)?;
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
    let queue = queue_frames_for(FrameRecord::bytes_for(world.particle_count()));
    let writer = FrameWriter::start_with_queue(layout, queue)?;
    Ok((writer, geo, queue == 0))
}

/// The frame loop's shared state: the writer, the frames delivered to it, the state
/// files waiting for their frame's files, and the time spent waiting for the writer.
struct FrameLoop {
    bounds: HealthBounds,
    writer: Option<FrameWriter>,
    /// With large frames (no queue) the run holds one frame at a time: a snapshot is
    /// built or read back only once the frame before it is written.
    large_frames: bool,
    /// The checkpoint, when recording.
    checkpoint: Option<CheckpointSpec>,
    /// Time spent waiting for the writer thread (not the solver's).
    waited: std::time::Duration,
    /// Frames whose records reached the writer: 0..=delivered (recording: every frame).
    delivered: Option<u32>,
    /// State files written for recorded frames, waiting for their frame's files (a GPU
    /// delivers snapshots later than it computes them).
    pending: VecDeque<Pending>,
    /// Every pending state file written (those in `pending` too), for the clean-up
    /// after a failed write.
    written_states: Vec<PathBuf>,
    /// Whether the last state captured holds the solver's state.
    resumable: bool,
    /// The most particles of a snapshot delivered, and the last one's.
    counts: Option<(usize, usize)>,
    /// Frames × particles up to `counted`'s frame, each frame since the one before
    /// counted at the later one's count (the rate's work; a pouring run's changes).
    frame_particles: f64,
    /// The last frame counted into `frame_particles`, and its particles.
    counted: (u32, usize),
}

impl FrameLoop {
    fn new(
        bounds: HealthBounds,
        writer: Option<FrameWriter>,
        large_frames: bool,
        checkpoint: Option<CheckpointSpec>,
        start: (u32, usize),
    ) -> FrameLoop {
        let checkpoint = if writer.is_some() { checkpoint } else { None };
        FrameLoop {
            bounds,
            writer,
            large_frames,
            checkpoint,
            waited: std::time::Duration::ZERO,
            delivered: None,
            pending: VecDeque::new(),
            written_states: Vec::new(),
            resumable: false,
            counts: None,
            frame_particles: 0.0,
            counted: start,
        }
    }

    fn recording(&self) -> bool {
        self.writer.is_some()
    }

    /// Frame 0's snapshot `s` delivered, its state captured and published.
    fn record_initial(&mut self, solver: &mut dyn Solver, s: Snapshot) -> Result<(), RunError> {
        self.deliver(solver, s)?;
        self.capture(solver, 0)?;
        self.publish()
    }

    /// Simulates frame `f` (of `frames`), then delivers the snapshots ready (a
    /// snapshot is taken when recording, every `check_every` frames and at the last) and
    /// captures and publishes its state.
    fn frame(
        &mut self,
        solver: &mut dyn Solver,
        f: u32,
        frames: u32,
        check_every: u32,
    ) -> Result<(), RunError> {
        solver.step_frame(f)?;
        let check = check_every > 0 && f.is_multiple_of(check_every);
        if self.recording() || check || f == frames {
            // Large frames: the previous frame is written and freed before this
            // one's snapshot is built (see `deliver_ready`).
            self.wait_written();
            solver.request_snapshot(f)?;
        }
        // The snapshot is handed over (a CPU's at once) before the state is captured,
        // so the two are not in memory together.
        self.deliver_ready(solver, false)?;
        if self.recording() {
            self.capture(solver, f)?;
        }
        self.publish()
    }

    /// With large frames, waits until the writer has written every frame handed to it.
    fn wait_written(&mut self) {
        if self.large_frames
            && let Some(w) = self.writer.as_ref()
        {
            timed(&mut self.waited, || w.wait_written());
        }
    }

    /// Checks snapshot `s`'s health and hands its record to the writer.
    fn deliver(&mut self, solver: &mut dyn Solver, s: Snapshot) -> Result<(), RunError> {
        let world = solver.world();
        check_health(world, &s, &self.bounds)?;
        let frame = s.frame;
        let n = s.positions.len();
        self.counts = Some(self.counts.map_or((n, n), |(peak, _)| (peak.max(n), n)));
        if frame > self.counted.0 {
            self.frame_particles += (frame - self.counted.0) as f64 * n as f64;
            self.counted = (frame, n);
        }
        if let Some(w) = self.writer.as_ref() {
            let record = FrameRecord::from_snapshot_owned(s, world);
            timed(&mut self.waited, || w.submit(record))?;
            self.delivered = Some(frame);
        }
        Ok(())
    }

    /// Delivers every snapshot the solver has ready (`wait`: every one requested).
    fn deliver_ready(&mut self, solver: &mut dyn Solver, wait: bool) -> Result<(), RunError> {
        // One at a time: each is handed over (and freed) before the next is taken;
        // with large frames, only once the writer has written the one before (a GPU
        // converts a snapshot from its staging buffer when it is taken).
        loop {
            self.wait_written();
            let Some(s) = solver.take_snapshot(wait)? else {
                return Ok(());
            };
            self.deliver(solver, s)?;
        }
    }

    /// Writes frame `f`'s solver state to its pending file now (the state is dropped
    /// at once), to be published after the frame's files.
    fn capture(&mut self, solver: &mut dyn Solver, f: u32) -> Result<(), RunError> {
        if let Some(cp) = self.checkpoint.as_ref() {
            let fields = StateFields {
                fingerprint: cp.fingerprint.clone(),
                last_frame: Some(f),
                threads: cp.threads,
            };
            let tmp = crate::checkpoint::pending_path(&cp.path, Some(f));
            let resumable = &mut self.resumable;
            let bytes = crate::checkpoint::write_streamed(&fields, &tmp, &cp.path, |sink| {
                let saved = solver.save_state_to(sink);
                *resumable = matches!(saved, Ok(true));
                saved
            })?
            .map_err(|e| checkpoint_write_error(e, f))?;
            self.written_states.push(tmp.clone());
            self.pending.push_back((f, tmp, bytes));
        }
        Ok(())
    }

    /// Queues the publication of every pending state whose frame has reached the
    /// writer.
    fn publish(&mut self) -> Result<(), RunError> {
        let (Some(w), Some(cp), Some(d)) = (
            self.writer.as_ref(),
            self.checkpoint.as_ref(),
            self.delivered,
        ) else {
            return Ok(());
        };
        while self.pending.front().is_some_and(|(f, _, _)| *f <= d) {
            let Some((f, tmp, bytes)) = self.pending.pop_front() else {
                break;
            };
            let path = cp.path.clone();
            let task: crate::output::writer::AfterTask = Box::new(move || {
                crate::checkpoint::publish(&tmp, &path)
                    .map(|()| bytes)
                    .map_err(|e| checkpoint_write_error(e, f))
            });
            timed(&mut self.waited, || w.submit_after(task))?;
        }
        Ok(())
    }

    /// Ends the loop after `result`: on success the last snapshots delivered and their
    /// states published, on a failure the frames already read back kept (written) and
    /// the rest dropped; then the writer finished (its statistics returned) and every
    /// state file whose frame never reached the disk removed.
    fn finish(
        &mut self,
        solver: &mut dyn Solver,
        result: Result<(), RunError>,
    ) -> (
        Result<(), RunError>,
        Option<Result<WriteStats, OutputError>>,
    ) {
        let result = if result.is_ok() {
            self.deliver_ready(solver, true)
                .and_then(|()| self.publish())
        } else {
            let _ = solver.take_snapshots(true);
            result
        };
        let writer = self.writer.take();
        let stats = timed(&mut self.waited, || writer.map(|w| w.finish()));
        // States whose frame never reached the disk are not published: those still
        // waiting, and those whose publication the writer dropped when it failed (a
        // published one is renamed away, so it is no longer there to remove).
        for tmp in &self.written_states {
            let _ = std::fs::remove_file(tmp);
        }
        (result, stats)
    }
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
