//! What a wedge's jobs are and what runs on each after its simulation: [`Job`] (one
//! variant: its scene, run folder, render folder and command), [`FrameStep`] (render,
//! surface or export over a variant's recorded frames) and [`StepArg`] (the words of a
//! step's command). Shared by the manifest ([`super::manifest`]) and the Slurm scripts
//! ([`super::slurm`]), which import this and not each other's types.

use crate::output::OutputFormats;
use std::path::{Path, PathBuf};

/// The most tasks one step's job array may have (variants × frame ranges).
pub const MAX_TASKS: u64 = 100_000;

/// One job of the manifest.
#[derive(Debug, Clone)]
pub struct Job {
    pub index: usize,
    pub name: String,
    pub values: Vec<(String, String)>,
    pub scene: PathBuf,
    /// Its run folder.
    pub out: PathBuf,
    /// The folder its render step writes.
    pub render: PathBuf,
    pub command: Vec<String>,
}

/// A step that runs after the simulations on each variant's recorded frames, reading
/// the variant's own scene (`--scene`, since the scenes live in `scenes/`, not beside
/// the run folder) and writing into the variant's own folders.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameStep {
    /// `softsub render RUN --scene SCENE --frames A..B --out DIR/renders/<name>`: one
    /// task per frame range.
    Render,
    /// `softsub surface RUN --scene SCENE --frames A..B`: one task per frame range, the
    /// meshes in `RUN/surface/`.
    Surface,
    /// `softsub export RUN --scene SCENE --format F`: one task per variant, all its
    /// frames. Export takes the run folder's lock, and the USD stage and the `.pvd` list
    /// the whole run, so one export a run folder (never several ranges at once).
    Export(OutputFormats),
}

/// One word of a step's command: literal, or a part that differs by task.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StepArg {
    Lit(String),
    /// The variant's run folder.
    Run,
    /// The variant's scene.
    Scene,
    /// The variant's render folder.
    RenderOut,
    /// The task's frame range `A..B`.
    Frames,
}

impl FrameStep {
    /// The subcommand.
    pub fn name(&self) -> &'static str {
        match self {
            FrameStep::Render => "render",
            FrameStep::Surface => "surface",
            FrameStep::Export(_) => "export",
        }
    }

    /// The step for subcommand `name`, if it is one (export writes `export_formats`).
    pub fn of_subcommand(name: &str, export_formats: OutputFormats) -> Option<FrameStep> {
        match name {
            "render" => Some(FrameStep::Render),
            "surface" => Some(FrameStep::Surface),
            "export" => Some(FrameStep::Export(export_formats)),
            _ => None,
        }
    }

    /// Whether the step has one task per frame range (else one per variant).
    pub fn by_range(&self) -> bool {
        !matches!(self, FrameStep::Export(_))
    }

    /// The command after the executable.
    pub fn args(&self) -> Vec<StepArg> {
        use StepArg::*;
        let lit = |s: &str| Lit(s.to_string());
        let mut a = vec![lit(self.name()), Run, lit("--scene"), Scene];
        match self {
            FrameStep::Render => a.extend([lit("--frames"), Frames, lit("--out"), RenderOut]),
            FrameStep::Surface => a.extend([lit("--frames"), Frames]),
            FrameStep::Export(f) => a.extend([lit("--format"), Lit(f.to_string())]),
        }
        a
    }

    /// The command of `job`'s task for `frames` (`None` for a step by variant).
    pub fn command(&self, exe: &str, job: &Job, frames: Option<(u32, u32)>) -> Vec<String> {
        let path = |p: &Path| p.to_string_lossy().into_owned();
        let mut cmd = vec![exe.to_string()];
        for a in self.args() {
            cmd.push(match a {
                StepArg::Lit(s) => s,
                StepArg::Run => path(&job.out),
                StepArg::Scene => path(&job.scene),
                StepArg::RenderOut => path(&job.render),
                StepArg::Frames => frames.map_or_else(String::new, |(a, b)| format!("{a}..{b}")),
            });
        }
        cmd
    }
}
