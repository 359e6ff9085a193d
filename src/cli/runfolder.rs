//! One run per output folder, and what a new run does with what an older one left.
//!
//! Entry point: [`open`], called by `softsub run` after the output folders exist and
//! before anything is simulated (and after the SIGINT/SIGTERM handlers are installed,
//! so a signal never cuts its clearing short). It
//! 1. takes the folder's lock ([`crate::output::lock::OutputLock`]; a second run is
//!    refused, naming the holder);
//! 2. removes writer temporaries (`.*.tmp-<pid>`) whoever left them, in the sim folder
//!    and every format's folder (`pdc/ usd/ ply/ vtk/ surface/`, `<Scene>Geo/`);
//! 3. reads the run state ([`crate::checkpoint`]; only a regular file of bounded size,
//!    never through a link) and decides:
//!
//! | folder holds | no flag | `--resume` | `--overwrite` |
//! |---|---|---|---|
//! | nothing | new run | new run | new run |
//! | frames + state of the same scene and settings | new run (old frames removed first) | continue after the state's frame (later, partial frames removed) | new run (all frames removed) |
//! | a state of the same scene and settings with no complete frame (a run stopped before its frame 0 was complete) | new run | new run from frame 0 | new run |
//! | frames + state of another scene or settings | refused | refused | new run (all frames removed) |
//! | frames without state, or a damaged state | refused | refused | new run (all frames removed) |
//!
//! Before a resume continues, every file of every format of the frames the state calls
//! complete must be there, regular and not empty ([`incomplete_frames`]); the state
//! holds the solver at its last frame only, so a hole before it cannot be filled: the
//! resume is refused, naming the frames, and a rerun without `--resume` simulates them
//! again. A state that holds no solver state (a GPU run's, before the GPU backend saved
//! one) cannot be continued either. A solver state continues only on the backend, and
//! for the GPU the device, that wrote it: another backend is another setting (refused,
//! naming both and who wrote the state), another device is refused by the GPU solver's
//! restore, naming both devices.
//!
//! A new run replaces the old state by its own, with no complete frame, *before* it
//! removes a frame (`begin`), so no stop, `kill -9` included, leaves a state that
//! claims frames that are gone; a stop then leaves a state that names this run, so
//! `--resume` starts it again at frame 0.
//!
//! The fingerprint covers the scene text, the settings and every input file the scene
//! names (its OBJ meshes), each by a hash of its bytes: a file edited since the run is
//! named in the refusal.
//!
//! The formats are not settings: the same scene and settings with other formats is a
//! new run (pointing at `softsub export`, which writes formats without simulating),
//! and a resume with other formats is refused (its earlier frames would lack them). A
//! refusal names the settings that differ, or says that the scene file changed.

use crate::backend::solver::Solver;
use crate::backend::state_bytes::writer_of;
use crate::checkpoint::{Fingerprint, RunState, max_state_bytes, state_path};
use crate::output::OutputLayout;
use crate::output::clean::{
    frame_files, incomplete_frames, remove_frames, remove_stale_temporaries,
};
use crate::output::lock::OutputLock;
use crate::run::{CheckpointSpec, LongRun};
use anyhow::{Context, bail};
use std::path::Path;

/// What the user asked for about earlier frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// Neither `--resume` nor `--overwrite`.
    Refuse,
    Resume,
    Overwrite,
}

/// The held folder: keep it alive for the whole run.
#[derive(Debug)]
pub struct RunFolder {
    pub lock: OutputLock,
    /// The frame the solver was restored to (`None`: a new run from frame 0).
    pub resumed_from: Option<u32>,
    pub checkpoint: CheckpointSpec,
}

impl RunFolder {
    /// The [`LongRun`] for [`crate::run::simulate_long`].
    pub fn long_run(&self, stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>) -> LongRun {
        LongRun {
            stop,
            resume_from: self.resumed_from,
            checkpoint: Some(self.checkpoint.clone()),
        }
    }
}

