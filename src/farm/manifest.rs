//! The manifest of a wedge: [`write_wedge`] writes the variant scenes and
//! `manifest.json` (and, with Slurm, calls [`super::slurm::write_scripts`]); [`WedgeJobs`]
//! says what the jobs run.
use super::slurm::{self, Job, write_file};
use super::wedge::{Wedge, WedgeError};
use serde_json::json;
use std::path::{Path, PathBuf};

/// A frame-parallel step that runs after the simulations (`softsub <name> RUNDIR
/// --frames A..B`), for the subcommands the binary has.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameStep {
    pub name: String,
}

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
}

/// Splits frames `0..=frames` into tasks of `per` frames: `(first, last)` inclusive.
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

/// Writes every variant scene, `manifest.json` and (with Slurm) the scripts into
/// `out` (module docs). `out` is made absolute first, so the commands work from any
/// folder.
pub fn write_wedge(wedge: &Wedge, out: &Path, jobs: &WedgeJobs) -> Result<Written, WedgeError> {
    std::fs::create_dir_all(out).map_err(slurm::io(out))?;
    let out = std::fs::canonicalize(out).map_err(slurm::io(out))?;
    let scenes = out.join("scenes");
    let runs = out.join("runs");
    for d in [&scenes, &runs] {
        std::fs::create_dir_all(d).map_err(slurm::io(d))?;
    }
    let exe = jobs.exe.to_string_lossy().into_owned();
    let mut list = Vec::new();
    for v in &wedge.variants {
        let name = wedge.variant_name(v.index);
        let scene = scenes.join(format!("{name}.scene"));
        write_file(&scene, v.text.as_bytes())?;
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
            json!({
                "name": s.name,
                "frame_ranges": chunks.iter().map(|(a, b)| format!("{a}..{b}")).collect::<Vec<_>>(),
                "command": [exe.clone(), s.name.clone(), "<run folder>", "--frames", "<A..B>"],
            })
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
    let manifest_path = out.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| WedgeError::Io {
        path: manifest_path.clone(),
        source: std::io::Error::other(e),
    })?;
    write_file(&manifest_path, text.as_bytes())?;
    let submit = match &jobs.slurm {
        Some(opts) => {
            let steps: Vec<String> = jobs.steps.iter().map(|s| s.name.clone()).collect();
            Some(slurm::write_scripts(
                &out, &list, &jobs.exe, &steps, &chunks, opts,
            )?)
        }
        None => None,
    };
    Ok(Written {
        jobs: list,
        manifest: manifest_path,
        submit,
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
    }
}
