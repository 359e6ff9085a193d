//! The manifest of a wedge: [`write_wedge`] writes the variant scenes and
//! `manifest.json` (and, with Slurm, calls [`super::slurm::write_scripts`]); [`WedgeJobs`]
//! says what the jobs run (each step after the simulations a [`FrameStep`]).
//!
//! `--out` must be new, empty, or a folder this same wedge wrote (its `manifest.json`
//! has the same scene, sets, frames and jobs: then the scenes, manifest and scripts are
//! written again and the runs resume); any other folder is refused before anything is written, so two
//! wedges never mix in one folder.
use super::slurm::{self, write_file};
use super::steps::{FrameStep, Job, MAX_TASKS};
use super::wedge::{Wedge, WedgeError};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The manifest entries two wedges share when they are the same wedge.
const SAME_WEDGE: [&str; 4] = ["scene", "sets", "frames", "jobs"];

/// The largest `manifest.json` read back when `--out` already holds one.
const MAX_MANIFEST_BYTES: u64 = 256 << 20;

/// How to write the jobs.
#[derive(Debug, Clone)]
pub struct WedgeJobs {
    /// The `softsub` executable the jobs run (absolute).
    pub exe: PathBuf,
    /// Extra `softsub run` arguments for every simulation (`--backend cpu`, ...).
    pub run_args: Vec<String>,
    /// Frames each variant runs (for splitting the frame steps).
    pub frames: u32,
    /// Frame-parallel steps to run after the simulations.
    pub steps: Vec<FrameStep>,
    /// Frames per task of a frame step.
    pub frames_per_task: u32,
    /// Write Slurm scripts.
    pub slurm: Option<slurm::SlurmOptions>,
}

/// What [`write_wedge`] wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub jobs: Vec<Job>,
    pub manifest: PathBuf,
    /// `submit.sh`, with Slurm.
    pub submit: Option<PathBuf>,
    /// `--out` held this same wedge already (written again; the runs resume).
    pub again: bool,
}

/// How many ranges of `per` frames cover frames `0..=frames` (checked: at most 2^32).
pub fn frame_chunk_count(frames: u32, per: u32) -> u64 {
    u64::from(frames) / u64::from(per.max(1)) + 1
}

/// Splits frames `0..=frames` into tasks of `per` frames: `(first, last)` inclusive.
/// Allocates [`frame_chunk_count`] entries: check that first.
pub fn frame_chunks(frames: u32, per: u32) -> Vec<(u32, u32)> {
    let per = per.max(1);
    let mut out = Vec::new();
    let mut a = 0u32;
    loop {
        let b = a.saturating_add(per - 1).min(frames);
        out.push((a, b));
        if b >= frames {
            break;
        }
        a = b + 1;
    }
    out
}

/// The tasks of each step, checked against [`MAX_TASKS`] before anything is allocated.
fn check_task_counts(variants: usize, jobs: &WedgeJobs) -> Result<(), WedgeError> {
    let ranges = frame_chunk_count(jobs.frames, jobs.frames_per_task);
    for step in &jobs.steps {
        let per = if step.by_range() { ranges } else { 1 };
        let tasks = (variants as u64).checked_mul(per);
        if tasks.is_none_or(|t| t > MAX_TASKS) {
            return Err(WedgeError::TooManyTasks {
                step: step.name(),
                variants,
                ranges: per,
                frames: jobs.frames,
                per_task: jobs.frames_per_task,
            });
        }
    }
    Ok(())
}

/// The folder's entries, or `None` when it does not exist.
fn entries(dir: &Path) -> Result<Option<usize>, WedgeError> {
    match std::fs::read_dir(dir) {
        Ok(rd) => Ok(Some(rd.count())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(slurm::io(dir)(e)),
    }
}

/// Refuses `out` (not empty) unless its `manifest.json` is `manifest`: the same wedge.
fn check_reused(out: &Path, manifest: &serde_json::Value) -> Result<(), WedgeError> {
    let path = out.join("manifest.json");
    let refuse = |why: String| WedgeError::OutInUse {
        out: out.to_path_buf(),
        why,
    };
    let meta = match std::fs::symlink_metadata(&path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(refuse(
                "it is not empty and holds no manifest.json (not a wedge's folder)".into(),
            ));
        }
        Err(e) => return Err(slurm::io(&path)(e)),
    };
    if !meta.is_file() || meta.len() > MAX_MANIFEST_BYTES {
        return Err(refuse(format!(
            "its manifest.json is not a regular file of at most {MAX_MANIFEST_BYTES} bytes"
        )));
    }
    let bytes = std::fs::read(&path).map_err(slurm::io(&path))?;
    let old: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| refuse(format!("its manifest.json does not read as JSON ({e})")))?;
    // The variants and their runs make a wedge; the steps and scripts are written again.
    let differ: Vec<&str> = SAME_WEDGE
        .iter()
        .copied()
        .filter(|k| old.get(k) != manifest.get(k))
        .collect();
    if differ.is_empty() {
        return Ok(());
    }
    Err(refuse(format!(
        "it holds another wedge (its manifest.json differs in {}); give a new or empty --out",
        differ.join(", ")
    )))
}