/// The fingerprint of a run: the scene file's bytes, `settings` and, for each input file
/// the scene names ([`crate::scene::parse::referenced_files`]), an item `input <name>
/// <hash of its bytes>` added to the settings; and the scene's bytes (for [`open`] to
/// tell a changed scene from changed settings).
pub fn fingerprint(scene_path: &Path, settings: &str) -> anyhow::Result<(Fingerprint, Vec<u8>)> {
    let bytes =
        std::fs::read(scene_path).with_context(|| format!("reading {}", scene_path.display()))?;
    let text = String::from_utf8_lossy(&bytes);
    let mut settings = settings.to_string();
    for (name, path) in crate::scene::parse::referenced_files(&text, scene_path).unwrap_or_default()
    {
        let input = std::fs::read(&path).with_context(|| {
            format!(
                "reading {} (named by {})",
                path.display(),
                scene_path.display()
            )
        })?;
        settings.push_str(&format!(
            "; {INPUT}{name} {:016x}",
            crate::checkpoint::checksum(&input)
        ));
    }
    Ok((Fingerprint::new(&bytes, &settings), bytes))
}

/// How a settings item naming an input file starts.
const INPUT: &str = "input ";

/// The input file a settings item names (`input post.obj 0123…` → `post.obj`).
fn input_name(item: &str) -> Option<&str> {
    item.strip_prefix(INPUT)
        .and_then(|rest| rest.rsplit_once(' '))
        .map(|(name, _)| name)
}

/// The `; `-separated items of two settings texts that differ, as `its run` / `this
/// run` pairs (an item only one side has is paired with "—").
fn differing(theirs: &str, ours: &str) -> Vec<(String, String)> {
    let a: Vec<&str> = theirs.split("; ").collect();
    let b: Vec<&str> = ours.split("; ").collect();
    (0..a.len().max(b.len()))
        .filter_map(|k| {
            let (x, y) = (a.get(k).copied(), b.get(k).copied());
            (x != y).then(|| (x.unwrap_or("—").to_string(), y.unwrap_or("—").to_string()))
        })
        .collect()
}

/// Whether an item of the settings text is the formats (not a setting of the
/// simulation: the frames are the same whatever is written of them).
fn is_formats(item: &str) -> bool {
    item.starts_with("formats ")
}

/// Writes the state of a run that has begun, `fingerprint`'s with no complete frame,
/// over whatever state `path` holds: before any frame is removed or written, so that
/// the state never claims frames that are gone, and names this run.
fn begin(path: &Path, fingerprint: &Fingerprint, threads: u32) -> anyhow::Result<()> {
    RunState {
        fingerprint: fingerprint.clone(),
        last_frame: None,
        threads,
        solver: None,
    }
    .write(path)
    .map(drop)
    .with_context(|| format!("writing {} before the run", path.display()))
}

/// Frames listed for a message: the first few, then how many more.
fn list_frames(frames: &[crate::output::clean::IncompleteFrame]) -> String {
    const SHOWN: usize = 5;
    let mut parts: Vec<String> = frames
        .iter()
        .take(SHOWN)
        .map(|f| format!("frame {} ({} {})", f.frame, f.path.display(), f.why))
        .collect();
    if frames.len() > SHOWN {
        parts.push(format!("{} more", frames.len() - SHOWN));
    }
    parts.join(", ")
}

