//! The command line: `softsub run | check | tradeoff | info | voxelize | params | export | render | view | surface | wedge | blender-addon`.
//!
//! Entry points: [`Cli`] (clap derive) and [`run`], which `main` turns into an exit code.
//! Errors are `anyhow` here only, printed with their whole chain by `main`.

pub mod blender;
pub mod counts;
pub mod info;
pub mod interrupt;
pub mod logging;
pub mod process;
pub mod render;
pub mod runfolder;
pub mod standing;
pub mod surface;
pub mod view;

use crate::backend::factory::create_solver;
use crate::backend::solver::{Backend, PairMode, Precision, SolverOptions};
use crate::model::forces::{EntityKind, ForceEval, NO_FUNCTION};
use crate::output::{FrameRecord, OutputFormats, OutputLayout};
use crate::run::{RunConfig, simulate_long};
use crate::scene::load_scene;
use crate::world::{Integrator, World, WorldOptions};
use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use counts::positive_count;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// softsub: simulate soft and viscous substances (dough, mud, jelly, honey).
#[derive(Debug, Parser)]
#[command(name = "softsub", version, about)]
pub struct Cli {
    /// Warnings and errors only (and a command's closing line).
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// More detail (-v debug, -vv trace).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a scene and write its frames.
    Run(RunArgs),
    /// Validate a scene and print a summary: particles, interactions, memory, stability.
    Check(CheckArgs),
    /// Measure speed against accuracy over a grid of settings (see `softsub::analysis::tradeoff`).
    Tradeoff(TradeoffArgs),
    /// Print the CPU's SIMD levels, then the GPU adapters with the limits that matter.
    Info,
    /// Fill an OBJ mesh with particles by ray-parity voxelization.
    Voxelize(VoxelizeArgs),
    /// Print the scene format's element tree, then every parameter: element, unit,
    /// default, valid range (Markdown, as in scenes/README.md; `--json` for tools).
    Params(blender::ParamsArgs),
    /// Write USD, PLY, VTK and surface files from a run already on disk (its .sim and .pdc).
    Export(ExportArgs),
    /// Draw frames of a scene (simulated on the fly) or of a recorded run as PNG images.
    Render(render::RenderArgs),
    /// Simulate a scene live in a window (the thesis's viewer and keys).
    View(view::ViewArgs),
    /// Make surface meshes (OBJ) from recorded frames.
    Surface(surface::SurfaceArgs),
    /// Write one scene per combination of attribute values, a manifest and (--slurm) job scripts.
    Wedge(WedgeArgs),
    /// Write the Blender add-on (an installable zip) that matches this binary.
    BlenderAddon(blender::AddonArgs),
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The run's output folder (`<SceneName>Sim/` or the `--out DIR` of `run`).
    pub sim_dir: PathBuf,
    /// What to write: a comma list of `usd`, `ply`, `vtk`, `surface` (with `usd`, the
    /// surfaces go into the stage too).
    #[arg(long)]
    pub format: OutputFormats,
    /// Only these frames: `A..B` (inclusive) or `A`.
    #[arg(long)]
    pub frames: Option<crate::recorded::FrameRange>,
    /// Output folder (default: SIMDIR itself).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The scene file (default: the `.scene` beside SIMDIR named as its frames).
    #[arg(long)]
    pub scene: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct WedgeArgs {
    /// The `.scene` file to vary.
    pub scene: PathBuf,
    /// `PATH=V1,V2,...`, e.g. `Fluid[honey]/@Viscosity=0.2,0.5,1` (repeatable: every
    /// combination is one variant).
    #[arg(long = "set", required = true)]
    pub sets: Vec<String>,
    /// Output folder: scenes/, runs/, renders/, manifest.json, slurm/ (new, empty, or
    /// one this same wedge wrote: another is refused).
    #[arg(long)]
    pub out: PathBuf,
    /// Frames every variant runs, a count from frame 0 (default: the largest `Frames`
    /// of the variants).
    #[arg(long, value_parser = frame_count)]
    pub frames: Option<u32>,
    /// Also write Slurm job-array scripts and slurm/submit.sh.
    #[arg(long)]
    pub slurm: bool,
    /// CPUs per Slurm task (and RAYON_NUM_THREADS).
    #[arg(long, default_value_t = 1, value_parser = positive_count)]
    pub cpus: u32,
    /// Slurm partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm time limit per task (e.g. 2:00:00).
    #[arg(long)]
    pub time: Option<String>,
    /// Frames per task of the frame-parallel steps (render, surface).
    #[arg(long, default_value_t = 50, value_parser = positive_count)]
    pub frames_per_task: u32,
    /// What the export step writes (one task per variant): a comma list of `usd`,
    /// `ply`, `vtk`, `surface`.
    #[arg(long, default_value = "usd")]
    pub export_format: OutputFormats,
    /// Extra `softsub run` arguments for every variant, after `--` (e.g. `-- --backend cpu`).
    #[arg(last = true)]
    pub run_args: Vec<String>,
}

#[derive(Debug, Args)]
pub struct VoxelizeArgs {
    /// The OBJ mesh.
    pub mesh: PathBuf,
    /// Voxel size = particle spacing (length).
    #[arg(long)]
    pub spacing: f64,
    /// Write the points as an ASCII PLY point cloud.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A comma-separated list of values, e.g. `1,2,4`.
#[derive(Debug, Clone)]
pub struct List<T>(pub Vec<T>);

impl<T: std::str::FromStr> std::str::FromStr for List<T>
where
    T::Err: std::fmt::Display,
{
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        s.split(',')
            .map(str::trim)
            .filter(|x| !x.is_empty())
            .map(|x| x.parse::<T>().map_err(|e| e.to_string()))
            .collect::<Result<Vec<T>, String>>()
            .and_then(|v| {
                if v.is_empty() {
                    Err(format!("`{s}`: expected a comma-separated list"))
                } else {
                    Ok(List(v))
                }
            })
    }
}

/// A comma list of counts, each at least 1 ([`positive_count`]'s rule for every item).
fn positive_counts(s: &str) -> Result<List<u32>, String> {
    let list: List<String> = s.parse()?;
    list.0
        .iter()
        .map(|item| positive_count(item).map_err(|e| format!("`{item}` in `{s}`: {e}")))
        .collect::<Result<Vec<u32>, String>>()
        .map(List)
}

#[derive(Debug, Args)]
pub struct TradeoffArgs {
    /// The `.scene` file.
    pub scene: PathBuf,
    /// Frames per run (energy and centre-of-mass drift are measured over all of them).
    #[arg(long, default_value_t = 24)]
    pub frames: u32,
    /// Frames of the short horizon of the RMS position error.
    #[arg(long, default_value_t = softsub_default_horizon())]
    pub horizon: u32,
    /// Substep counts to measure (each at least 1).
    #[arg(long, default_value = "1,2,4,8,16,32,64", value_parser = positive_counts)]
    pub substeps: List<u32>,
    /// Force table sizes, or `analytic`.
    #[arg(long, default_value = "64,256,1024,4096,analytic")]
    pub tables: List<ForceEval>,
    /// Precisions (f64 is CPU only).
    #[arg(long, default_value = "f32,f64")]
    pub precisions: List<Precision>,
    /// Integrators.
    #[arg(long, default_value = "explicit,semi-implicit")]
    pub integrators: List<Integrator>,
    /// Backends (cpu, gpu).
    #[arg(long, default_value = "cpu,gpu")]
    pub backends: List<Backend>,
    /// Substeps of the reference run (default: twice the largest of --substeps).
    #[arg(long, value_parser = positive_count)]
    pub reference_substeps: Option<u32>,
    /// Write every row as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Draw error against time (log-log, Pareto front marked) into this SVG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

const fn softsub_default_horizon() -> u32 {
    crate::analysis::tradeoff::DEFAULT_HORIZON_FRAMES
}

/// Settings shared by `run` and `check`.
#[derive(Debug, Args, Clone)]
pub struct SimArgs {
    /// The `.scene` file.
    pub scene: PathBuf,
    /// Updates per frame (overrides the scene's `Substeps`; at least 1).
    #[arg(long, value_parser = positive_count)]
    pub substeps: Option<u32>,
    /// auto (a hardware GPU if there is one, else the CPU), cpu or gpu.
    #[arg(long, default_value = "auto")]
    pub backend: Backend,
    /// explicit (the thesis's Euler) or semi-implicit.
    #[arg(long, default_value = "explicit")]
    pub integrator: Integrator,
    /// Force table samples, or `analytic` (CPU only).
    #[arg(long, default_value_t = ForceEval::default())]
    pub table: ForceEval,
    /// f32 or f64 (CPU only).
    #[arg(long, default_value = "f32")]
    pub precision: Precision,
    /// CPU pair evaluation: pair-once (each pair once, Newton's third law) or gather.
    #[arg(long, default_value = "pair-once")]
    pub pair_mode: PairMode,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Frames to simulate from frame 0 (a count; overrides the scene's `Frames`).
    #[arg(long, value_parser = frame_count)]
    pub frames: Option<u32>,
    /// Output folder (replaces `<SceneName>Sim/` beside the scene).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What to write: a comma list of `sim`, `pdc`, `usd`, `ply`, `vtk`, `surface` (one OBJ
    /// mesh per fluid per frame in `surface/`).
    #[arg(long, default_value = "sim,pdc")]
    pub format: OutputFormats,
    /// Simulate without writing anything.
    #[arg(long)]
    pub no_record: bool,
    /// Continue from the last complete frame in the output folder (its run state), or
    /// start at frame 0 if the folder holds no frames. Either backend: the state
    /// continues on the backend, and for the GPU the device, that wrote it.
    #[arg(long, conflicts_with_all = ["overwrite", "no_record"])]
    pub resume: bool,
    /// Remove every frame already in the output folder before running.
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    #[command(flatten)]
    pub sim: SimArgs,
    /// The formats whose size a frame to report, as `run --format` takes them.
    #[arg(long, default_value = "sim,pdc")]
    pub format: OutputFormats,
}

/// Runs the command line; `main` maps the result to an exit code.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    let multi = crate::cli::logging::init(cli.quiet, cli.verbose);
    // A bad SOFTSUB_SIMD is refused before anything runs (`info` reports it instead).
    if !matches!(cli.command, Command::Info) {
        crate::simd::from_env()?;
    }
    match cli.command {
        Command::Run(args) => run_scene(args, &multi, cli.quiet),
        Command::Check(args) => check_scene(args),
        Command::Tradeoff(args) => tradeoff(args),
        Command::Info => crate::cli::info::info(),
        Command::Voxelize(args) => voxelize(args),
        Command::Export(args) => export_run(args, &multi, cli.quiet),
        Command::Render(args) => render::render_command(args, &multi, cli.quiet),
        Command::View(args) => view::view_command(args),
        Command::Surface(args) => surface::surface_command(args, &multi, cli.quiet),
        Command::Wedge(args) => wedge(args),
        Command::Params(args) => blender::params_command(args),
        Command::BlenderAddon(args) => blender::addon_command(args),
    }
}

fn export_run(
    args: ExportArgs,
    multi: &indicatif::MultiProgress,
    quiet: bool,
) -> anyhow::Result<()> {
    use crate::export::export;
    let run = crate::recorded::RecordedRun::open(&args.sim_dir, args.scene.as_deref())?;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        multi.add(ProgressBar::new(0))
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let out = args.out.clone().unwrap_or_else(|| args.sim_dir.clone());
    let result = export(&run, args.format, args.frames, args.out, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let (stats, frames) =
        result.with_context(|| format!("exporting {}", args.sim_dir.display()))?;
    println!(
        "exported {} frames ({}..{}) as {}: {} files ({:.1} MB) in {}",
        frames.len(),
        frames.first().copied().unwrap_or(0),
        frames.last().copied().unwrap_or(0),
        args.format,
        stats.files,
        stats.bytes as f64 / 1e6,
        out.display()
    );
    Ok(())
}

/// The subcommands `wedge` can schedule after the simulations, in the order they are
/// submitted (those this binary has).
pub const FRAME_STEPS: [&str; 3] = ["render", "surface", "export"];

/// The first line of a clap error, without its `error: `.
fn clap_message(e: &clap::Error) -> String {
    let text = e.to_string();
    let line = text.lines().next().unwrap_or("");
    line.strip_prefix("error: ")
        .unwrap_or(line)
        .trim()
        .to_string()
}

/// Parses `wedge`'s run arguments (after `--`) as `softsub run` does, with the same
/// clap definition, so a bad one fails the wedge instead of every simulation task; and
/// refuses those the wedge gives each run itself (the scene, `--out`, `--frames`,
/// `--resume`) or that would leave the steps after the simulations nothing to read.
fn check_run_args(run_args: &[String], has_steps: bool) -> anyhow::Result<()> {
    let shown = run_args.join(" ");
    let bad = |why: String| anyhow::anyhow!("the run arguments after `--` (`{shown}`): {why}");
    let argv = ["softsub", "run", "variant.scene"]
        .into_iter()
        .map(String::from)
        .chain(run_args.iter().cloned());
    let cli = Cli::try_parse_from(argv).map_err(|e| bad(clap_message(&e)))?;
    let Command::Run(r) = cli.command else {
        return Err(bad("not `softsub run` arguments".into()));
    };
    let own = [
        (
            r.frames.is_some(),
            "--frames (give it to wedge itself: `wedge --frames N`)",
        ),
        (
            r.out.is_some(),
            "--out (each variant's run folder is DIR/runs/<name>)",
        ),
        (r.resume, "--resume (every simulation already resumes)"),
        (
            r.overwrite,
            "--overwrite (every simulation resumes: it cannot also overwrite)",
        ),
        (r.no_record, "--no-record (the wedge records every variant)"),
    ];
    if let Some((_, what)) = own.iter().find(|(given, _)| *given) {
        return Err(bad(format!("the wedge sets {what}")));
    }
    if has_steps && !r.format.sim {
        return Err(bad(format!(
            "--format {} has no `sim`: the render, surface and export steps read the .sim frames",
            r.format
        )));
    }
    Ok(())
}

fn wedge(args: WedgeArgs) -> anyhow::Result<()> {
    use crate::farm::manifest::WedgeJobs;
    use crate::farm::steps::FrameStep;
    use crate::farm::{slurm::SlurmOptions, wedge::Wedge};
    use clap::CommandFactory;
    let sets = args
        .sets
        .iter()
        .map(|s| s.parse())
        .collect::<Result<Vec<_>, _>>()?;
    let have: Vec<String> = Cli::command()
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    let steps: Vec<FrameStep> = FRAME_STEPS
        .iter()
        .filter(|n| have.iter().any(|h| h == *n))
        .filter_map(|n| FrameStep::of_subcommand(n, args.export_format))
        .collect();
    check_run_args(&args.run_args, !steps.is_empty())?;
    crate::export::check_formats(args.export_format)
        .with_context(|| format!("--export-format {}", args.export_format))?;
    let w = Wedge::build(&args.scene, sets)?;
    let frames = args
        .frames
        .unwrap_or_else(|| w.variants.iter().map(|v| v.frames).max().unwrap_or(0));
    let jobs = WedgeJobs {
        exe: std::env::current_exe().context("locating the softsub executable")?,
        run_args: args.run_args,
        frames,
        steps,
        frames_per_task: args.frames_per_task,
        slurm: args.slurm.then_some(SlurmOptions {
            partition: args.partition,
            cpus: args.cpus,
            time: args.time,
        }),
    };
    let written = crate::farm::manifest::write_wedge(&w, &args.out, &jobs)?;
    println!(
        "{} variants of {} ({} frames each); manifest {}{}",
        written.jobs.len(),
        args.scene.display(),
        frames,
        written.manifest.display(),
        if written.again {
            " (this wedge's folder already: written again, the runs resume)"
        } else {
            ""
        }
    );
    if jobs.steps.is_empty() {
        println!("  frame steps: none (this softsub has no render, surface or export)");
    } else {
        let names: Vec<&str> = jobs.steps.iter().map(|s| s.name()).collect();
        println!("  steps after the simulations: {}", names.join(", "));
    }
    if let Some(s) = &written.submit {
        println!("  submit with: {}", s.display());
    }
    Ok(())
}

fn voxelize(args: VoxelizeArgs) -> anyhow::Result<()> {
    if !(args.spacing > 0.0 && args.spacing.is_finite()) {
        anyhow::bail!("--spacing {}: must be a finite number > 0", args.spacing);
    }
    let report =
        crate::geometry::voxelize::voxelize_file(&args.mesh, args.spacing, args.out.as_deref())?;
    for w in &report.voxelization.warnings {
        log::warn!("{}: {w}", args.mesh.display());
    }
    println!("particles: {}", report.particles);
    println!(
        "volume: mesh {:.6}, filled {:.6} ({:+.2} %), {} voxels where the three ray directions disagreed",
        report.mesh_volume,
        report.filled_volume,
        if report.mesh_volume > 0.0 {
            (report.filled_volume / report.mesh_volume - 1.0) * 100.0
        } else {
            0.0
        },
        report.voxelization.ambiguous
    );
    if let Some(out) = &report.out {
        println!("points written to {}", out.display());
    }
    Ok(())
}

fn tradeoff(args: TradeoffArgs) -> anyhow::Result<()> {
    use crate::analysis::tradeoff::runner::run_tradeoff_scene;
    use crate::analysis::tradeoff::settings::TradeoffGrid;
    let scene = load_scene(&args.scene)?;
    let grid = TradeoffGrid {
        substeps: args.substeps.0,
        tables: args.tables.0,
        precisions: args.precisions.0,
        integrators: args.integrators.0,
        backends: args.backends.0,
        reference_substeps: args.reference_substeps,
        horizon_frames: args.horizon,
    };
    let report = run_tradeoff_scene(&scene, &grid, args.frames)
        .with_context(|| format!("measuring {}", args.scene.display()))?;
    print!("{}", report.table());
    if let Some(p) = &args.csv {
        report.write_csv_file(p)?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = &args.plot {
        report.plot_svg(p)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn build_world(args: &SimArgs) -> anyhow::Result<World> {
    let scene = load_scene(&args.scene)?;
    let world = World::from_scene(
        scene,
        WorldOptions {
            substeps: args.substeps,
            force_eval: args.table,
        },
    )
    // An object's error: say where the scene declares it.
    .map_err(|e| e.located(&args.scene))?;
    Ok(world)
}

fn options(args: &SimArgs) -> SolverOptions {
    SolverOptions {
        backend: args.backend,
        integrator: args.integrator,
        precision: args.precision,
        pair_mode: args.pair_mode,
    }
}

fn warn_stability(world: &World, integrator: Integrator) {
    let report = crate::analysis::stability::assess_with(world, integrator);
    for s in report.unstable() {
        log::warn!(
            "{}: outside the stable region: {} (dt {:.3e} s, limit {:.3e} s); {}",
            s.name,
            s.binding(),
            report.dt,
            s.dt_max(),
            report.advice(world.substeps, 0)
        );
    }
}

/// What `run` refuses of a built world before it writes anything, `check` too (one
/// function, so that `check` accepts exactly what `run` does): the run's memory
/// ([`crate::backend::memory::check_memory`]) and, with `surface` among the formats
/// and recording on, the surfaces' ([`crate::surface::SurfaceJob::check_memory`]).
/// Returns the surface job `run` then meshes with.
fn refuse_before_run(
    world: &World,
    sim: &SimArgs,
    format: OutputFormats,
    no_record: bool,
) -> anyhow::Result<Option<crate::surface::SurfaceJob>> {
    crate::backend::memory::check_memory(world, &options(sim))?;
    if !format.surface || no_record {
        return Ok(None);
    }
    let points = |i| world.fluid_positions(i);
    let job = crate::surface::SurfaceJob::of_scene_points(&world.scene, points);
    job.check_memory(points)?;
    Ok(Some(job))
}

fn run_scene(args: RunArgs, multi: &indicatif::MultiProgress, quiet: bool) -> anyhow::Result<()> {
    let world = build_world(&args.sim)?;
    warn_stability(&world, args.sim.integrator);
    let frames = args.frames.unwrap_or(world.scene.frames);
    // Everything that can refuse the run comes before anything is written.
    let surface_job = refuse_before_run(&world, &args.sim, args.format, args.no_record)?;
    let scene_name = world.scene.name.clone();
    let fps = world.scene.frames_per_second;
    let mut solver = create_solver(world, options(&args.sim))?;
    // Before anything is removed or written: a signal from here on lets the work in
    // hand finish (the folder's clearing, the frame) instead of cutting it short.
    let signals = interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    let layout = if args.no_record {
        None
    } else {
        Some(prepare_layout(
            &args,
            &scene_name,
            fps,
            frames,
            surface_job,
        )?)
    };
    let folder = match &layout {
        Some((l, existed)) => Some(open_run_folder(&args, l, existed, solver.as_mut())?),
        None => None,
    };
    let layout = layout.map(|(l, _)| l);
    let long = match &folder {
        Some(f) => f.long_run(Some(signals.stop.clone())),
        None => crate::run::LongRun {
            stop: Some(signals.stop.clone()),
            ..Default::default()
        },
    };
    let first = long.resume_from.unwrap_or(0);
    let out_dir = layout.as_ref().map(|l| l.sim_dir().display().to_string());
    let backend_name = solver
        .describe()
        .split_whitespace()
        .next()
        .unwrap_or("this backend")
        .to_string();
    log::info!(
        "{}: {} particles, {}",
        solver.world().scene.name,
        solver.world().particle_count(),
        solver.describe()
    );
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        multi.add(ProgressBar::new(frames as u64))
    };
    bar.set_position(first as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let summary = simulate_long(
        solver.as_mut(),
        RunConfig {
            frames,
            layout,
            check_every: 1,
        },
        long,
        |f| bar.set_position(f as u64),
    );
    bar.finish_and_clear();
    let summary = summary.with_context(|| format!("simulating {}", args.sim.scene.display()))?;
    drop(folder);
    if summary.interrupted {
        return Err(interrupted(
            &summary,
            &signals,
            out_dir.as_deref(),
            &backend_name,
        ));
    }
    if first > 0 && summary.frames == 0 {
        println!("frames 0..={first} were already complete: nothing to do");
        return Ok(());
    }
    print_run_summary(&summary, out_dir.as_deref());
    Ok(())
}

/// `run`'s output layout, checked and its folders made, with the folders that were
/// there before this run (a refused run removes only its own).
fn prepare_layout(
    args: &RunArgs,
    scene_name: &str,
    fps: f64,
    frames: u32,
    surface_job: Option<crate::surface::SurfaceJob>,
) -> anyhow::Result<(OutputLayout, Vec<PathBuf>)> {
    let layout = OutputLayout::new(
        &args.sim.scene,
        scene_name,
        fps,
        args.out.clone(),
        args.format,
    )?;
    layout.check_ticks(frames)?;
    let layout = match surface_job {
        Some(job) => layout.with_surface(job),
        None => layout,
    };
    let existed = layout
        .folders()
        .into_iter()
        .filter(|d| d.exists())
        .collect();
    layout.prepare()?;
    Ok((layout, existed))
}

/// `run`'s folder `l` opened (`--resume`, `--overwrite` or neither) for this run's
/// settings; refused, the format folders `prepare` made for it (not in `existed`) go
/// again.
fn open_run_folder(
    args: &RunArgs,
    l: &OutputLayout,
    existed: &[PathBuf],
    solver: &mut dyn crate::backend::solver::Solver,
) -> anyhow::Result<runfolder::RunFolder> {
    let existing = match (args.resume, args.overwrite) {
        (true, _) => runfolder::Existing::Resume,
        (_, true) => runfolder::Existing::Overwrite,
        _ => runfolder::Existing::Refuse,
    };
    let settings = run_settings(args, solver);
    let fp = runfolder::fingerprint(&args.sim.scene, &settings)?;
    runfolder::open(l, fp, existing, solver).inspect_err(|_| {
        // A refused run leaves nothing: the format folders `prepare` made for it go
        // again (only empty ones: remove_dir refuses the rest).
        for dir in l.folders().iter().rev() {
            if !existed.contains(dir) {
                let _ = std::fs::remove_dir(dir);
            }
        }
    })
}

/// A run stopped by a signal: says what is complete and how to go on (resume, or rerun
/// on a backend that cannot save its state), and returns the error that exits with the
/// signal's code.
fn interrupted(
    summary: &crate::run::RunSummary,
    signals: &interrupt::Signals,
    out_dir: Option<&str>,
    backend_name: &str,
) -> anyhow::Error {
    let signal = signals.received().unwrap_or(signal_hook::consts::SIGINT);
    let done = match out_dir {
        Some(d) => format!("frames 0..={} are complete in {d}", summary.last_frame),
        None => "nothing was recorded (--no-record)".into(),
    };
    eprintln!(
        "{}: stopped after frame {}; {done}",
        interrupt::signal_name(signal),
        summary.last_frame
    );
    if out_dir.is_some() {
        if summary.resumable {
            eprintln!("resume with: {}", interrupt::resume_command());
        } else {
            eprintln!(
                "this run cannot be resumed: its backend ({}) cannot save its solver state; \
                 rerun with: {} (it simulates every frame again, replacing these)",
                backend_name,
                interrupt::rerun_command()
            );
        }
    }
    interrupt::Interrupted {
        signal,
        last_frame: summary.last_frame,
    }
    .into()
}

/// `run`'s closing line: particles (a pouring run's at the start, at most and at the
/// end), frames, the solver's rate (and, when it waited for
/// the writer, the overall one), the mesher's time, what was written.
fn print_run_summary(summary: &crate::run::RunSummary, out_dir: Option<&str>) {
    let written = match out_dir {
        Some(d) => format!(
            ", {} files ({:.1} MB, {:.1} MB a frame) in {d}",
            summary.files,
            summary.bytes as f64 / 1e6,
            summary.bytes as f64 / 1e6 / (summary.frames as f64 + 1.0)
        ),
        None => ", nothing written (--no-record)".into(),
    };
    // The solver's rate leaves out the time it waited for the writer thread; with
    // surfaces, the mesher's seconds a frame are given apart.
    let waited = summary.seconds - summary.solver_seconds;
    let solver = if waited >= 0.01 && waited > 0.01 * summary.seconds {
        format!(
            " (the solver's; {:.2} s in all, {:.2} s of it waiting for the writer: {:.3e} particle-substeps/s overall)",
            summary.seconds, waited, summary.particle_substeps_per_second
        )
    } else {
        String::new()
    };
    let mesher = if summary.mesher_seconds > 0.0 {
        format!(
            "; surfaces {:.3} s a frame on the writer thread ({} frames)",
            summary.mesher_seconds / summary.written_frames.max(1) as f64,
            summary.written_frames
        )
    } else {
        String::new()
    };
    // A pouring run's count changes: the start's, the most and the last frame's.
    let particles = if summary.peak_particles != summary.particles
        || summary.final_particles != summary.particles
    {
        format!(
            "{} particles at the start, at most {}, {} at the end",
            summary.particles, summary.peak_particles, summary.final_particles
        )
    } else {
        format!("{} particles", summary.particles)
    };
    println!(
        "{particles}, {} frames × {} substeps in {:.2} s: {:.3e} particle-substeps/s{solver}{mesher}{}",
        summary.frames,
        summary.substeps_per_frame,
        summary.solver_seconds,
        summary.solver_particle_substeps_per_second,
        written
    );
}

/// Fluid particles up to which `check` encodes all of its sizing frame to size the
/// output; beyond, two samples of it are encoded and the sizes extrapolated
/// ([`print_output_sizes`]), so that `check` allocates no copy of a large frame.
const SIZE_SAMPLE_PARTICLES: usize = 100_000;

/// Each fluid's particles in the frame `check` sizes the output with: its peak over
/// the run ([`crate::world::fluid_peak`] by the last frame; its own count when it
/// cannot grow).
fn sizing_counts(world: &World) -> Vec<usize> {
    let end = world.scene.frames as f64 / world.scene.frames_per_second;
    world.entities[..world.fluid_count]
        .iter()
        .zip(&world.scene.fluids)
        .map(|(e, f)| {
            let peak = crate::world::fluid_peak(f, u64::from(e.count), end);
            usize::try_from(peak).unwrap_or(usize::MAX)
        })
        .collect()
}

/// The frame `check` sizes the output with, each fluid holding the first `share` (0
/// to 1) of its [`sizing_counts`]: frame 0's particles, then (a pouring fluid at its
/// peak) births at its first emitter's position and velocity, with ids after every
/// initial particle's, as a pouring run numbers them (every fluid then carries ids).
fn sizing_frame(world: &World, share: f64) -> FrameRecord {
    let bodies = world
        .bodies
        .iter()
        .map(|b| crate::backend::rigid_pass::BodyState::of(&b.body))
        .collect();
    let empty = crate::backend::solver::Snapshot {
        frame: 0,
        positions: Vec::new(),
        velocities: Vec::new(),
        bodies,
        live: None,
    };
    let mut frame = FrameRecord::from_snapshot_owned(empty, world);
    let f32x3 = |p: &[f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
    let pours = world.scene.pours();
    let mut next_id = world.particle_count() as u64;
    let fluids = world
        .entities
        .iter()
        .filter(|e| e.kind == EntityKind::Fluid)
        .zip(&world.scene.fluids)
        .zip(sizing_counts(world));
    for (f, ((e, desc), peak)) in frame.fluids.iter_mut().zip(fluids) {
        let m = ((peak as f64 * share).ceil() as usize).min(peak);
        let own = m.min(e.count as usize);
        let range = e.first as usize..e.first as usize + own;
        f.positions = world.positions[range.clone()].iter().map(f32x3).collect();
        f.velocities = world.velocities[range].iter().map(f32x3).collect();
        if pours {
            f.ids = (e.first..e.first + own as u32).collect();
        }
        if let Some(em) = desc.pour.emitters.first() {
            let v = em.direction.map(|d| d * em.speed);
            for _ in own..m {
                f.positions.push(f32x3(&em.position));
                f.velocities.push(f32x3(&v));
                f.ids.push(u32::try_from(next_id).unwrap_or(u32::MAX));
                next_id += 1;
            }
        }
    }
    frame
}

/// `check`'s output lines: each format's bytes a frame (encoded from frame 0, a
/// pouring fluid at its peak count ([`sizing_frame`]); above
/// [`SIZE_SAMPLE_PARTICLES`] fluid particles, from two samples of it, extrapolated)
/// and the run state rewritten after each frame.
fn print_output_sizes(
    world: &World,
    opts: &SolverOptions,
    formats: OutputFormats,
) -> anyhow::Result<()> {
    let meshes: Vec<(&str, &crate::geometry::mesh::Mesh)> = world
        .bodies
        .iter()
        .map(|b| (b.body.name.as_str(), &*b.mesh))
        .collect();
    let stage = crate::output::stage_info::StageInfo::from_scene(&world.scene, &meshes);
    let sizes_at = |share: f64| {
        let frame = sizing_frame(world, share);
        crate::output::frame_size::frame_sizes(formats, &frame, &world.scene.name, Some(&stage))
            .context("encoding frame 0 to size the output")
    };
    let counts = sizing_counts(world);
    let fluid_particles: usize = counts.iter().fold(0, |a, &c| a.saturating_add(c));
    let grows = counts
        .iter()
        .zip(&world.entities[..world.fluid_count])
        .any(|(&c, e)| c != e.count as usize);
    let sizes = if fluid_particles <= SIZE_SAMPLE_PARTICLES {
        sizes_at(1.0)?
    } else {
        // Sizes are a fixed part plus a part a particle: a line through two samples.
        let s1 = SIZE_SAMPLE_PARTICLES as f64 / 2.0 / fluid_particles as f64;
        let (a, b) = (sizes_at(s1)?, sizes_at(2.0 * s1)?);
        a.iter()
            .zip(&b)
            .map(|(a, b)| crate::output::frame_size::FormatSize {
                format: a.format,
                bytes: (a.bytes as f64 + (b.bytes as f64 - a.bytes as f64) * (1.0 - s1) / s1)
                    .max(0.0) as u64,
            })
            .collect()
    };
    let total: u64 = sizes.iter().map(|s| s.bytes).sum();
    let parts: Vec<String> = sizes
        .iter()
        .map(|s| format!("{} {:.2} MB", s.format, s.bytes as f64 / 1e6))
        .collect();
    let frames = world.scene.frames as u64 + 1;
    println!(
        "  output ({formats}): about {:.2} MB a frame{} ({}), {:.1} MB for frames 0..={}{}{}",
        total as f64 / 1e6,
        if grows {
            format!(" at the peak of {fluid_particles} fluid particles")
        } else {
            String::new()
        },
        parts.join(", "),
        (total * frames) as f64 / 1e6,
        world.scene.frames,
        if grows { " at most" } else { "" },
        if formats.surface {
            "; surface meshes not counted (their size follows the shape)"
        } else {
            ""
        }
    );
    // Both backends' figures: each saves its own state (`--resume` continues it).
    let on = |backend| {
        let o = SolverOptions { backend, ..*opts };
        crate::backend::memory::run_state_bytes(world, &o)
    };
    let grows = world.peak_particle_count(world.scene.frames) != world.particle_count();
    let mb = |b: Option<u64>| {
        match b {
        Some(b) => format!("{:.2} MB", b as f64 / 1e6),
        None => "no bound known before the run (12 bytes a birth: a speed-driven emitter on a fluid that sinks or lifespans remove from)".to_string(),
    }
    };
    println!(
        "  run state `{}`: {} (--backend cpu, {} precision), {} (--backend gpu), rewritten after every frame{}",
        crate::checkpoint::STATE_FILE,
        mb(on(Backend::Cpu)),
        opts.precision,
        mb(on(Backend::Gpu)),
        if grows {
            ", at most (at the peak count)"
        } else {
            ""
        }
    );
    Ok(())
}

/// What besides the scene decides a run's frames (its fingerprint's settings).
fn run_settings(args: &RunArgs, solver: &dyn crate::backend::solver::Solver) -> String {
    let world = solver.world();
    let backend = solver
        .describe()
        .split_whitespace()
        .next()
        .unwrap_or("")
        .to_string();
    format!(
        "scene {}; {} substeps; {backend} backend; {} integrator; {}; {} precision; {:?}; formats {}",
        args.sim
            .scene
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
        world.substeps,
        args.sim.integrator,
        crate::backend::solver::describe_eval(world.force_eval),
        args.sim.precision,
        args.sim.pair_mode,
        args.format
    )
}

fn check_scene(args: CheckArgs) -> anyhow::Result<()> {
    let world = build_world(&args.sim)?;
    refuse_what_run_refuses(&world, &args)?;
    print_summary(&world, &args.sim.scene);
    print_interactions(&world);
    let opts = options(&args.sim);
    print_memory(&world, &opts);
    print_output_sizes(&world, &opts, args.format)?;
    print_stability(&world, args.sim.integrator);
    standing::print_standing(&world, args.sim.integrator);
    Ok(())
}

/// `check`: everything `run` refuses before writing, refused here too.
fn refuse_what_run_refuses(world: &World, args: &CheckArgs) -> anyhow::Result<()> {
    OutputLayout::new(
        &args.sim.scene,
        &world.scene.name,
        world.scene.frames_per_second,
        None,
        OutputFormats::default(),
    )?
    .check_ticks(world.scene.frames)?;
    refuse_before_run(world, &args.sim, args.format, false)?;
    if args.sim.backend == crate::backend::solver::Backend::Gpu {
        create_solver(world.clone(), options(&args.sim))
            .context("--backend gpu: the GPU backend cannot run this scene here")?;
    }
    Ok(())
}

/// `check`'s summary: the scene, its frames and time step, the container, gravity, each
/// fluid and object, the particles in all.
fn print_summary(world: &World, path: &std::path::Path) {
    let scene = &world.scene;
    println!("scene `{}`: {} (valid)", scene.name, path.display());
    println!(
        "  {} frames at {} fps, {} substeps per frame (dt {:.4e} s)",
        scene.frames, scene.frames_per_second, world.substeps, world.dt
    );
    match &world.walls {
        Some(w) => println!(
            "  container [{:.3}, {:.3}] × [{:.3}, {:.3}] × [{:.3}, {:.3}], restitution {}, friction {}",
            w.min[0],
            w.max[0],
            w.min[1],
            w.max[1],
            w.min[2],
            w.max[2],
            w.normal_attenuation,
            w.tangent_attenuation
        ),
        None => println!("  no container (no <Environment>)"),
    }
    println!("  gravity {:?}", world.gravity);
    for e in &world.entities[..world.fluid_count] {
        println!(
            "  fluid `{}`: {} particles, particle mass {}",
            e.name, e.count, e.particle_mass
        );
    }
    for b in &world.bodies {
        println!(
            "  object `{}` ({}): {} particles of radius {}, mass {}, centre of mass {:?}",
            b.body.name,
            if b.body.is_dynamic {
                "dynamic"
            } else {
                "static"
            },
            b.count,
            b.radius,
            b.body.mass,
            b.body.position.to_array()
        );
    }
    println!("  {} particles in all", world.particle_count());
    let peak = world.peak_particle_count(world.scene.frames);
    if peak != world.particle_count() {
        println!(
            "  at most {peak} particles at once over the {} frames (the emitters' births, capped by MaxParticles; memory figures use it)",
            world.scene.frames
        );
    }
}

/// `check`'s interactions in force (each pair's function, clamp, viscosity, damping and
/// table error) and the grid.
fn print_interactions(world: &World) {
    println!(
        "  interactions in force ({} functions, {}):",
        world.rules.functions.len(),
        crate::backend::solver::describe_eval(world.force_eval)
    );
    let n = world.rules.entity_count;
    for a in 0..n {
        for b in a..n {
            let r = world.rules.rule(a, b);
            if r.function == NO_FUNCTION {
                continue;
            }
            let f = &world.rules.functions[r.function as usize];
            let bound = match world.force_eval {
                ForceEval::Table(s) => format!(", table error <= {:.2e}", f.table_error_bound(s)),
                ForceEval::Analytic => String::new(),
            };
            println!(
                "    {} ↔ {}: {} up to {}, clamp [{}, {}], viscosity {}, damping {}{}",
                world.entities[a as usize].name,
                world.entities[b as usize].name,
                f.desc.shape,
                f.desc.distance,
                f.desc.minimum_force,
                f.desc.maximum_force,
                r.viscosity,
                r.damping,
                bound
            );
        }
    }
    println!(
        "  grid: cells of {:.4}, {} buckets",
        world.grid.cell_size(),
        world.grid.bucket_count
    );
}

/// `check`'s memory lines: the CPU's peak and its parts, the GPU's peak and buffers.
fn print_memory(world: &World, opts: &SolverOptions) {
    let est = crate::backend::memory::memory_estimate(world, opts);
    let parts = crate::backend::memory::cpu_parts(world, opts);
    let phases = crate::backend::memory::cpu_phases(world, opts);
    let peak = world.peak_particle_count(world.scene.frames);
    println!(
        "  memory: about {:.1} MB peak on the CPU, recording ({} bytes per particle + {:.1} MB fixed); \
         a particle: substeps {} (state {}, scratch {}, Verlet list {}, world {}, frame in flight {}), \
         a frame's end {} (the snapshot turning into the frame record {}, the packed state kept {}), start {}; \
         up to {:.1} MB more while the disk falls behind (the writer's queue and the frame being written)",
        est.total() as f64 / 1e6,
        est.per_particle,
        est.fixed as f64 / 1e6,
        phases.substeps,
        parts.state,
        parts.scratch,
        parts.list,
        parts.world,
        parts.frame,
        phases.frame_end,
        crate::backend::memory::SNAPSHOT_PEAK_PER_PARTICLE,
        parts.kept,
        phases.start,
        crate::backend::memory::slow_disk_bytes(peak) as f64 / 1e6
    );
    // The GPU's buffer plan: what the GPU solver allocates, each buffer checked
    // against the device's limits when the solver starts; the run's peak adds the host
    // side and (lavapipe) the driver.
    let plan = crate::backend::gpu::buffers::BufferPlan::of(world);
    let gpu = crate::backend::memory::gpu_memory_estimate(world);
    println!(
        "  memory: about {:.1} MB peak on the GPU, recording, device memory counted as host memory as on lavapipe ({} bytes per particle + {:.1} MB fixed; buffers {:.1} MB, largest {})",
        gpu.total() as f64 / 1e6,
        gpu.per_particle,
        gpu.fixed as f64 / 1e6,
        plan.total_bytes() as f64 / 1e6,
        plan.largest().map_or("none".to_string(), |b| format!(
            "`{}`, {:.1} MB",
            b.name,
            b.size as f64 / 1e6
        ))
    );
    if world.scene.pours() {
        println!(
            "  gpu backend: runs this scene, its emitters, sinks and lifespans included (buffers for the peak; a substep that can change the count reads back only the particles near a sink, dying or in an emitter's room, 32 bytes each)"
        )
    } else if !world.fields.is_empty() {
        println!("  gpu backend: runs this scene, its fields included")
    } else {
        println!("  gpu backend: runs this scene")
    }
}

/// `check`'s stability lines: each substance's time-step limits, then a warning for each
/// unstable one or the line that all are stable.
fn print_stability(world: &World, integrator: Integrator) {
    let report = crate::analysis::stability::assess_with(world, integrator);
    for s in &report.substances {
        println!(
            "  stability `{}` ({} Euler): ~{:.0} neighbours, dt limits: stiffness {:.2e} s, viscosity {:.2e} s, clamp {:.2e} s, growth {:.2e} s",
            s.name,
            integrator,
            s.neighbours,
            s.dt_stiffness,
            s.dt_viscosity,
            s.dt_kick,
            s.dt_growth
        );
    }
    let mut unstable = false;
    for s in report.unstable() {
        unstable = true;
        let advice = match report.advice(world.substeps, 0) {
            crate::backend::error::SubstepAdvice::Substeps(n) => {
                format!("use at least --substeps {n}")
            }
            other => other.to_string(),
        };
        println!(
            "  warning: `{}` is outside the stable region: {}; {advice}",
            s.name,
            s.binding()
        );
    }
    if !unstable {
        println!(
            "  stable at {} substeps per frame (the rule asks for >= {})",
            world.substeps, report.suggested_substeps
        );
    }
}

/// `run --frames`: a count of frames from frame 0 (0 simulates none and writes frame
/// 0). A range, which `render`, `surface` and `export` take, is refused with what to
/// use instead.
fn frame_count(s: &str) -> Result<u32, String> {
    if s.contains("..") {
        return Err(format!(
            "run's --frames is how many frames to simulate from frame 0 (e.g. --frames 24), \
             not a range like `{s}` (render, surface and export take ranges); to go on \
             from a run's last frame use --resume with a larger --frames"
        ));
    }
    s.trim()
        .parse::<u32>()
        .map_err(|_| format!("`{s}` is not a whole number of frames (0 to 4294967295)"))
}

/// What `main` prints for an error: `error: ` and its message, then each cause on a
/// line of its own, except a cause whose text the line before already holds (an error
/// that names its source in its own message).
pub fn error_report(e: &anyhow::Error) -> String {
    let mut out = format!("error: {e}");
    let mut last = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !last.contains(&text) {
            out.push_str(&format!("\n  caused by: {text}"));
        }
        last = text;
    }
    out
}
