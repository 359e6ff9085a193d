//! The `view` subcommand's arguments, turned into the library's
//! [`crate::render::viewer::ViewOptions`].
//!
//! Entry point: [`ViewArgs`] / [`view_command`].

use crate::backend::solver::Backend;
use crate::render::viewer::{ViewOptions, view};
use clap::Args;
use std::path::PathBuf;

/// `softsub view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The `.scene` file.
    pub scene: PathBuf,
    /// Simulating backend: auto, cpu or gpu.
    #[arg(long, default_value = "auto")]
    pub backend: Backend,
    /// Updates per frame (overrides the scene's `Substeps`; at least 1).
    #[arg(long, value_parser = super::counts::positive_count)]
    pub substeps: Option<u32>,
    /// Close the window after this many simulated frames (scripted use and tests).
    #[arg(long)]
    pub exit_after: Option<u32>,
    /// Write the window's last image to this PNG when it closes.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Window size in pixels, `WIDTHxHEIGHT`.
    #[arg(long, default_value = "960x540")]
    pub size: String,
}

/// `softsub view SCENE`: the size checked, then the window.
pub fn view_command(args: ViewArgs) -> anyhow::Result<()> {
    let size = crate::render::parse_size(&args.size)?;
    view(ViewOptions {
        scene: args.scene,
        backend: args.backend,
        substeps: args.substeps,
        exit_after: args.exit_after,
        screenshot: args.screenshot,
        size,
    })
}
