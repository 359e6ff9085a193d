//! The `render` subcommand: its arguments and what it does, over the library's
//! [`crate::render::job`].
//!
//! Entry points: [`RenderArgs`] / [`render_command`] (a scene, simulated on the fly, or a
//! recorded run's folder through [`crate::recorded::RecordedRun`]). `view`'s are in
//! [`crate::render::viewer`].

use crate::backend::factory::create_solver;
use crate::backend::solver::{Backend, SolverOptions};
use crate::recorded::RecordedRun;
use crate::render::camera::CameraOverrides;
use crate::render::job::{
    FramePainter, RenderSettings, default_out_dir, every_kth, render_records, render_simulated,
    select_frames,
};
use crate::render::parse_size;
use crate::scene::load_scene;
use crate::world::{World, WorldOptions};
use anyhow::Context;
use clap::Args;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

/// `softsub render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A `.scene` file (simulated on the fly) or a folder of recorded frames (a run's
    /// `<SceneName>Sim` folder or its `--out`).
    pub input: PathBuf,
    /// The scene of a recorded folder (default: found from the folder).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Frames to draw, inclusive: `A..B` or `A` (default: all, 0 = the initial state).
    #[arg(long)]
    pub frames: Option<crate::recorded::FrameRange>,
    /// Draw every K-th frame of the range, from its first (at least 1).
    #[arg(long, default_value_t = 1, value_parser = super::counts::positive_count)]
    pub every: u32,
    /// Image size in pixels, `WIDTHxHEIGHT`.
    #[arg(long, default_value = "1280x720")]
    pub size: String,
    /// Output folder (default: `<SceneName>Render/` beside the scene).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write a contact sheet of the frames (thumbnails with frame numbers).
    #[arg(long)]
    pub sheet: Option<PathBuf>,
    /// Camera position `X,Y,Z`, or `"X Y Z"` quoted as one argument (overrides the
    /// scene's `Camera/@Eye`; unquoted spaces make three arguments).
    #[arg(long, allow_hyphen_values = true)]
    pub eye: Option<crate::render::camera::PointArg>,
    /// Camera `HorizontalAngle` (degrees; positive turns left).
    #[arg(long, allow_hyphen_values = true)]
    pub yaw: Option<f64>,
    /// Camera `VerticalAngle` (degrees; negative looks down).
    #[arg(long, allow_hyphen_values = true)]
    pub pitch: Option<f64>,
    /// Camera `FieldOfView` (vertical, degrees, in (0, 180)).
    #[arg(long)]
    pub fov: Option<f64>,
    /// Simulating backend: auto, cpu or gpu.
    #[arg(long, default_value = "auto")]
    pub backend: Backend,
    /// Updates per frame (overrides the scene's `Substeps`; at least 1).
    #[arg(long, value_parser = super::counts::positive_count)]
    pub substeps: Option<u32>,
}

fn overrides(args: &RenderArgs) -> anyhow::Result<CameraOverrides> {
    let eye = args.eye.map(|p| p.0);
    for (name, v) in [("--yaw", args.yaw), ("--pitch", args.pitch)] {
        if v.is_some_and(|v| !v.is_finite()) {
            anyhow::bail!("{name}: must be a finite number of degrees");
        }
    }
    if let Some(f) = args.fov
        && !(f > 0.0 && f < 180.0)
    {
        anyhow::bail!("--fov {f}: the field of view must be in (0, 180) degrees");
    }
    Ok(CameraOverrides {
        eye,
        yaw: args.yaw,
        pitch: args.pitch,
        fov: args.fov,
    })
}

