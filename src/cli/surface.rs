//! `softsub surface`: surfaces from recorded frames (issue 10).
//!
//! Entry points: [`SurfaceArgs`] (clap) and [`surface_command`]. Reads the frames with
//! [`crate::recorded::RecordedRun`], writes `surface/<FluidName>.<frame:04>.obj` through
//! [`crate::output::surface::write_frame_surfaces`] (atomic), one frame at a time, each
//! frame's fluids surfaced in parallel inside (rayon). A frame range can be split across
//! machines: each frame's meshes depend on that frame alone.

use crate::output::surface::{surface_frame, write_frame_surfaces};
use crate::output::{OutputFormats, OutputLayout};
use crate::recorded::{FrameRange, RecordedRun};
use crate::surface::{SurfaceError, SurfaceJob};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Args)]
pub struct SurfaceArgs {
    /// A scene file (its `<SceneName>Sim/` frames) or a folder of recorded frames.
    pub input: PathBuf,
    /// The scene of a frames folder (default: found beside the folder).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Frames to surface, `A..B` (inclusive) or `A` (default: every recorded frame).
    #[arg(long)]
    pub frames: Option<FrameRange>,
    /// Output folder: the meshes go to `<DIR>/surface/` (default: the frames' folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Marching-cubes cell edge (length) for every fluid (overrides `CellSize`).
    #[arg(long)]
    pub cell_size: Option<f64>,
    /// Surface without the volume control.
    #[arg(long)]
    pub no_volume_control: bool,
    /// Also draw the enclosed volume over the frames, with and without volume control,
    /// against `N × s³`, into this SVG file (surfaces every frame twice).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the per-frame volumes as CSV here (`frame,fluid,volume,volume_other,target`).
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// One frame's volumes for one fluid (length³).
#[derive(Debug, Clone)]
struct Row {
    frame: u32,
    fluid: String,
    volume: f64,
    other: Option<f64>,
    target: f64,
}

/// Runs `softsub surface`.
pub fn surface_command(
    args: SurfaceArgs,
    multi: &indicatif::MultiProgress,
    quiet: bool,
) -> anyhow::Result<()> {
    let run = RecordedRun::open(&args.input, args.scene.as_deref())?;
    let frames = run.select(args.frames)?;
    // Before any mesh is written: each .sim complete and numbered as named.
    run.check_frames(&frames)?;
    let mut job = SurfaceJob::of_scene(&run.scene);
    if let Some(c) = args.cell_size {
        if !(c.is_finite() && c > 0.0) {
            return Err(SurfaceError::CellSize(c).into());
        }
        job = job.with_cell_size(c);
    }
    job = job.with_volume_control(!args.no_volume_control);
    job.check_memory(|i| &run.scene.fluids[i].positions)?;
    let other = args
        .plot
        .as_ref()
        .map(|_| job.clone().with_volume_control(args.no_volume_control));
    let formats = OutputFormats {
        surface: true,
        ..OutputFormats::NONE
    };
    let layout = OutputLayout::new(
        &run.scene_path,
        &run.scene.name,
        run.scene.frames_per_second,
        Some(args.out.clone().unwrap_or_else(|| run.sim_dir.clone())),
        formats,
    )?
    .with_surface(job.clone());
    layout.prepare()?;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        multi.add(ProgressBar::new(frames.len() as u64))
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let mut rows = Vec::new();
    let mut triangles = 0usize;
    for &n in &frames {
        let record = run.read_frame(n)?;
        let stats = write_frame_surfaces(&layout, &job, &record)
            .with_context(|| format!("surfacing frame {n}"))?;
        triangles += stats.triangles;
        let others: Vec<Option<f64>> = match &other {
            Some(o) => surface_frame(o, &record)?
                .iter()
                .map(|s| Some(s.volume))
                .collect(),
            None => vec![None; stats.volumes.len()],
        };
        for ((f, &(volume, target)), o) in record.fluids.iter().zip(&stats.volumes).zip(others) {
            rows.push(Row {
                frame: n,
                fluid: f.name.clone(),
                volume,
                other: o,
                target,
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let per_frame = seconds / frames.len().max(1) as f64;
    let ratios: Vec<f64> = rows
        .iter()
        .filter(|r| r.target > 0.0)
        .map(|r| r.volume / r.target - 1.0)
        .collect();
    let (lo, hi) = ratios
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if let Some(p) = &args.csv {
        write_csv(p, &rows)?;
    }
    if let Some(p) = &args.plot {
        plot(p, &rows, !args.no_volume_control, &run.scene.name)?;
    }
    println!(
        "{} frames, {} triangles ({} per frame), {:.3} s per frame{}; volume {} of N × s³ (every fluid, every frame); meshes in {}",
        frames.len(),
        triangles,
        triangles / frames.len().max(1),
        per_frame,
        if args.plot.is_some() {
            " (twice surfaced for --plot)"
        } else {
            ""
        },
        if ratios.is_empty() {
            "n/a".to_string()
        } else {
            format!("{:+.1} % to {:+.1} %", lo * 100.0, hi * 100.0)
        },
        layout.surface_dir().display()
    );
    Ok(())
}

fn write_csv(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let mut text = String::from("frame,fluid,volume,volume_other,target\n");
    for r in rows {
        text.push_str(&format!(
            "{},{},{},{},{}\n",
            r.frame,
            r.fluid,
            r.volume,
            r.other.map_or(String::new(), |v| v.to_string()),
            r.target
        ));
    }
    write_file_atomic(path, text.as_bytes())
}

/// `--csv` and `--plot`: by [`crate::host::files::write_user_file`]'s convention
/// (atomic for a regular file, through a device or FIFO, a symlink kept).
fn write_file_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    crate::host::files::write_user_file(path, |w| w.write_all(bytes))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Volume / `N × s³` over the frames, per fluid, with and without volume control.
fn plot(path: &Path, rows: &[Row], control_on: bool, scene: &str) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let x1 = rows.iter().map(|r| r.frame).max().unwrap_or(1).max(1) as f64;
        let x0 = rows.iter().map(|r| r.frame).min().unwrap_or(0) as f64;
        let all: Vec<f64> = rows
            .iter()
            .flat_map(|r| [Some(r.volume / r.target), r.other.map(|o| o / r.target)])
            .flatten()
            .filter(|v| v.is_finite())
            .collect();
        let y0 = all.iter().cloned().fold(0.9f64, f64::min) - 0.02;
        let y1 = all.iter().cloned().fold(1.1f64, f64::max) + 0.02;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{scene}: enclosed volume / (N × s³)"),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc("volume / N s³")
            .draw()
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        for (band, style) in [
            (1.05, BLACK.mix(0.3)),
            (0.95, BLACK.mix(0.3)),
            (1.0, BLACK.mix(0.6)),
        ] {
            chart
                .draw_series(LineSeries::new(vec![(x0, band), (x1, band)], style))
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        }
        let mut fluids: Vec<&str> = rows.iter().map(|r| r.fluid.as_str()).collect();
        fluids.dedup();
        fluids.sort();
        fluids.dedup();
        let palette = [BLUE, RED, GREEN, MAGENTA, CYAN];
        for (k, f) in fluids.iter().enumerate() {
            let colour = palette[k % palette.len()];
            let (on_label, off_label) = if control_on {
                ("with volume control", "without")
            } else {
                ("without volume control", "with")
            };
            let mine: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.fluid == *f)
                .map(|r| (r.frame as f64, r.volume / r.target))
                .collect();
            chart
                .draw_series(LineSeries::new(mine, colour.stroke_width(2)))
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?
                .label(format!("{f}: {on_label}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            let theirs: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.fluid == *f)
                .filter_map(|r| r.other.map(|o| (r.frame as f64, o / r.target)))
                .collect();
            if !theirs.is_empty() {
                chart
                    .draw_series(LineSeries::new(theirs, colour.mix(0.45).stroke_width(1)))
                    .map_err(|e| anyhow::anyhow!("plot: {e}"))?
                    .label(format!("{f}: {off_label}"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.mix(0.45))
                    });
            }
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    write_file_atomic(path, svg.as_bytes())
}