/// A folder whose run state's fingerprint is not this run's: refused, saying what
/// differs (the scene file, settings, the input files it names), unless only the output
/// formats differ (then simulated again, or refused for `--resume`, pointing to
/// `softsub export`).
fn refuse_another_run(
    dir: &Path,
    state: &RunState,
    fingerprint: &Fingerprint,
    scene_bytes: &[u8],
    existing: Existing,
) -> anyhow::Result<()> {
    let theirs = &state.fingerprint.settings;
    let same_scene = Fingerprint::new(scene_bytes, theirs).hash == state.fingerprint.hash;
    let diff = differing(theirs, &fingerprint.settings);
    let export = format!(
        "`softsub export {} --format ...` writes other formats of its frames without simulating again",
        dir.display()
    );
    if same_scene && !diff.is_empty() && diff.iter().all(|(a, _)| is_formats(a)) {
        let (was, now) = &diff[0];
        match (existing, state.last_frame) {
            (Existing::Resume, Some(last)) => bail!(
                "{}: its frames 0..={last} were written as {was}; resuming as {now} would leave them without the new formats: resume with its --format, or {export}",
                dir.display()
            ),
            (_, Some(_)) => log::info!(
                "{} holds this run's frames written as {was}: simulating again as {now} ({export})",
                dir.display()
            ),
            (_, None) => {}
        }
    } else {
        let inputs: Vec<&str> = diff
            .iter()
            .filter_map(|(a, b)| input_name(a).or_else(|| input_name(b)))
            .collect();
        let settings: Vec<String> = diff
            .iter()
            .filter(|(a, b)| input_name(a).is_none() && input_name(b).is_none())
            .map(|(a, b)| format!("`{a}` in its run, `{b}` in this one"))
            .collect();
        let mut what = Vec::new();
        if !same_scene {
            what.push("the scene file has changed since its run".to_string());
        }
        if !settings.is_empty() {
            what.push(format!("settings differ: {}", settings.join(", ")));
        }
        if !inputs.is_empty() {
            let list: Vec<String> = inputs.iter().map(|n| format!("`{n}`")).collect();
            what.push(format!(
                "the input file{} {} the scene names {} changed since its run",
                if inputs.len() > 1 { "s" } else { "" },
                list.join(", "),
                if inputs.len() > 1 { "have" } else { "has" }
            ));
        }
        if what.is_empty() {
            what.push("the scene file has changed since its run".to_string());
        }
        let backend = diff
            .iter()
            .find(|(a, b)| a.ends_with(" backend") && b.ends_with(" backend"));
        if let (Existing::Resume, Some((theirs, _))) = (existing, backend) {
            let writer = state
                .solver
                .as_deref()
                .map_or_else(|| "no solver state".into(), writer_of);
            let name = theirs.trim_end_matches(" backend");
            what.push(format!(
                "its run state was written by {writer}, and a saved solver state continues only on the backend that wrote it: resume with --backend {name}"
            ));
        }
        bail!(
            "{} holds frames of another scene or other settings ({}); use --overwrite to replace them, or another --out",
            dir.display(),
            what.join("; ")
        );
    }
    Ok(())
}

/// `--resume` after frame `last` of the run state `state` (read from `path`): refused
/// when its backend saved no solver state or a frame up to `last` is incomplete; else
/// `solver` restored and the later frames' files removed.
fn resume_at(
    layout: &OutputLayout,
    path: &Path,
    state: &RunState,
    last: u32,
    fluids: &[String],
    threads: u32,
    solver: &mut dyn Solver,
) -> anyhow::Result<()> {
    let dir = layout.sim_dir();
    let Some(blob) = state.solver.as_ref() else {
        bail!(
            "{}: frames 0..={last} were written by a run that saved no solver state (the GPU backend before it saved one), so they cannot be continued; rerun without --resume to simulate them again (it replaces them)",
            path.display()
        );
    };
    let holes = incomplete_frames(layout, fluids, last)
        .with_context(|| format!("checking the frames in {}", dir.display()))?;
    if !holes.is_empty() {
        bail!(
            "{}: its run state says frames 0..={last} are complete, but {} of them {} not: {}; the state holds the solver at frame {last} only, so --resume cannot write them again: rerun without --resume to simulate every frame again (it replaces these frames)",
            dir.display(),
            holes.len(),
            if holes.len() == 1 { "is" } else { "are" },
            list_frames(&holes)
        );
    }
    if state.threads != threads {
        log::warn!(
            "resuming with {threads} CPU threads; the run used {}: frames stay valid but are not byte-identical to an uninterrupted run (set RAYON_NUM_THREADS={})",
            state.threads,
            state.threads
        );
    }
    solver
        .restore_state(blob)
        .with_context(|| format!("resuming from {}", path.display()))?;
    let n = remove_frames(layout, fluids, Some(last), false)
        .with_context(|| format!("removing partial frames in {}", dir.display()))?;
    if n > 0 {
        log::info!("removed {n} files of frames after {last}, the last complete one");
    }
    Ok(())
}