pub(super) fn bar(multi: &MultiProgress, quiet: bool, n: usize) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        multi.add(ProgressBar::new(n as u64))
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames drawn  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// `softsub render`: everything that can refuse the job (arguments, scene, frames,
/// device) is checked before anything is written.
pub fn render_command(args: RenderArgs, multi: &MultiProgress, quiet: bool) -> anyhow::Result<()> {
    let (width, height) = parse_size(&args.size)?;
    let overrides = overrides(&args)?;
    if args.input.is_dir() {
        return render_recorded_dir(&args, width, height, overrides, multi, quiet);
    }
    let scene_path = &args.input;
    let scene = load_scene(scene_path)?;
    let world = World::from_scene(
        scene,
        WorldOptions {
            substeps: args.substeps,
            ..Default::default()
        },
    )
    .map_err(|e| e.located(scene_path))?;
    let options = SolverOptions {
        backend: args.backend,
        ..Default::default()
    };
    crate::backend::memory::check_memory(&world, &options)?;
    let name = world.scene.name.clone();
    let frames = select_frames(
        args.frames,
        args.every,
        world.scene.frames,
        &format!("scene `{name}` (its Frames)"),
    )?;
    if args.sheet.is_some() {
        crate::render::sheet::check_sheet_memory(frames.len(), width, height)?;
    }
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(scene_path, &name));
    let settings = RenderSettings {
        width,
        height,
        out_dir: out_dir.clone(),
        overrides,
        sheet: args.sheet.is_some(),
    };
    let mut painter = FramePainter::new(&world, settings)?;
    let mut solver = create_solver(world, options)?;
    log::info!(
        "{name}: {} particles, {}; drawing {} frames at {width}x{height} on {} ({}x MSAA)",
        solver.world().particle_count(),
        solver.describe(),
        frames.len(),
        painter.offscreen.context().info.name,
        painter.offscreen.renderer.samples()
    );
    let start = Instant::now();
    let pb = bar(multi, quiet, frames.len());
    let result = render_simulated(solver.as_mut(), &frames, &mut painter, |_| pb.inc(1));
    pb.finish_and_clear();
    result.with_context(|| format!("rendering {}", scene_path.display()))?;
    finish(&painter, args.sheet.as_ref(), &out_dir, start, true)
}

/// Writes the sheet (when asked) and prints the summary.
pub(super) fn finish(
    painter: &FramePainter,
    sheet: Option<&PathBuf>,
    out_dir: &std::path::Path,
    start: Instant,
    simulated: bool,
) -> anyhow::Result<()> {
    if let Some(p) = sheet {
        painter.write_sheet(p)?;
    }
    let secs = start.elapsed().as_secs_f64();
    let n = painter.written.len();
    println!(
        "{n} frames drawn into {} in {secs:.2} s ({:.3} s per frame{}){}",
        out_dir.display(),
        secs / n.max(1) as f64,
        if simulated {
            ", simulation included"
        } else {
            ""
        },
        sheet.map_or(String::new(), |p| format!(
            ", contact sheet {}",
            p.display()
        ))
    );
    Ok(())
}

/// `softsub render DIR`: the folder's frames in `--frames` (all by default), every
/// `--every`-th from the first; a frame asked for but not recorded is an error, before
/// anything is written.
pub fn render_recorded_dir(
    args: &RenderArgs,
    width: u32,
    height: u32,
    overrides: CameraOverrides,
    multi: &indicatif::MultiProgress,
    quiet: bool,
) -> anyhow::Result<()> {
    let run = RecordedRun::open(&args.input, args.scene.as_deref())?;
    let wanted = every_kth(&run.select(args.frames)?, args.every)?;
    // Before any image is written: each .sim complete and numbered as named.
    run.check_frames(&wanted)?;
    if args.sheet.is_some() {
        crate::render::sheet::check_sheet_memory(wanted.len(), width, height)?;
    }
    let world = World::from_scene(run.scene.clone(), WorldOptions::default())?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&run.scene_path, &run.scene.name));
    let settings = RenderSettings {
        width,
        height,
        out_dir: out_dir.clone(),
        overrides,
        sheet: args.sheet.is_some(),
    };
    let mut painter = FramePainter::new(&world, settings)?;
    let start = std::time::Instant::now();
    let pb = bar(multi, quiet, wanted.len());
    let result = render_records(
        &wanted,
        |f| {
            run.read_frame(f)
                .map_err(|e| crate::render::RenderError::Args(e.to_string()))
        },
        &mut painter,
        |_| pb.inc(1),
    );
    pb.finish_and_clear();
    result.with_context(|| format!("rendering {}", run.sim_dir.display()))?;
    finish(&painter, args.sheet.as_ref(), &out_dir, start, false)
}