/// Writes every variant scene, `manifest.json` and (with Slurm) the scripts into
/// `out` (module docs). `out` is made absolute first, so the commands work from any
/// folder. A non-empty `out` that another wedge wrote (or anything else) is refused
/// before anything is written ([`WedgeError::OutInUse`]), as is a step of more than
/// [`MAX_TASKS`] tasks ([`WedgeError::TooManyTasks`]).
pub fn write_wedge(wedge: &Wedge, out: &Path, jobs: &WedgeJobs) -> Result<Written, WedgeError> {
    check_task_counts(wedge.variants.len(), jobs)?;
    if let Some(opts) = &jobs.slurm {
        slurm::check_options(out, opts)?;
    }
    let existing = entries(out)?;
    if existing.is_none() {
        std::fs::create_dir_all(out).map_err(slurm::io(out))?;
    }
    let out = std::fs::canonicalize(out).map_err(slurm::io(out))?;
    let scenes = out.join("scenes");
    let runs = out.join("runs");
    let renders = out.join("renders");
    let exe = jobs.exe.to_string_lossy().into_owned();
    let mut list = Vec::new();
    for v in &wedge.variants {
        let name = wedge.variant_name(v.index);
        let scene = scenes.join(format!("{name}.scene"));
        let run_dir = runs.join(&name);
        let mut command = vec![
            exe.clone(),
            "run".into(),
            scene.to_string_lossy().into_owned(),
            "--out".into(),
            run_dir.to_string_lossy().into_owned(),
            "--frames".into(),
            jobs.frames.to_string(),
            "--resume".into(),
        ];
        command.extend(jobs.run_args.iter().cloned());
        list.push(Job {
            index: v.index,
            render: renders.join(&name),
            name,
            values: v.values.clone(),
            scene,
            out: run_dir,
            command,
        });
    }
    let chunks = frame_chunks(jobs.frames, jobs.frames_per_task);
    let steps: Vec<serde_json::Value> = jobs
        .steps
        .iter()
        .map(|s| {
            let ranges: Vec<Option<(u32, u32)>> = if s.by_range() {
                chunks.iter().copied().map(Some).collect()
            } else {
                vec![None]
            };
            let exe = exe.as_str();
            let ranges = &ranges;
            let tasks: Vec<serde_json::Value> = list
                .iter()
                .flat_map(|j| {
                    ranges.iter().map(move |r| {
                        json!({
                            "job": j.index,
                            "frames": r.map(|(a, b)| format!("{a}..{b}")),
                            "command": s.command(exe, j, *r),
                        })
                    })
                })
                .collect();
            json!({ "name": s.name(), "tasks": tasks })
        })
        .collect();
    let manifest = json!({
        "created_by": format!("softsub {} wedge", env!("CARGO_PKG_VERSION")),
        "scene": std::fs::canonicalize(&wedge.scene).unwrap_or_else(|_| wedge.scene.clone()),
        "sets": wedge.sets.iter().map(|s| json!({"path": s.path, "values": s.values})).collect::<Vec<_>>(),
        "frames": jobs.frames,
        "jobs": list.iter().map(|j| json!({
            "index": j.index,
            "name": j.name,
            "values": j.values.iter().map(|(p, v)| json!({"path": p, "value": v})).collect::<Vec<_>>(),
            "scene": j.scene,
            "out": j.out,
            "command": j.command,
        })).collect::<Vec<_>>(),
        "frame_steps": steps,
    });
    let again = existing.is_some_and(|n| n > 0);
    if again {
        check_reused(&out, &manifest)?;
    }
    let manifest_path = out.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| WedgeError::Io {
        path: manifest_path.clone(),
        source: std::io::Error::other(e),
    })?;
    // The manifest first: a wedge stopped while writing is this wedge's folder still,
    // and the same command finishes it.
    write_file(&manifest_path, text.as_bytes())?;
    for d in [&scenes, &runs] {
        std::fs::create_dir_all(d).map_err(slurm::io(d))?;
    }
    for (v, j) in wedge.variants.iter().zip(&list) {
        write_file(&j.scene, v.text.as_bytes())?;
    }
    let submit = match &jobs.slurm {
        Some(opts) => Some(slurm::write_scripts(
            &out,
            &list,
            &jobs.exe,
            &jobs.steps,
            &chunks,
            opts,
        )?),
        None => None,
    };
    Ok(Written {
        jobs: list,
        manifest: manifest_path,
        submit,
        again,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_every_frame_once() {
        assert_eq!(frame_chunks(10, 4), vec![(0, 3), (4, 7), (8, 10)]);
        assert_eq!(frame_chunks(3, 10), vec![(0, 3)]);
        assert_eq!(frame_chunks(0, 5), vec![(0, 0)]);
        assert_eq!(
            frame_chunks(4, 0),
            vec![(0, 0), (1, 1), (2, 2), (3, 3), (4, 4)]
        );
        for (frames, per) in [(10, 4), (3, 10), (0, 5), (4, 0), (9, 3)] {
            assert_eq!(
                frame_chunk_count(frames, per),
                frame_chunks(frames, per).len() as u64
            );
        }
        assert_eq!(frame_chunk_count(u32::MAX, 1), 1 << 32);
        assert_eq!(frame_chunk_count(u32::MAX, u32::MAX), 2);
        assert_eq!(
            frame_chunks(u32::MAX, u32::MAX),
            vec![(0, u32::MAX - 1), (u32::MAX, u32::MAX)]
        );
    }
}