/// Takes the folder, cleans it and, for `--resume`, restores `solver` (module docs).
pub fn open(
    layout: &OutputLayout,
    (fingerprint, scene_bytes): (Fingerprint, Vec<u8>),
    existing: Existing,
    solver: &mut dyn Solver,
) -> anyhow::Result<RunFolder> {
    let dir = layout.sim_dir();
    let lock = OutputLock::acquire(dir)?;
    let removed = remove_stale_temporaries(&layout.every_folder())
        .with_context(|| format!("removing stale temporary files in {}", dir.display()))?;
    if removed > 0 {
        log::info!(
            "removed {removed} temporary files an earlier run left in {}",
            dir.display()
        );
    }
    let world = solver.world();
    let fluids: Vec<String> = world.entities[..world.fluid_count]
        .iter()
        .map(|e| e.name.clone())
        .collect();
    let max_bytes = max_state_bytes(world.particle_count(), world.bodies.len());
    let path = state_path(dir);
    let threads = rayon::current_num_threads() as u32;
    let checkpoint = CheckpointSpec {
        path: path.clone(),
        fingerprint: fingerprint.clone(),
        threads,
    };
    let state = RunState::read(&path, max_bytes);
    // A new run: this run's state first (it replaces the old one), then the frames go.
    let start_new = |why: &str| -> anyhow::Result<()> {
        begin(&path, &fingerprint, threads)?;
        let n = remove_frames(layout, &fluids, None, true)
            .with_context(|| format!("removing the old frames in {}", dir.display()))?;
        if n > 0 {
            log::info!("{why}: removed {n} frame files from {}", dir.display());
        }
        Ok(())
    };
    let fresh = |lock| RunFolder {
        lock,
        resumed_from: None,
        checkpoint: checkpoint.clone(),
    };
    if existing == Existing::Overwrite {
        start_new("--overwrite")?;
        return Ok(fresh(lock));
    }
    let state = match state {
        Ok(s) => s,
        Err(e) => {
            return Err(anyhow::Error::new(e).context(format!(
                "{} holds a run state that cannot be used; --overwrite replaces the folder's frames",
                dir.display()
            )));
        }
    };
    let Some(state) = state else {
        let files = frame_files(layout).with_context(|| format!("listing {}", dir.display()))?;
        if let Some(f) = files.first() {
            bail!(
                "{} already holds frames ({} files, e.g. {}) without a run state, so nothing shows which run wrote them; use --overwrite to remove them first, or another --out",
                dir.display(),
                files.len(),
                f.path.display()
            );
        }
        if existing == Existing::Resume {
            log::info!(
                "--resume: nothing to resume in {}, starting at frame 0",
                dir.display()
            );
        }
        start_new("a new run")?;
        return Ok(fresh(lock));
    };
    let nothing_written = state.last_frame.is_none()
        && frame_files(layout)
            .with_context(|| format!("listing {}", dir.display()))?
            .is_empty();
    if nothing_written {
        // A run that stopped before it wrote a frame: nothing of it to keep or refuse.
        start_new("a new run")?;
        return Ok(fresh(lock));
    }
    if state.fingerprint.hash != fingerprint.hash {
        refuse_another_run(dir, &state, &fingerprint, &scene_bytes, existing)?;
    }
    if existing == Existing::Refuse {
        // The same scene and settings again: a new run replaces the old frames, so a
        // shorter run leaves none of the longer one's later frames behind.
        start_new("a new run of the same scene")?;
        return Ok(fresh(lock));
    }
    let Some(last) = state.last_frame else {
        // This run began and stopped before its frame 0 was complete: whatever frames
        // the folder holds are partial ones of it, or older ones it was removing.
        log::info!(
            "--resume: no frame of the run in {} was complete, starting at frame 0",
            dir.display()
        );
        start_new("--resume from frame 0")?;
        return Ok(fresh(lock));
    };
    resume_at(layout, &path, &state, last, &fluids, threads, solver)?;
    log::info!("resuming after frame {last} from {}", path.display());
    Ok(RunFolder {
        lock,
        resumed_from: Some(last),
        checkpoint,
    })
}
