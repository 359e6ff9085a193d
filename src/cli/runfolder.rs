//! One run per output folder, and what a new run does with what an older one left.
//!
//! Entry point: [`open`], called by `softsub run` after the output folders exist and
//! before anything is simulated. It
//! 1. takes the folder's lock ([`crate::output::lock::OutputLock`]; a second run is
//!    refused, naming the holder);
//! 2. removes writer temporaries (`.*.tmp-<pid>`) whoever left them, in the sim folder
//!    and every format's folder (`pdc/ usd/ ply/ vtk/ surface/`, `<Scene>Geo/`);
//! 3. reads the run state ([`crate::checkpoint`]) and decides:
//!
//! | folder holds | no flag | `--resume` | `--overwrite` |
//! |---|---|---|---|
//! | nothing | new run | new run | new run |
//! | frames + state of the same scene and settings | new run (old frames removed first) | continue after the state's frame (later, partial frames removed) | new run (all frames removed) |
//! | frames + state of another scene or settings | refused | refused | new run (all frames removed) |
//! | frames without state, or a damaged state | refused | refused | new run (all frames removed) |
//!
//! The formats are not settings: the same scene and settings with other formats is a
//! new run (pointing at `softsub export`, which writes formats without simulating),
//! and a resume with other formats is refused (its earlier frames would lack them). A
//! refusal names the settings that differ, or says that the scene file changed.

use crate::backend::solver::Solver;
use crate::checkpoint::{Fingerprint, RunState, state_path};
use crate::output::OutputLayout;
use crate::output::clean::{frame_files, remove_frames, remove_stale_temporaries};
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

/// The fingerprint of a run: the scene file's bytes and `settings`, and the bytes (for
/// [`open`] to tell a changed scene from changed settings).
pub fn fingerprint(scene_path: &Path, settings: &str) -> anyhow::Result<(Fingerprint, Vec<u8>)> {
    let bytes =
        std::fs::read(scene_path).with_context(|| format!("reading {}", scene_path.display()))?;
    Ok((Fingerprint::new(&bytes, settings), bytes))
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
    let fluids: Vec<String> = solver.world().entities[..solver.world().fluid_count]
        .iter()
        .map(|e| e.name.clone())
        .collect();
    let path = state_path(dir);
    let threads = rayon::current_num_threads() as u32;
    let checkpoint = CheckpointSpec {
        path: path.clone(),
        fingerprint: fingerprint.clone(),
        threads,
    };
    let state = RunState::read(&path);
    let clear_all = |why: &str| -> anyhow::Result<()> {
        let n = remove_frames(layout, &fluids, None, true)
            .with_context(|| format!("removing the old frames in {}", dir.display()))?;
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing {}", path.display())),
        }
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
        clear_all("--overwrite")?;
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
                "{} already holds frames ({} files, e.g. {}) without a run state: they are not this run's; use --overwrite to remove them first, or another --out",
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
        return Ok(fresh(lock));
    };
    if state.fingerprint.hash != fingerprint.hash {
        let theirs = &state.fingerprint.settings;
        let same_scene = Fingerprint::new(&scene_bytes, theirs).hash == state.fingerprint.hash;
        let diff = differing(theirs, &fingerprint.settings);
        let export = format!(
            "`softsub export {} --format ...` writes other formats of its frames without simulating again",
            dir.display()
        );
        if same_scene && !diff.is_empty() && diff.iter().all(|(a, _)| is_formats(a)) {
            let (was, now) = &diff[0];
            if existing == Existing::Resume {
                bail!(
                    "{}: its frames 0..={} were written as {was}; resuming as {now} would leave them without the new formats: resume with its --format, or {export}",
                    dir.display(),
                    state.last_frame
                );
            }
            log::info!(
                "{} holds this run's frames written as {was}: simulating again as {now} ({export})",
                dir.display()
            );
        } else {
            let what = if diff.is_empty() {
                "the scene file has changed since its run".to_string()
            } else {
                let items: Vec<String> = diff
                    .iter()
                    .map(|(a, b)| format!("`{a}` in its run, `{b}` in this one"))
                    .collect();
                let scene = if same_scene {
                    ""
                } else {
                    "; the scene file has changed too"
                };
                format!("settings differ: {}{scene}", items.join(", "))
            };
            bail!(
                "{} holds frames of another scene or other settings ({what}); use --overwrite to replace them, or another --out",
                dir.display()
            );
        }
    }
    if existing == Existing::Refuse {
        // The same scene and settings again: a new run replaces the old frames, so a
        // shorter run leaves none of the longer one's later frames behind.
        clear_all("a new run of the same scene")?;
        return Ok(fresh(lock));
    }
    let Some(blob) = state.solver.as_ref() else {
        bail!(
            "{}: the run that wrote these frames could not save its solver state (resume runs on the CPU backend); rerun without --resume",
            path.display()
        );
    };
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
    let n = remove_frames(layout, &fluids, Some(state.last_frame), false)
        .with_context(|| format!("removing partial frames in {}", dir.display()))?;
    if n > 0 {
        log::info!(
            "removed {n} files of frames after {}, the last complete one",
            state.last_frame
        );
    }
    log::info!(
        "resuming after frame {} from {}",
        state.last_frame,
        path.display()
    );
    Ok(RunFolder {
        lock,
        resumed_from: Some(state.last_frame),
        checkpoint,
    })
}
